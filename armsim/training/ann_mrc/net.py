"""The study's controller network in torch (the twin of the numpy run time,
``controllers.ann_mrc.policy``), its input scaling, and the model-reference training data:
random step sequences and the reference model's output on them."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from armsim.reference_model import ReferenceModel
from armsim.training.ann_mrc.data import random_steps
from controllers.ann_mrc.policy import ACTIVATIONS

ANGLE_SCALE_RAD = 0.5  # typical angle and tracking error
STEP_SCALE_RAD = 0.5  # typical reference step between samples
INCREMENT_SCALE_RAD = 0.03  # typical angle change per sample (1.5 rad/s * 20 ms)


def input_matrix(delays: tuple[int, int, int], supply_v: float) -> np.ndarray:
    """The fixed map M from raw delays to the network's scaled inputs (see ``policy``).

    Rows: the error r[k] - y[k]; the reference steps r[k-j] - r[k-j-1]; y[k]; the angle
    increments y[k-j] - y[k-j-1]; the past commands u[k-j] / supply. Each is divided by its
    typical size. M is invertible, so the network on M x is the network on the raw delays.
    """
    nr, ny, nu = delays
    n = nr + ny + nu
    m = np.zeros((n, n))
    m[0, 0], m[0, nr] = 1 / ANGLE_SCALE_RAD, -1 / ANGLE_SCALE_RAD
    row = 1
    for j in range(nr - 1):
        m[row, j], m[row, j + 1] = 1 / STEP_SCALE_RAD, -1 / STEP_SCALE_RAD
        row += 1
    m[row, nr] = 1 / ANGLE_SCALE_RAD
    row += 1
    for j in range(ny - 1):
        m[row, nr + j], m[row, nr + j + 1] = 1 / INCREMENT_SCALE_RAD, -1 / INCREMENT_SCALE_RAD
        row += 1
    for j in range(nu):
        m[row, nr + ny + j] = 1 / supply_v
        row += 1
    return m


class ControllerNet(nn.Module):
    """u = supply * tanh(w2 . act(W1 M x + b1) + b2) on raw delays x (B, n)."""

    def __init__(self, hidden: int, delays: tuple[int, int, int], activation: str,
                 supply_v: float) -> None:
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {ACTIVATIONS}, got {activation!r}")
        self.delays, self.activation, self.supply_v = delays, activation, supply_v
        n = sum(delays)
        self.register_buffer("m", torch.as_tensor(input_matrix(delays, supply_v)))
        self.hidden = nn.Linear(n, hidden)
        self.out = nn.Linear(hidden, 1)
        self.act = torch.sigmoid if activation == "sigmoid" else torch.tanh

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = self.hidden(x @ self.m.T)
        return self.supply_v * torch.tanh(self.out(self.act(z)))[:, 0]

    @classmethod
    def from_checkpoint(cls, meta: dict, arrays: dict[str, np.ndarray]) -> ControllerNet:
        """The torch network of a checkpoint (the reference for the numpy run time)."""
        c = meta["controller"]
        delays = tuple(int(c["delays"][k]) for k in ("reference", "output", "control"))
        net = cls(int(c["hidden"]), delays, c["activation"], float(c["supply_voltage_v"]))
        net = net.double()
        with torch.no_grad():
            net.m.copy_(torch.as_tensor(np.asarray(c["input_matrix"], dtype=float)))
            net.hidden.weight.copy_(torch.as_tensor(arrays["controller.w1"]))
            net.hidden.bias.copy_(torch.as_tensor(arrays["controller.b1"]))
            net.out.weight.copy_(torch.as_tensor(arrays["controller.w2"]))
            net.out.bias.copy_(torch.as_tensor(arrays["controller.b2"]))
        return net

    def arrays(self) -> dict[str, np.ndarray]:
        return {"controller.w1": self.hidden.weight.detach().numpy(),
                "controller.b1": self.hidden.bias.detach().numpy(),
                "controller.w2": self.out.weight.detach().numpy(),
                "controller.b2": self.out.bias.detach().numpy()}


def reference_sequences(n: int, cfg, rng: np.random.Generator
                        ) -> tuple[np.ndarray, np.ndarray]:
    """n random step sequences (n, T) starting at 0, and payloads (n,)."""
    t = round(cfg.sequence_s / cfg.sample_time_s)
    r = np.stack([random_steps(rng, t, cfg.sample_time_s, cfg.reference_range_rad,
                               cfg.hold_range_s) for _ in range(n)])
    return r, rng.uniform(*cfg.payload_range_kg, size=n)


def model_reference_targets(r: np.ndarray, ts: float, refmodel: ReferenceModel) -> np.ndarray:
    """Reference-model output y_m[k] for k = 1..T (it responds to r up to k-1), from rest at
    0, for sequences r (n, T)."""
    return refmodel.simulate(np.concatenate([r, r[:, -1:]], axis=1).T, ts, y0=0.0)[1:].T


def closed_loop(ctrl: ControllerNet, plant, r: torch.Tensor, payload: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
    """Controller + plant model over r (B, T) from rest at 0: angles y[1..T] and volts u[0..T-1].

    Before the first sample the references and angles are held at their first values and the
    past commands are 0, as :class:`~controllers.ann_mrc.policy.ANNController` assumes.
    """
    nr, ny, nu = ctrl.delays
    bsz, t = r.shape
    zeros = torch.zeros(bsz, dtype=r.dtype)
    r_hist = [r[:, 0]] * nr
    y_hist = [zeros] * max(ny, plant.angle_delays)  # plant at rest hanging down
    u_hist = [zeros] * max(nu, plant.voltage_delays)
    ys, us = [], []
    for k in range(t):
        r_hist = [r[:, k], *r_hist[:-1]]
        x = torch.stack(r_hist + y_hist[:ny] + u_hist[:nu], dim=1)
        u = ctrl(x)
        u_hist = [u, *u_hist[:-1]]
        y = plant(torch.stack(y_hist[:plant.angle_delays], dim=1),
                  torch.stack(u_hist[:plant.voltage_delays], dim=1), payload)
        y_hist = [y, *y_hist[:-1]]
        ys.append(y)
        us.append(u)
    return torch.stack(ys, dim=1), torch.stack(us, dim=1)


