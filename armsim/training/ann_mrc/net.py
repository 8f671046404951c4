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
PARAMETERS = {"controller.w1": "hidden.weight", "controller.b1": "hidden.bias",  # checkpoint
              "controller.w2": "out.weight", "controller.b2": "out.bias"}  # -> torch names


def input_matrix(delays: tuple[int, int, int], supply_v: float) -> np.ndarray:
    """The fixed map M from raw delays to the network's scaled inputs (see ``policy``).

    Rows: the error r[k] - y[k]; the reference steps r[k-j] - r[k-j-1]; y[k]; the angle
    increments y[k-j] - y[k-j-1]; the past commands u[k-j] / supply. Each is divided by its
    typical size. M is invertible, so the network on M x is the network on the raw delays.
    """
    nr, ny, nu = delays
    a, s, i = ANGLE_SCALE_RAD, STEP_SCALE_RAD, INCREMENT_SCALE_RAD
    rows = ([((0, 1 / a), (nr, -1 / a))] + [((j, 1 / s), (j + 1, -1 / s)) for j in range(nr - 1)]
            + [((nr, 1 / a),)]
            + [((nr + j, 1 / i), (nr + j + 1, -1 / i)) for j in range(ny - 1)]
            + [((nr + ny + j, 1 / supply_v),) for j in range(nu)])
    m = np.zeros((nr + ny + nu, nr + ny + nu))
    for row, entries in enumerate(rows):
        for col, value in entries:
            m[row, col] = value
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
        return net.load_arrays(arrays)

    def arrays(self) -> dict[str, np.ndarray]:
        """The weights by their checkpoint names (views, not copies)."""
        p = dict(self.named_parameters())
        return {name: p[param].detach().numpy() for name, param in PARAMETERS.items()}

    def load_arrays(self, arrays: dict[str, np.ndarray]) -> ControllerNet:
        """Copy the weights of :meth:`arrays`' names into the network; returns it."""
        p = dict(self.named_parameters())
        with torch.no_grad():
            for name, param in PARAMETERS.items():
                p[param].copy_(torch.as_tensor(arrays[name]))
        return self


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
    past commands are 0, as :class:`~controllers.ann_mrc.policy.NeuralModelReferenceController`
    assumes.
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


