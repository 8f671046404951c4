"""PID position controller in volts, with the study's gains as defaults.

    u = kp e + ki integral(e) - kd * D(s) y,   D(s) = s / (tau_d s + 1),   e = r - y

The derivative acts on the measurement (no kick on reference steps) through a first-order
filter (backward Euler). Anti-windup by conditional integration: while the output saturates,
the integrator does not grow in the direction that deepens the saturation.

Discretely, at each sample (the integral includes the current error, forward rectangles)::

    D_k = a D_{k-1} - kd / (tau_d + dt) (y_k - y_{k-1}),   a = tau_d / (tau_d + dt)
    u_k = kp e_k + I_{k-1} + ki e_k dt + D_k (+ F_k),   I_k = I_{k-1} + ki e_k dt unless blocked

(F_k: an optional feedforward voltage, zero here; ``controllers.pid2dof`` passes one.)

One law for one arm and for N arms (gains may differ per arm): :func:`pid_arm`, compiled
(``armsim.jit``), on one arm's floats, in a loop over the arms. The plant's compiled loop
samples it through :meth:`PID.compiled_law`; :meth:`PID.compute` calls the same function from
Python. The tuner evaluates many gain sets in one batched plant with it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray

from armsim.jit import CompiledLaw, LawCall, clip, controller_cfunc, helper, kernel
from armsim.ops import per_arm
from controllers.base import Controller

# The study's gains: kp V/rad, ki V/(rad*s), kd V/(rad/s). The one place they are written.
STUDY_GAINS = {"kp": 25.0, "ki": 17.0, "kd": 11.0}
DERIVATIVE_FILTER_S = 0.005  # tau_d of the derivative's first-order filter (s)
MAX_GAIN = 1e4
# PID.params rows and PID.state rows (one column per arm)
KP, KI, D_KEEP, D_GAIN, DT, VMAX = range(6)
N_PARAMS = 6
INTEGRAL, DERIVATIVE, Y_PREV, STARTED = range(4)
N_STATE = 4


@helper
def integrate(integral, inc, u, vmax):
    """Conditional integration: the integrator after a sample whose output before the clip is
    ``u`` and whose increment is ``inc``; it holds while the output saturates and the
    increment would deepen the saturation. Every law with an integrator here uses it (and
    the C export prints it from this source)."""
    blocked = abs(u) > vmax and inc * u > 0  # would deepen the saturation
    return integral + (0.0 if blocked else inc)


@helper
def model_pi(integral, e, kp, ki, dt, vmax, feedforward_v):
    """The PI on a model's error ``e`` around a feedforward (``ctff``, ``ann``): (u before
    the clip, the integrator after), u = feedforward + kp e + I + ki e dt."""
    inc = ki * e * dt
    u = feedforward_v + kp * e + integral + inc
    return u, integrate(integral, inc, u, vmax)


@kernel
def pid_arm(p, s, i, reference_rad, measured_rad, feedforward_v):
    """Arm i's voltage for one sample (V): the law of the module docstring on the params
    ``p`` and the state ``s`` (rows above), ``feedforward_v`` added before the saturation."""
    e = reference_rad - measured_rad
    y_prev = measured_rad if s[STARTED, i] == 0.0 else s[Y_PREV, i]
    d = p[D_KEEP, i] * s[DERIVATIVE, i] - p[D_GAIN, i] * (measured_rad - y_prev)
    s[DERIVATIVE, i], s[Y_PREV, i], s[STARTED, i] = d, measured_rad, 1.0
    inc = p[KI, i] * e * p[DT, i]
    u = p[KP, i] * e + s[INTEGRAL, i] + inc + d + feedforward_v
    vmax = p[VMAX, i]
    s[INTEGRAL, i] = integrate(s[INTEGRAL, i], inc, u, vmax)
    return clip(u, -vmax, vmax)


@kernel
def _pid_all(p, s, reference, measured, feedforward, out) -> None:
    for i in range(out.size):
        out[i] = pid_arm(p, s, i, reference[i], measured[i], feedforward[i])


def _pid_entry(n, t_s, reference, measured, volts, params, state):
    p, s = carray(params, (N_PARAMS, n)), carray(state, (N_STATE, n))
    r, y, out = carray(reference, n), carray(measured, n), carray(volts, n)
    for i in range(n):
        out[i] = pid_arm(p, s, i, r[i], y[i], 0.0)


_PID_CFUNC = controller_cfunc(_pid_entry)


def arm_arrays(value, n: int) -> np.ndarray:
    """(n,) float64, C order, from a float or one value per arm."""
    return np.ascontiguousarray(np.broadcast_to(np.asarray(value, dtype=float), (n,)))


def check_gain(name: str, value) -> None:
    arr = np.asarray(value, dtype=float) if not isinstance(value, bool) else None
    if arr is None or not (np.all(np.isfinite(arr)) and np.all((arr >= 0) & (arr <= MAX_GAIN))):
        raise ValueError(f"{name} must be a finite gain in [0, {MAX_GAIN:g}], got {value!r}")


class PID(Controller):
    """Discrete PID on the measurement's derivative, with conditional-integration anti-windup.

    Args:
        dt_s: sample time (s).
        voltage_limit_v: output saturation (V).
        kp: V/rad. ki: V/(rad*s). kd: V/(rad/s). Defaults: the study's 25, 17, 11 (a value
            for every arm, or one per arm).
        derivative_filter_s: tau_d (s) of the derivative's first-order filter.
        n_arms: arms driven at once (compute takes and returns (n_arms,) arrays if > 1).
    """

    name = "pid"

    def __init__(self, dt_s: float, voltage_limit_v: float, kp: float = STUDY_GAINS["kp"],
                 ki: float = STUDY_GAINS["ki"], kd: float = STUDY_GAINS["kd"],
                 derivative_filter_s: float = DERIVATIVE_FILTER_S, n_arms: int = 1) -> None:
        super().__init__(dt_s, voltage_limit_v)
        for n, g in (("kp", kp), ("ki", ki), ("kd", kd)):
            check_gain(n, g)
        if not (isinstance(derivative_filter_s, int | float)
                and math.isfinite(derivative_filter_s) and derivative_filter_s >= 0):
            raise ValueError(f"derivative_filter_s must be >= 0, got {derivative_filter_s!r}")
        self.n_arms = n_arms
        self.kp, self.ki, self.kd = (per_arm(g, n_arms, n) for n, g in (("kp", kp), ("ki", ki),
                                                                        ("kd", kd)))
        self.tau_d = float(derivative_filter_s)
        self.params = np.zeros((N_PARAMS, n_arms))
        p = self.params
        p[KP], p[KI], p[DT], p[VMAX] = self.kp, self.ki, self.dt_s, self.voltage_limit_v
        p[D_KEEP] = self.tau_d / (self.tau_d + self.dt_s)  # filter memory
        p[D_GAIN] = self.kd / (self.tau_d + self.dt_s)
        # the state; a composing controller (controllers.pid2dof) may point it into its own
        self.state = np.zeros((N_STATE, n_arms))
        self._out = np.zeros(n_arms)
        self._call: LawCall | None = None
        self.reset()

    @property
    def _integral(self):
        """The integrator (V)."""
        x = self.state[INTEGRAL]
        return float(x[0]) if self.n_arms == 1 else x.copy()

    def reset(self) -> None:
        self.state[:] = 0.0  # integrator, derivative (V), last reading: none yet

    def compute(self, t_s: float, reference_rad, measured_rad, feedforward_v=0.0):
        """The voltage for one sample; ``feedforward_v`` (V, default 0) is added before the
        saturation, so the anti-windup sees it (``controllers.pid2dof`` uses it)."""
        n = self.n_arms
        if not np.any(feedforward_v):  # the compiled loop's own entry
            if self._call is None or self._call.state is not self.state:
                self._call = LawCall(self.compiled_law(), n)
            return self._call(t_s, reference_rad, measured_rad)
        _pid_all(self.params, self.state, arm_arrays(reference_rad, n),
                 arm_arrays(measured_rad, n), arm_arrays(feedforward_v, n), self._out)
        return float(self._out[0]) if n == 1 else self._out.copy()

    def compiled_law(self) -> CompiledLaw:
        """:func:`pid_arm` for the plant's compiled loop, on this controller's arrays."""
        return CompiledLaw(_PID_CFUNC(), self.params, self.state)

    def describe(self) -> dict:
        def plain(g):
            return g if isinstance(g, float) else np.asarray(g).tolist()

        return {**super().describe(), "kp_v_per_rad": plain(self.kp),
                "ki_v_per_rad_s": plain(self.ki), "kd_v_s_per_rad": plain(self.kd),
                "derivative_filter_s": self.tau_d, "derivative_on": "measurement",
                "anti_windup": "conditional integration"}
