"""The neural-feedforward controller at run time: compiled, one law for one arm (floats) and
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

The law is :func:`ann_arm` (compiled, ``armsim.jit``), one arm at a time: :func:`model_arm`
(the model, the noise, the gains), the network's compiled functions, :func:`feedback_arm` (the
PI, the anti-windup, the payload law), which ``controllers.ann_adaptive`` reuses; the plant's
compiled loop samples it (:meth:`NeuralFeedforwardController.compiled_law`) and ``compute``
calls it from Python.
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray

from armsim.jit import CompiledLaw, LawCall, address_of, clip, controller_cfunc, f8_array, kernel
from armsim.ops import per_arm
from armsim.reference_model import ReferenceModel
from controllers import prefilter as _pf
from controllers.ann.network import N_INPUTS, InverseDynamicsNet, features_of, parts_of
from controllers.base import Controller
from controllers.pid import model_pi
from controllers.prefilter import ModelPrefilter
from controllers.schedules import N_NOISE_STATE, noise_gain_arm, scheduled_gains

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


# The flat params array: these settings, the prefilter's coefficients, the tuned scalars (one
# row per name, one column per arm), then the folded network (wh, bh, ao, lo, co)
G_HIDDEN, G_ALPHA, G_P_LO, G_P_HI, G_DT, G_VMAX = range(6)
N_SETTINGS = 6
KP, KI, GAMMA_I, GAMMA_E, SIGMA0, KI_EXPONENT = range(6)
N_TUNED = 6
# state rows: the prefilter's, then these, then the noise schedule's (controllers.schedules)
INTEGRAL, P_HAT, NOISE = range(_pf.N_STATE, _pf.N_STATE + 3)
N_STATE = NOISE + N_NOISE_STATE


@kernel
def model_arm(g, c, p, s, i, reference_rad, measured_rad):
    """The first half of arm i's sample: the reference model's (y_m, v_m, a_m) (the prefilter
    steps), the noise estimate and the scheduled gains; returns (y_m, v_m, a_m, g, kp_e,
    ki_e) with g the noise factor."""
    dt, y = g[G_DT], measured_rad
    x0, x1 = _pf.advance_arm(c, s, i, reference_rad, y)
    y_m, v_m = _pf.output_of(c, x0, x1), _pf.velocity_of(c, x0, x1)
    a_m = (_pf.velocity_of(c, s[_pf.X0, i], s[_pf.X1, i]) - v_m) / dt
    gain = noise_gain_arm(s, NOISE, i, y, g[G_ALPHA], p[SIGMA0, i])
    kp, ki = scheduled_gains(p[KP, i], p[KI, i], gain, p[KI_EXPONENT, i])
    return y_m, v_m, a_m, gain, kp, ki


@kernel
def feedback_arm(g, s, i, feedforward_v, f1, e, kp, ki, gamma_i, gamma_e, p_lo, p_hi):
    """The second half: u = feedforward + kp e + I + ki e dt with anti-windup, then the
    payload law p_hat += dt f1 (gamma_i I + gamma_e kp e) clipped to [p_lo, p_hi]; returns
    the clipped voltage."""
    dt = g[G_DT]
    u, integral = model_pi(s[INTEGRAL, i], e, kp, ki, dt, g[G_VMAX], feedforward_v)
    s[INTEGRAL, i] = integral
    s[P_HAT, i] = clip(s[P_HAT, i] + dt * f1 * (gamma_i * integral + gamma_e * kp * e),
                       p_lo, p_hi)
    return clip(u, -g[G_VMAX], g[G_VMAX])


@kernel
def ann_arm(g, c, p, wh, bh, ao, lo, co, s, i, reference_rad, measured_rad, z, h):
    """Arm i's voltage (V) for one sample (the module docstring's law); ``z`` (7,) and ``h``
    (2H,) scratch."""
    y_m, v_m, a_m, _, kp, ki = model_arm(g, c, p, s, i, reference_rad, measured_rad)
    features_of(y_m, v_m, a_m, 1.0, 1.0, z)
    f0, f1 = parts_of(wh, bh, ao, lo, co, z, h)
    return feedback_arm(g, s, i, f0 + s[P_HAT, i] * f1, f1, y_m - measured_rad, kp, ki,
                        p[GAMMA_I, i], p[GAMMA_E, i], g[G_P_LO], g[G_P_HI])


@kernel
def _ann_all(g, c, p, wh, bh, ao, lo, co, s, reference, measured, out) -> None:
    z, h = np.empty(N_INPUTS), np.empty(bh.size)
    for i in range(out.size):
        out[i] = ann_arm(g, c, p, wh, bh, ao, lo, co, s, i, reference[i], measured[i], z, h)


def _ann_entry(n, t_s, reference, measured, volts, params, state):
    # the flat params array's parts, in order (see the layout above)
    a = address_of(params)
    g = f8_array(a, N_SETTINGS)
    h2 = 2 * int(g[G_HIDDEN])
    a += 8 * N_SETTINGS
    c = f8_array(a, _pf.N_COEFFICIENTS)
    a += 8 * _pf.N_COEFFICIENTS
    p = f8_array(a, (N_TUNED, n))
    a += 8 * N_TUNED * n
    wh = f8_array(a, (N_INPUTS, h2))
    a += 8 * N_INPUTS * h2
    bh = f8_array(a, h2)
    a += 8 * h2
    ao = f8_array(a, (h2, 2))
    a += 16 * h2
    lo = f8_array(a, (N_INPUTS, 2))
    a += 16 * N_INPUTS
    _ann_all(g, c, p, wh, bh, ao, lo, f8_array(a, 2), carray(state, (N_STATE, n)),
                carray(reference, n), carray(measured, n), carray(volts, n))


_ANN_CFUNC = controller_cfunc(_ann_entry)


def check_named(scalars: dict, tuned, fixed, limits: dict, what: str = "scalar") -> None:
    """Every name of ``tuned`` and ``fixed`` present in ``scalars``, finite and within
    ``limits`` (name -> (low, high); arrays: every element; a fixed one a single number).

    Raises:
        ValueError: the first that is not, by name.
    """
    for name in (*tuned, *fixed):
        if name not in scalars:
            raise ValueError(f"missing {what} {name}")
        v = scalars[name]
        arr = None if isinstance(v, bool) else np.asarray(v, dtype=float)
        lo, hi = limits[name]
        if arr is None or not (np.all(np.isfinite(arr)) and np.all((arr >= lo) & (arr <= hi))):
            raise ValueError(f"{what} {name} must be a number in [{lo:g}, {hi:g}], got {v!r}")
        if name in fixed and arr.ndim:
            raise ValueError(f"{what} {name} must be one number, got {v!r}")


def check_scalars(scalars: dict) -> None:
    """Every tuned and fixed scalar present, finite and within :data:`LIMITS` (arrays: every
    element); p_min <= p0 <= p_max.

    Raises:
        ValueError: the first that is not, by name.
    """
    check_named(scalars, TUNED, FIXED, LIMITS)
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
        n = self.n_arms
        self.scalars = {k: scalars[k] for k in (*TUNED, *FIXED)}
        for k in TUNED:
            setattr(self, "_" + k, per_arm(scalars[k], n, k))
        self._p0 = float(scalars["initial_payload_kg"])
        self._p_lo, self._p_hi = float(scalars["payload_min_kg"]), float(scalars["payload_max_kg"])
        self._alpha = 1.0 - math.exp(-self.dt_s / float(scalars["noise_tau_s"]))
        self.reference_model = reference_model or ReferenceModel()
        self.prefilter = ModelPrefilter(self.reference_model, self.dt_s)
        self.info = dict(info or {})
        tuned = np.array([np.broadcast_to(getattr(self, "_" + k), (n,)) for k in TUNED])
        settings = [net.hidden, self._alpha, self._p_lo, self._p_hi, self.dt_s,
                    self.voltage_limit_v]
        self.params = np.concatenate([np.array(settings, dtype=float),
                                      self.prefilter.coefficients, tuned.ravel()]
                                     + [np.ravel(a) for a in net.folded])
        self.state = np.zeros((N_STATE, n))
        self.prefilter.state = self.state[:_pf.N_STATE]  # shared (again after unpickling)
        self._call: LawCall | None = None  # compute's entry, made at its first call
        self.reset()

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.prefilter.state = self.state[:_pf.N_STATE]

    def reset(self) -> None:
        self.state[:] = 0.0  # the prefilter at rest at the first reading, no readings yet
        self.state[P_HAT] = self._p0

    @property
    def payload_estimate_kg(self):
        """The payload estimate p_hat now (kg)."""
        return self._row(P_HAT)

    @property
    def _integral(self):
        """The integrator (V)."""
        return self._row(INTEGRAL)

    def compute(self, t_s: float, reference_rad, measured_rad):
        if self._call is None:
            self._call = LawCall(self.compiled_law(), self.n_arms)
        return self._call(t_s, reference_rad, measured_rad)

    def compiled_law(self) -> CompiledLaw:
        """:func:`ann_arm` for the plant's compiled loop, on this controller's arrays."""
        return CompiledLaw(_ANN_CFUNC(), self.params, self.state)

    def describe(self) -> dict:
        def plain(v):
            return v if isinstance(v, float | int) else np.asarray(v).tolist()

        return {**super().describe(), "hidden": self.net.hidden, "sample_time_s": self.dt_s,
                "scalars": {k: plain(v) for k, v in self.scalars.items()},
                "reference_model": self.reference_model.to_dict(), **self.info}
