"""The neural-feedforward controller at run time: plain numpy, one law for one arm (floats) and
N arms ((N,) arrays).

At each sample, with y the encoder reading and dt the control period::

    reference model (prefilter):   y_m, v_m at k, a_m = (v_m[k+1] - v_m[k]) / dt
    noise level:                   d2 = y[k] - 2 y[k-1] + y[k-2],
                                   s2 += (1 - exp(-dt / tau)) (d2^2 / 6 - s2)
    noise-scheduled gains:         g = 1 / (1 + sqrt(s2) / sigma0),  kp_e = kp g,  ki_e = ki g^q
    feedforward:                   f0, f1 = network(y_m, v_m, a_m)     (controllers.ann.network)
    PI on the model error:         e = y_m - y,  u = f0 + p_hat f1 + kp_e e + I + ki_e e dt
    anti-windup:                   I += ki_e e dt unless |u| > V_max and the step deepens it
    payload estimate:              p_hat += dt f1 (gamma_i I + gamma_e kp_e e),  clipped to
                                   [p_min, p_max]
    output:                        clip(u, -V_max, V_max)

* **Feedforward from the model only.** The network sees the reference model's states, never
  the measurement: it passes no sensor noise and cannot kick the arm the wrong way.
* **Integral action.** The integrator removes any steady error the network leaves.
* **Seeing the load.** The payload enters the network linearly, and p_hat is adapted by
  feedback-error learning (Kawato): the feedback command is the feedforward's error signal,
  f1 = dV/dp its regressor. At rest the integrator holds exactly the voltage the feedforward
  is missing, so p_hat takes it over.
* **Noise-scheduled gains.** The sensor noise is estimated from the second difference of the
  reading (the arm's own motion adds about a * dt^2, some 1e-5 rad per sample, against 2.4e-3
  rad for 1e-3 rad of noise); with the feedforward doing the work, the feedback can run at
  lower gain as the noise rises, where a fixed-gain PID has one compromise for all.

The tuned scalars (kp, ki, gamma_i, gamma_e, sigma0, q) come from the checkpoint; each may be
one value per arm (a tuner's population in one batched plant).
"""

from __future__ import annotations

import math

import numpy as np

from armsim.ops import ops_for, per_arm
from armsim.reference_model import ReferenceModel
from controllers.ann.network import InverseDynamicsNet, features
from controllers.base import Controller
from controllers.prefilter import ModelPrefilter

# The tuned scalars: name -> (unit, what)
TUNED = {
    "kp": ("V/rad", "proportional gain at no noise"),
    "ki": ("V/(rad*s)", "integral gain at no noise"),
    "gamma_i": ("kg/(V^2*s)", "payload adaptation rate on the integrator"),
    "gamma_e": ("kg/(V^2*s)", "payload adaptation rate on the proportional term"),
    "sigma0_rad": ("rad", "noise level at which the gains halve"),
    "ki_exponent": ("1", "the integral gain falls as g to this power"),
}
# Fixed settings: name -> default
FIXED = {"noise_tau_s": 0.2, "initial_payload_kg": 0.75, "payload_min_kg": 0.0,
         "payload_max_kg": 2.0}
LIMITS = {"kp": (0.0, 1e4), "ki": (0.0, 1e4), "gamma_i": (0.0, 1e6), "gamma_e": (0.0, 1e6),
          "sigma0_rad": (1e-9, 10.0), "ki_exponent": (0.0, 10.0), "noise_tau_s": (1e-4, 100.0),
          "initial_payload_kg": (0.0, 100.0), "payload_min_kg": (0.0, 100.0),
          "payload_max_kg": (0.0, 100.0)}


def check_scalars(scalars: dict) -> None:
    """Every tuned and fixed scalar present, finite and within :data:`LIMITS` (arrays: every
    element); p_min <= p0 <= p_max.

    Raises:
        ValueError: the first that is not, by name.
    """
    for name in (*TUNED, *FIXED):
        if name not in scalars:
            raise ValueError(f"missing scalar {name}")
        v = scalars[name]
        arr = None if isinstance(v, bool) else np.asarray(v, dtype=float)
        lo, hi = LIMITS[name]
        if arr is None or not (np.all(np.isfinite(arr)) and np.all((arr >= lo) & (arr <= hi))):
            raise ValueError(f"scalar {name} must be a number in [{lo:g}, {hi:g}], got {v!r}")
        if name in FIXED and arr.ndim:
            raise ValueError(f"scalar {name} must be one number, got {v!r}")
    if not (scalars["payload_min_kg"] <= scalars["initial_payload_kg"]
            <= scalars["payload_max_kg"]):
        raise ValueError("need payload_min_kg <= initial_payload_kg <= payload_max_kg")


class NeuralFeedforwardController(Controller):
    """PI on the reference model's error with a neural inverse-dynamics feedforward, an online
    payload estimate and noise-scheduled gains (see the module docstring).

    Args:
        net: the inverse-dynamics network.
        scalars: every name of :data:`TUNED` (a value, or one per arm) and :data:`FIXED`.
        dt_s: the control period (s).
        voltage_limit_v: output saturation (V).
        reference_model: the model the setpoint follows (default wn = 3 rad/s, zeta = 1).
        info: what :meth:`describe` adds (checkpoint, metadata).
        n_arms: arms driven at once.
    """

    name = "ann"

    def __init__(self, net: InverseDynamicsNet, scalars: dict, dt_s: float,
                 voltage_limit_v: float, reference_model: ReferenceModel | None = None,
                 info: dict | None = None, n_arms: int = 1) -> None:
        super().__init__(dt_s, voltage_limit_v)
        check_scalars(scalars)
        self.net, self.n_arms = net, int(n_arms)
        self.scalars = {k: scalars[k] for k in (*TUNED, *FIXED)}
        self._ops = ops_for(self.n_arms)
        for k in TUNED:
            setattr(self, "_" + k, per_arm(scalars[k], self.n_arms, k))
        self._p0 = float(scalars["initial_payload_kg"])
        self._p_lo, self._p_hi = float(scalars["payload_min_kg"]), float(scalars["payload_max_kg"])
        self._alpha = 1.0 - math.exp(-self.dt_s / float(scalars["noise_tau_s"]))
        self.reference_model = reference_model or ReferenceModel()
        self.prefilter = ModelPrefilter(self.reference_model, self.dt_s)
        self.info = dict(info or {})
        self.reset()

    def reset(self) -> None:
        ops, n = self._ops, self.n_arms
        self.prefilter.reset()
        self._integral = ops.zeros(n)  # V
        self.payload_estimate_kg = ops.full(n, self._p0)
        self._s2 = ops.zeros(n)  # the noise variance estimate, rad^2
        self._y1 = self._y2 = None

    def compute(self, t_s: float, reference_rad, measured_rad):
        ops, dt, y = self._ops, self.dt_s, measured_rad
        pf = self.prefilter
        x0, x1 = pf.advance(reference_rad, y)
        y_m, v_m = pf.output(x0, x1), pf.velocity(x0, x1)
        a_m = (pf.next_velocity() - v_m) / dt
        if self._y1 is None:
            self._y1 = self._y2 = y
        d2 = y - 2.0 * self._y1 + self._y2
        self._y2, self._y1 = self._y1, y
        self._s2 = self._s2 + self._alpha * (d2 * d2 / 6.0 - self._s2)
        g = 1.0 / (1.0 + self._s2**0.5 / self._sigma0_rad)
        kp, ki = self._kp * g, self._ki * g**self._ki_exponent
        f0, f1 = self.net.parts(features(y_m, v_m, a_m))
        if self.n_arms == 1:
            f0, f1 = float(f0[0]), float(f1[0])
        e = y_m - y
        inc = ki * e * dt
        u = f0 + self.payload_estimate_kg * f1 + kp * e + self._integral + inc
        vmax = self.voltage_limit_v
        blocked = (abs(u) > vmax) & (inc * u > 0)  # would deepen the saturation
        self._integral = self._integral + ops.where(blocked, 0.0, inc)
        self.payload_estimate_kg = ops.clip(
            self.payload_estimate_kg + dt * f1 * (self._gamma_i * self._integral
                                                  + self._gamma_e * kp * e),
            self._p_lo, self._p_hi)
        return ops.clip(u, -vmax, vmax)

    def describe(self) -> dict:
        def plain(v):
            return v if isinstance(v, float | int) else np.asarray(v).tolist()

        return {**super().describe(), "hidden": self.net.hidden, "sample_time_s": self.dt_s,
                "scalars": {k: plain(v) for k, v in self.scalars.items()},
                "reference_model": self.reference_model.to_dict(), **self.info}
