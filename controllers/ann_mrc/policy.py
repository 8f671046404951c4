"""The neural controller at run time: plain numpy, no torch, sampled at its own period.

The network (the study's equation 4, one hidden layer) maps the tapped delays

    x = [r[k], ..., r[k-nr+1], y[k], ..., y[k-ny+1], u[k-1], ..., u[k-nu]]

(reference and measured angle in rad, past commands in V) to the armature voltage

    u[k] = supply * tanh(w2 . act(W1 (M x) + b1) + b2),   act = sigmoid (or tanh),

where M is a fixed, invertible scaling map stored in the checkpoint (see
``armsim.training.ann_mrc.train.input_matrix``). At load, M is folded into W1, so one small matrix
product per sample remains.

The run-time law is :func:`ann_mrc_step` (compiled, ``armsim.jit``): the plant's compiled loop
samples it (:meth:`NeuralModelReferenceController.compiled_law`) and ``compute`` calls it from
Python; :meth:`NeuralModelReferenceController.network` runs the same compiled network on many rows.
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray

from armsim.jit import CompiledLaw, LawCall, address_of, controller_cfunc, f8_array, kernel
from armsim.reference_model import ReferenceModel
from controllers.base import Controller

ACTIVATIONS = ("sigmoid", "tanh")
SAMPLE_EPS_S = 1e-6  # a call within this of the next sample instant counts as on it


# The flat params array: these settings, then w1 (H, n_in), b1 (H,), w2 (H,)
G_NR, G_NY, G_NU, G_HIDDEN, G_SIGMOID, G_SAMPLE_S, G_SUPPLY, G_VMAX, G_B2 = range(9)
N_SETTINGS = 9
# the state: the sample counter k and whether the delays are filled, then the held voltage
# (n) and the delay lines (n, n_in)
S_K, S_STARTED = range(2)


@kernel
def _network_arm(w1, b1, w2, b2, sigmoid, supply, x):
    """The voltage (V, before the clip) of one arm's delay vector x."""
    acc = 0.0
    for j in range(b1.size):
        z = 0.0
        for k in range(x.size):
            z += x[k] * w1[j, k]
        z = z + b1[j]
        act = 0.5 * (1.0 + np.tanh(0.5 * z)) if sigmoid else np.tanh(z)
        acc += act * w2[j]
    return supply * np.tanh(acc + b2)


@kernel
def _network_rows(w1, b1, w2, b2, sigmoid, supply, x, out) -> None:
    for i in range(x.shape[0]):
        out[i] = _network_arm(w1, b1, w2, b2, sigmoid, supply, x[i])


@kernel
def ann_mrc_step(g, w1, b1, w2, s, held, x, t_s, reference, measured, out) -> None:
    """Every arm's voltage at ``t_s`` into ``out``: held between the sample instants k Ts,
    else the network on the shifted delay lines (the class docstring)."""
    n = out.size
    ts = g[G_SAMPLE_S]
    if t_s < s[S_K] * ts - SAMPLE_EPS_S:
        for i in range(n):
            out[i] = held[i]
        return
    s[S_K] = max(s[S_K] + 1.0, math.floor(t_s / ts + 1e-9) + 1.0)
    nr, ny, nu = int(g[G_NR]), int(g[G_NY]), int(g[G_NU])
    vmax = g[G_VMAX]
    first = s[S_STARTED] == 0.0
    s[S_STARTED] = 1.0
    for i in range(n):
        xi = x[i]
        if first:  # at rest before the first sample: the delays hold the first values
            xi[:] = 0.0
            xi[:nr] = reference[i]
            xi[nr:nr + ny] = measured[i]
        else:  # shift each delay line by one
            for k in range(nr - 1, 0, -1):
                xi[k] = xi[k - 1]
            xi[0] = reference[i]
            for k in range(nr + ny - 1, nr, -1):
                xi[k] = xi[k - 1]
            xi[nr] = measured[i]
        u = _network_arm(w1, b1, w2, g[G_B2], g[G_SIGMOID] != 0.0, g[G_SUPPLY], xi)
        u = min(max(u, -vmax), vmax)
        if nu:
            for k in range(nr + ny + nu - 1, nr + ny, -1):
                xi[k] = xi[k - 1]
            xi[nr + ny] = u
        held[i] = u
        out[i] = u


def _ann_mrc_entry(n, t_s, reference, measured, volts, params, state):
    a, b = address_of(params), address_of(state)
    head = f8_array(a, N_SETTINGS)
    h, n_in = int(head[G_HIDDEN]), int(head[G_NR] + head[G_NY] + head[G_NU])
    a += 8 * N_SETTINGS
    w1 = f8_array(a, (h, n_in))
    b1, w2 = f8_array(a + 8 * h * n_in, h), f8_array(a + 8 * (h * n_in + h), h)
    ann_mrc_step(head, w1, b1, w2, f8_array(b, 2), f8_array(b + 16, n),
                 f8_array(b + 16 + 8 * n, (n, n_in)), t_s, carray(reference, n),
                 carray(measured, n), carray(volts, n))


_ANN_MRC_CFUNC = controller_cfunc(_ann_mrc_entry)


class NeuralModelReferenceController(Controller):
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
        settings = [self.nr, self.ny, self.nu, h, activation == "sigmoid", self.sample_time_s,
                    self.supply_voltage_v, self.voltage_limit_v, self.b2]
        self.params = np.concatenate([np.array(settings, dtype=float), self.w1.ravel(),
                                      self.b1, self.w2])
        m = self.n_arms
        self.state = np.zeros(2 + m + m * n)
        self._call: LawCall | None = None  # compute's entry, made at its first call
        self.reset()

    @property
    def hidden(self) -> int:
        return self.b1.size

    def reset(self) -> None:
        # the sample counter (the index of the next sample), the held voltages and the delay
        # lines (N, nr + ny + nu): r[k..k-nr+1], y[k..k-ny+1], u[k-1..k-nu], newest first
        self.state[:] = 0.0

    def network(self, x: np.ndarray) -> np.ndarray:
        """The voltage (V, before the clip) for raw delay vectors x of shape (N, n): the
        compiled network of the control law, row by row
        (``armsim.training.ann_mrc.net.ControllerNet`` is its torch twin, tested equal)."""
        x = np.ascontiguousarray(np.atleast_2d(x), dtype=float)
        out = np.empty(x.shape[0])
        _network_rows(self.w1, self.b1, self.w2, self.b2, self.activation == "sigmoid",
                      self.supply_voltage_v, x, out)
        return out

    def compute(self, t_s: float, reference_rad, measured_rad):
        if self._call is None:
            self._call = LawCall(self.compiled_law(), self.n_arms)
        return self._call(t_s, reference_rad, measured_rad)

    def compiled_law(self) -> CompiledLaw:
        """:func:`ann_mrc_step` for the plant's compiled loop, on this controller's arrays."""
        return CompiledLaw(_ANN_MRC_CFUNC(), self.params, self.state)

    def describe(self) -> dict:
        return {**super().describe(), "sample_time_s": self.sample_time_s,
                "hidden": self.hidden, "activation": self.activation,
                "delays": {"reference": self.nr, "output": self.ny, "control": self.nu},
                "supply_voltage_v": self.supply_voltage_v,
                "reference_model": self.reference_model.to_dict(), **self.info}
