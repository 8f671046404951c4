"""PID position controller in volts, with the study's gains as defaults.

    u = kp e + ki integral(e) - kd * D(s) y,   D(s) = s / (tau_d s + 1),   e = r - y

The derivative acts on the measurement (no kick on reference steps) through a first-order
filter (backward Euler). Anti-windup by conditional integration: while the output saturates,
the integrator does not grow in the direction that deepens the saturation.

Discretely, at each sample (the integral includes the current error, forward rectangles)::

    D_k = a D_{k-1} - kd / (tau_d + dt) (y_k - y_{k-1}),   a = tau_d / (tau_d + dt)
    u_k = kp e_k + I_{k-1} + ki e_k dt + D_k (+ F_k),   I_k = I_{k-1} + ki e_k dt unless blocked

(F_k: an optional feedforward voltage, zero here; ``controllers.pid2dof`` passes one.)

One law for one arm (floats) and for N arms (arrays, gains may differ per arm): the tuner
evaluates many gain sets in one batched plant with it.
"""

from __future__ import annotations

import math

import numpy as np

from armsim.ops import ops_for, per_arm
from controllers.base import Controller

# The study's gains: kp V/rad, ki V/(rad*s), kd V/(rad/s). The one place they are written.
STUDY_GAINS = {"kp": 25.0, "ki": 17.0, "kd": 11.0}
DERIVATIVE_FILTER_S = 0.005  # tau_d of the derivative's first-order filter (s)
MAX_GAIN = 1e4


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
        self._ops = ops_for(n_arms)
        self.kp, self.ki, self.kd = (per_arm(g, n_arms, n) for n, g in (("kp", kp), ("ki", ki),
                                                                        ("kd", kd)))
        self.tau_d = float(derivative_filter_s)
        self._d_keep = self.tau_d / (self.tau_d + self.dt_s)  # filter memory
        self._d_gain = self.kd / (self.tau_d + self.dt_s)
        self.reset()

    def reset(self) -> None:
        self._integral = self._ops.zeros(self.n_arms)  # V
        self._d = self._ops.zeros(self.n_arms)  # V
        self._y_prev = None

    def compute(self, t_s: float, reference_rad, measured_rad, feedforward_v=0.0):
        """The voltage for one sample; ``feedforward_v`` (V, default 0) is added before the
        saturation, so the anti-windup sees it (``controllers.pid2dof`` uses it)."""
        ops = self._ops
        e = reference_rad - measured_rad
        y_prev = measured_rad if self._y_prev is None else self._y_prev
        self._d = self._d_keep * self._d - self._d_gain * (measured_rad - y_prev)
        self._y_prev = measured_rad
        inc = self.ki * e * self.dt_s
        u = self.kp * e + self._integral + inc + self._d + feedforward_v
        vmax = self.voltage_limit_v
        blocked = (abs(u) > vmax) & (inc * u > 0)  # would deepen the saturation
        self._integral = self._integral + ops.where(blocked, 0.0, inc)
        return ops.clip(u, -vmax, vmax)

    def describe(self) -> dict:
        def plain(g):
            return g if isinstance(g, float) else np.asarray(g).tolist()

        return {**super().describe(), "kp_v_per_rad": plain(self.kp),
                "ki_v_per_rad_s": plain(self.ki), "kd_v_s_per_rad": plain(self.kd),
                "derivative_filter_s": self.tau_d, "derivative_on": "measurement",
                "anti_windup": "conditional integration"}
