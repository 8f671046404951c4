"""PID position controller in volts, with the study's gains as defaults.

    u = kp e + ki integral(e) - kd * D(s) y,   D(s) = s / (tau_d s + 1),   e = r - y

The derivative acts on the measurement (no kick on reference steps) through a first-order
filter (backward Euler). Anti-windup by conditional integration: while the output saturates,
the integrator does not grow in the direction that deepens the saturation.
"""

from __future__ import annotations

import math

from controllers.base import Controller

STUDY_GAINS = {"kp": 25.0, "ki": 17.0, "kd": 11.0}  # V/rad, V/(rad*s), V/(rad/s)


class PID(Controller):
    """Discrete PID.

    Args:
        dt_s: sample time (s).
        voltage_limit_v: output saturation (V).
        kp: V/rad. ki: V/(rad*s). kd: V/(rad/s). Defaults: the study's 25, 17, 11.
        derivative_filter_s: tau_d (s) of the derivative's first-order filter.
    """

    name = "pid"

    def __init__(self, dt_s: float, voltage_limit_v: float, kp: float = 25.0, ki: float = 17.0,
                 kd: float = 11.0, derivative_filter_s: float = 0.005) -> None:
        super().__init__(dt_s, voltage_limit_v)
        for n, g in (("kp", kp), ("ki", ki), ("kd", kd)):
            if not (isinstance(g, int | float) and math.isfinite(g) and 0 <= g <= 1e4):
                raise ValueError(f"{n} must be a finite gain in [0, 10000], got {g!r}")
        if not (math.isfinite(derivative_filter_s) and derivative_filter_s >= 0):
            raise ValueError(f"derivative_filter_s must be >= 0, got {derivative_filter_s!r}")
        self.kp, self.ki, self.kd = float(kp), float(ki), float(kd)
        self.tau_d = float(derivative_filter_s)
        a = self.tau_d / (self.tau_d + self.dt_s)
        self._d_keep = a  # filter memory
        self._d_gain = self.kd / (self.tau_d + self.dt_s)
        self.reset()

    def reset(self) -> None:
        self._integral = 0.0  # V
        self._d = 0.0  # V
        self._y_prev: float | None = None

    def compute(self, t_s: float, reference_rad: float, measured_rad: float) -> float:
        e = reference_rad - measured_rad
        y_prev = measured_rad if self._y_prev is None else self._y_prev
        self._d = self._d_keep * self._d - self._d_gain * (measured_rad - y_prev)
        self._y_prev = measured_rad
        inc = self.ki * e * self.dt_s
        u = self.kp * e + self._integral + inc + self._d
        vmax = self.voltage_limit_v
        if u > vmax:
            if inc < 0:
                self._integral += inc
            return vmax
        if u < -vmax:
            if inc > 0:
                self._integral += inc
            return -vmax
        self._integral += inc
        return u

    def describe(self) -> dict:
        return {**super().describe(), "kp_v_per_rad": self.kp, "ki_v_per_rad_s": self.ki,
                "kd_v_s_per_rad": self.kd, "derivative_filter_s": self.tau_d,
                "derivative_on": "measurement", "anti_windup": "conditional integration"}
