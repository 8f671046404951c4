"""The plant model: a NARX network (torch) from tapped delays of angle and voltage, and the
payload, to the next angle increment.

    theta[k+1] = theta[k] + f(theta[k..k-ny+1], u[k..k-nu+1], payload)

The delayed angles enter as theta[k] and the differences theta[k-j] - theta[k-j-1] (a fixed
linear map of the tapped delays that keeps the network well conditioned: the raw delays are
nearly equal). Every input is standardised with the training data's mean and spread, and the
output is the increment in units of its spread. The network is one tanh hidden layer plus a
linear bypass, so the near-linear part of the dynamics (back-EMF damping, inertia) costs no
hidden units; two more inputs, sin(theta[k]) and payload * sin(theta[k]), give the bypass the
shape of the gravity moment (link + payload), so the static balance of voltage against gravity
holds across payloads without the hidden units having to learn it. The payload is an input,
so one model covers the payload range; the controller does not see it (it must be robust to
it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from armsim.quantity import check, declare
from armsim.training.ann_mrc.bptt import Adam, cosine_lr


@dataclass(frozen=True)
class PlantConfig:
    """Plant model architecture and training.

    Attributes:
        hidden: hidden tanh units.
        angle_delays: ny, the delayed angles theta[k], ..., theta[k-ny+1].
        voltage_delays: nu, the delayed voltages u[k], ..., u[k-nu+1].
        epochs: passes over the training samples (one-step loss), then ``rollout_epochs``.
        batch_size: samples per step (one-step phase).
        learning_rate: Adam's step size.
        rollout_epochs: passes with a multi-step (free-run) loss over ``rollout_steps``.
        rollout_steps: horizon of the multi-step loss (samples).
        validation_fraction: share of the episodes held out for validation.
    """

    hidden: int = declare(24, bounds=(1, 1000), help="plant hidden units")
    angle_delays: int = declare(3, bounds=(2, 10**6),
                                help="delayed angles (at least two: the speed needs them)")
    voltage_delays: int = declare(3, bounds=(1, 10**6), help="delayed voltages")
    epochs: int = declare(40, bounds=(0, 100_000),
                          help="plant one-step epochs; a free-run phase follows")
    batch_size: int = declare(256, bounds=(1, 10**6), help="samples per step")
    learning_rate: float = declare(3e-3, bounds=(0, math.inf), low_open=True,
                                   help="Adam's step size")
    rollout_epochs: int = declare(20, bounds=(0, 100_000),
                                  help="plant free-run (multi-step loss) epochs")
    rollout_steps: int = declare(50, bounds=(1, 10**6), help="horizon of the multi-step loss")
    validation_fraction: float = 0.2

    def __post_init__(self) -> None:
        check(self, "plant")
        if not 0 < self.validation_fraction < 1:
            raise ValueError(f"validation_fraction must be in (0, 1), got "
                             f"{self.validation_fraction!r}")

    @property
    def max_delay(self) -> int:
        return max(self.angle_delays, self.voltage_delays)

    def to_dict(self) -> dict:
        return asdict(self)


class NarxPlant(nn.Module):
    """theta[k+1] from histories ``y`` (B, ny; y[:, 0] = theta[k]), ``u`` (B, nu; u[:, 0] =
    u[k]) and ``payload`` (B,). Scaling buffers are set by :meth:`fit_scaling`.
    """

    def __init__(self, hidden: int, angle_delays: int, voltage_delays: int) -> None:
        super().__init__()
        self.angle_delays, self.voltage_delays = angle_delays, voltage_delays
        n_in = angle_delays + voltage_delays + 3
        self.hidden = nn.Linear(n_in, hidden)
        self.out = nn.Linear(hidden, 1)
        self.bypass = nn.Linear(n_in, 1, bias=False)
        self.register_buffer("in_mean", torch.zeros(n_in, dtype=torch.float64))
        self.register_buffer("in_std", torch.ones(n_in, dtype=torch.float64))
        self.register_buffer("out_std", torch.ones(1, dtype=torch.float64))

    @staticmethod
    def raw_features(y: torch.Tensor, u: torch.Tensor, payload: torch.Tensor) -> torch.Tensor:
        """[theta[k], theta[k] - theta[k-1], ..., u[k], ..., payload, sin theta[k],
        payload * sin theta[k]] (unscaled; the last two are the gravity moment's shape)."""
        s = torch.sin(y[:, :1])
        return torch.cat([y[:, :1], y[:, :-1] - y[:, 1:], u, payload[:, None], s,
                          payload[:, None] * s], dim=1)

    def fit_scaling(self, x: torch.Tensor, dy: torch.Tensor) -> None:
        """Set the input standardisation and the output spread from training data."""
        std = x.std(dim=0)
        self.in_mean.copy_(x.mean(dim=0))
        self.in_std.copy_(torch.where(std > 1e-9, std, torch.ones_like(std)))
        self.out_std.copy_(dy.std().clamp_min(1e-9).reshape(1))

    def increment(self, x: torch.Tensor) -> torch.Tensor:
        """The angle increment (rad, shape (B,)) from raw features."""
        z = (x - self.in_mean) / self.in_std
        return (self.out(torch.tanh(self.hidden(z))) + self.bypass(z))[:, 0] * self.out_std

    def forward(self, y: torch.Tensor, u: torch.Tensor, payload: torch.Tensor) -> torch.Tensor:
        return y[:, 0] + self.increment(self.raw_features(y, u, payload))


def _episodes(data: dict, episodes: np.ndarray) -> tuple[torch.Tensor, ...]:
    """(angle (B, n), voltage (B, n), payload (B,)) of the given episodes as tensors."""
    return tuple(torch.as_tensor(data[k][episodes]) for k in ("angle_rad", "voltage_v",
                                                               "payload_kg"))


def windows(data: dict, episodes: np.ndarray, cfg: PlantConfig) -> tuple[np.ndarray, ...]:
    """One-step samples of the given episodes: histories y (M, ny), u (M, nu), payload (M,),
    and the target theta[k+1] (M,)."""
    a, v = data["angle_rad"][episodes], data["voltage_v"][episodes]
    p = data["payload_kg"][episodes]
    d, n = cfg.max_delay, a.shape[1]
    ks = np.arange(d - 1, n - 1)
    y = np.stack([a[:, ks - j] for j in range(cfg.angle_delays)], axis=-1)
    u = np.stack([v[:, ks - j] for j in range(cfg.voltage_delays)], axis=-1)
    pay = np.repeat(p[:, None], len(ks), axis=1)
    target = a[:, ks + 1]
    return (y.reshape(-1, cfg.angle_delays), u.reshape(-1, cfg.voltage_delays), pay.ravel(),
            target.ravel())


def split_episodes(n_episodes: int, validation_fraction: float,
                   rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Training and validation episode indices (at least one of each)."""
    order = rng.permutation(n_episodes)
    n_val = min(n_episodes - 1, max(1, round(validation_fraction * n_episodes)))
    return np.sort(order[n_val:]), np.sort(order[:n_val])


def free_run(model: NarxPlant, angle: torch.Tensor, voltage: torch.Tensor,
             payload: torch.Tensor, start: int, steps: int) -> torch.Tensor:
    """The predicted angles (B, steps) at start+1 ... start+steps of recorded episodes (angle,
    voltage (B, n), payload (B,)): the model on the recorded voltages, fed with its own outputs
    after the measured angles up to ``start`` (>= max delay - 1)."""
    ny, nu = model.angle_delays, model.voltage_delays
    hist = [angle[:, start - j] for j in range(ny)]  # newest first
    preds = []
    for k in range(start, start + steps):
        y = torch.stack(hist, dim=1)
        u = torch.stack([voltage[:, k - j] for j in range(nu)], dim=1)
        nxt = model(y, u, payload)
        preds.append(nxt)
        hist = [nxt, *hist[:-1]]
    return torch.stack(preds, dim=1)


def free_run_windows(model: NarxPlant, angle: torch.Tensor, voltage: torch.Tensor,
                     payload: torch.Tensor, starts: Sequence[int], steps: int) -> tuple:
    """:func:`free_run` from every start at once (the windows stacked as one batch):
    (predictions, truth), each (len(starts), B, steps)."""
    d = max(model.angle_delays, model.voltage_delays)
    cols = torch.as_tensor([list(range(s - d + 1, s + steps + 1)) for s in starts])
    a = angle[:, cols].transpose(0, 1).reshape(-1, cols.shape[1])
    v = voltage[:, cols].transpose(0, 1).reshape(-1, cols.shape[1])
    p = payload.repeat(len(starts))
    pred = free_run(model, a, v, p, d - 1, steps)
    shape = (len(starts), angle.shape[0], steps)
    return pred.reshape(shape), a[:, d:].reshape(shape)


def evaluate(model: NarxPlant, data: dict, episodes: np.ndarray, cfg: PlantConfig,
             horizon: int = 100) -> dict:
    """One-step and free-run RMSE on the given episodes, beside hold-the-last-angle.

    The free run starts every ``horizon`` samples from measured history and runs ``horizon``
    samples (2 s at 20 ms) on the recorded voltages; the trivial predictor holds the last
    measured angle over the same horizon.
    """
    y, u, p, target = (torch.as_tensor(x) for x in windows(data, episodes, cfg))
    a, v, pay = _episodes(data, episodes)
    starts = list(range(cfg.max_delay - 1, a.shape[1] - horizon - 1, horizon))
    with torch.no_grad():
        one = model(y, u, p)
        pred, truth = free_run_windows(model, a, v, pay, starts, horizon)
        last = a[:, starts].T[:, :, None]  # hold the last measured angle
        err_model = ((pred - truth) ** 2).mean(dim=(1, 2)).tolist()
        err_hold = ((last - truth) ** 2).mean(dim=(1, 2)).tolist()
    return {"one_step_rmse_rad": float(((one - target) ** 2).mean().sqrt()),
            "one_step_hold_rmse_rad": float(((y[:, 0] - target) ** 2).mean().sqrt()),
            "free_run_rmse_rad": float(math.sqrt(np.mean(err_model))),
            "free_run_hold_rmse_rad": float(math.sqrt(np.mean(err_hold))),
            "free_run_horizon_samples": horizon}


def train_plant(data: dict, cfg: PlantConfig, seed: int, progress: bool = False
                ) -> tuple[NarxPlant, dict]:
    """Fit the NARX model; returns it (frozen, eval mode) and a report with loss histories
    and held-out errors."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    train_ep, val_ep = split_episodes(data["angle_rad"].shape[0], cfg.validation_fraction, rng)
    model = NarxPlant(cfg.hidden, cfg.angle_delays, cfg.voltage_delays).double()
    y, u, p, target = (torch.as_tensor(x) for x in windows(data, train_ep, cfg))
    vy, vu, vp, vtarget = (torch.as_tensor(x) for x in windows(data, val_ep, cfg))
    model.fit_scaling(model.raw_features(y, u, p), target - y[:, 0])
    params = dict(model.named_parameters())
    opt = Adam(params)  # torch.optim's Adam, whose first use imports torch._dynamo (3 s)
    total = cfg.epochs + cfg.rollout_epochs
    history = {"epoch": [], "phase": [], "train_loss": [], "val_loss": []}
    scale2 = float(model.out_std) ** 2  # losses in units of the increment's variance
    epochs = tqdm(range(total), desc="plant model", unit="epoch", disable=not progress)
    (a_tr, v_tr, p_tr), (a_va, v_va, p_va) = _episodes(data, train_ep), _episodes(data, val_ep)
    n_win = a_tr.shape[1] - cfg.rollout_steps - cfg.max_delay
    for epoch in epochs:
        model.train()
        losses = []
        lr = cosine_lr(cfg.learning_rate, epoch, max(1, total))

        def step(loss: torch.Tensor, lr: float = lr, losses: list = losses) -> None:
            model.zero_grad(set_to_none=True)
            loss.backward()
            with torch.no_grad():
                opt.step(params, {k: prm.grad for k, prm in params.items()}, lr)
            losses.append(loss.item())

        if epoch < cfg.epochs:
            phase = "one-step"
            perm = torch.as_tensor(rng.permutation(len(target)))
            for b in range(0, len(perm), cfg.batch_size):
                idx = perm[b:b + cfg.batch_size]
                step(((model(y[idx], u[idx], p[idx]) - target[idx]) ** 2).mean() / scale2)
            with torch.no_grad():
                val = ((model(vy, vu, vp) - vtarget) ** 2).mean().item() / scale2
        else:
            phase = "free-run"
            h = cfg.rollout_steps
            for _ in range(max(1, a_tr.shape[1] // h)):
                s = int(rng.integers(cfg.max_delay - 1, cfg.max_delay - 1 + n_win))
                pred = free_run(model, a_tr, v_tr, p_tr, s, h)
                step(((pred - a_tr[:, s + 1:s + 1 + h]) ** 2).mean() / scale2)
            with torch.no_grad():
                starts = range(cfg.max_delay - 1, a_va.shape[1] - h - 1, h)
                pred, truth = free_run_windows(model, a_va, v_va, p_va, starts, h)
                val = ((pred - truth) ** 2).mean().item() / scale2
        for key, value in zip(history, (epoch + 1, phase, float(np.mean(losses)), float(val)),
                              strict=True):
            history[key].append(value)
        epochs.set_postfix(phase=phase, train=f"{np.mean(losses):.3g}", val=f"{val:.3g}")
    model.eval().requires_grad_(False)
    report = {"history": history, "train_episodes": train_ep.tolist(),
              "validation_episodes": val_ep.tolist(),
              "validation": evaluate(model, data, val_ep, cfg),
              "loss_units": "squared error / variance of the one-step angle increment"}
    return model, report


def frozen_plant(plant_cfg: dict, state: dict[str, np.ndarray]) -> NarxPlant:
    """A NARX plant model (float64, eval mode, no gradients) from its architecture fields
    (``hidden``, ``angle_delays``, ``voltage_delays``) and its state dict."""
    model = NarxPlant(int(plant_cfg["hidden"]), int(plant_cfg["angle_delays"]),
                      int(plant_cfg["voltage_delays"])).double()
    model.load_state_dict({k: torch.as_tensor(v) for k, v in state.items()})
    return model.eval().requires_grad_(False)


def plant_from_checkpoint(meta: dict, arrays: dict[str, np.ndarray]) -> NarxPlant:
    """The frozen plant model stored in a checkpoint (arrays named ``plant.*``)."""
    return frozen_plant(meta["plant"], {k.removeprefix("plant."): v for k, v in arrays.items()
                                        if k.startswith("plant.")})
