"""The neural controller at run time: plain numpy, no torch, sampled at its own period.

The network (the study's equation 4, one hidden layer) maps the tapped delays

    x = [r[k], ..., r[k-nr+1], y[k], ..., y[k-ny+1], u[k-1], ..., u[k-nu]]

(reference and measured angle in rad, past commands in V) to the armature voltage

    u[k] = supply * tanh(w2 . act(W1 (M x) + b1) + b2),   act = sigmoid (or tanh),

where M is a fixed, invertible scaling map stored in the checkpoint (see
``armsim.training.ann_mrc.train.input_matrix``). At load, M is folded into W1, so one small matrix
product per sample remains.
"""

from __future__ import annotations

import math

import numpy as np

from armsim.reference_model import ReferenceModel
from controllers.base import Controller

ACTIVATIONS = ("sigmoid", "tanh")
SAMPLE_EPS_S = 1e-6  # a call within this of the next sample instant counts as on it


def activate(z: np.ndarray, activation: str) -> np.ndarray:
    if activation == "sigmoid":
        return 0.5 * (1.0 + np.tanh(0.5 * z))  # = 1/(1+exp(-z)), without overflow
    return np.tanh(z)


class ANNController(Controller):
    """Neural voltage controller; recomputes only at its sample instants, holds in between.

    The plant may call :meth:`compute` at any period that divides the sample time (1 ms, or
    the sample time itself): a call at ``t`` computes a new voltage only once ``t`` reaches
    the next sample instant ``k * sample_time_s`` (within ``SAMPLE_EPS_S``), and otherwise
    returns the held voltage. With ``n_arms`` > 1 every arm has its own delay lines and the
    network runs on all of them in one matrix product.

    Args:
        w1, b1, w2, b2: weights of the network acting on the raw delays (M folded in):
            shapes (H, n), (H,), (H,), ().
        delays: (nr, ny, nu).
        activation: "sigmoid" or "tanh".
        sample_time_s: the controller's sample time (s).
        supply_voltage_v: the output bound the network was trained with (V).
        voltage_limit_v: output clip (V); defaults to the supply.
        reference_model: the model it was trained to follow.
        info: what :meth:`describe` adds (checkpoint path, metadata summary).
        n_arms: arms driven at once.
    """

    name = "ann-mrc"

    def __init__(self, w1: np.ndarray, b1: np.ndarray, w2: np.ndarray, b2: float,
                 delays: tuple[int, int, int], activation: str, sample_time_s: float,
                 supply_voltage_v: float, voltage_limit_v: float | None = None,
                 reference_model: ReferenceModel | None = None, info: dict | None = None,
                 n_arms: int = 1) -> None:
        super().__init__(sample_time_s, voltage_limit_v or supply_voltage_v)
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {ACTIVATIONS}, got {activation!r}")
        self.nr, self.ny, self.nu = (int(d) for d in delays)
        n = self.nr + self.ny + self.nu
        self.w1 = np.asarray(w1, dtype=float)
        self.b1 = np.asarray(b1, dtype=float).ravel()
        self.w2 = np.asarray(w2, dtype=float).ravel()
        self.b2 = float(b2)
        h = self.b1.size
        if self.w1.shape != (h, n) or self.w2.shape != (h,):
            raise ValueError(f"weight shapes {self.w1.shape}, {self.b1.shape}, {self.w2.shape} "
                             f"do not fit {h} hidden units and {n} inputs")
        self.activation = activation
        self.sample_time_s = float(sample_time_s)
        self.supply_voltage_v = float(supply_voltage_v)
        self.reference_model = reference_model or ReferenceModel()
        self.info = dict(info or {})
        self.n_arms = int(n_arms)
        self.reset()

    @property
    def hidden(self) -> int:
        return self.b1.size

    def reset(self) -> None:
        # (N, nr + ny + nu): r[k..k-nr+1], y[k..k-ny+1], u[k-1..k-nu], newest first
        self._x: np.ndarray | None = None
        self._k = 0  # index of the next sample
        self._held = 0.0 if self.n_arms == 1 else np.zeros(self.n_arms)

    def network(self, x: np.ndarray) -> np.ndarray:
        """The voltage (V, before the clip) for raw delay vectors x of shape (N, n): the one
        numpy form of the network (its torch twin, ``armsim.training.ann_mrc.net.ControllerNet``, is
        tested equal)."""
        z = x @ self.w1.T + self.b1
        return self.supply_voltage_v * np.tanh(activate(z, self.activation) @ self.w2 + self.b2)

    def compute(self, t_s: float, reference_rad, measured_rad):
        if t_s < self._k * self.sample_time_s - SAMPLE_EPS_S:
            return self._held
        # Sample instants are k * Ts; a late call (a call period that does not divide Ts)
        # takes the sample now and skips any instant it passed.
        self._k = max(self._k + 1, math.floor(t_s / self.sample_time_s + 1e-9) + 1)
        nr, ny = self.nr, self.ny
        x = self._x
        if x is None:  # at rest before the first sample: the delays hold the first values
            x = self._x = np.zeros((self.n_arms, nr + ny + self.nu))
            x[:, :nr] = np.reshape(reference_rad, (-1, 1))
            x[:, nr:nr + ny] = np.reshape(measured_rad, (-1, 1))
        else:  # shift each delay line by one (numpy copies overlapping slices safely)
            x[:, 1:nr] = x[:, :nr - 1]
            x[:, 0] = reference_rad
            x[:, nr + 1:nr + ny] = x[:, nr:nr + ny - 1]
            x[:, nr] = measured_rad
        u = np.clip(self.network(x), -self.voltage_limit_v, self.voltage_limit_v)
        if self.nu:
            x[:, nr + ny + 1:] = x[:, nr + ny:-1]
            x[:, nr + ny] = u
        self._held = float(u[0]) if self.n_arms == 1 else u
        return self._held

    def describe(self) -> dict:
        return {**super().describe(), "sample_time_s": self.sample_time_s,
                "hidden": self.hidden, "activation": self.activation,
                "delays": {"reference": self.nr, "output": self.ny, "control": self.nu},
                "supply_voltage_v": self.supply_voltage_v,
                "reference_model": self.reference_model.to_dict(), **self.info}
