"""The adaptive neural controller at run time: ``ann``'s law plus a linear layer on the
network's own hidden units whose weights adapt online (Neural-Fly's structure: a basis learned
offline, its last layer adapted in the loop), compiled like ``ann_arm``.

At each sample, with ``ann``'s reference model (y_m, v_m, a_m), noise factor g and scheduled
gains kp_e, ki_e (``controllers.ann.policy.model_arm``)::

    basis:        h = (tanh(W^T z + b), 1)                 the network's 2H hidden units and
                                                           a bias (controllers.ann.network)
                  s = tanh(v_m / v_s),  phi = (h (1 + s) / 2,  h (1 - s) / 2)   (K = 4H + 2)
    feedforward:  u_ff = f0 + p_hat f1 + theta . phi
    PI:           u = u_ff + kp_e e + I + ki_e e dt, anti-windup (ann's feedback_arm)
    payload:      p_hat += dt f1 (gamma_pi |s| I + gamma_pe kp_e e),  clipped to [0, p_max]
    weights:      r = kp_e e + beta |s| I                  (the feedback's voltage: the error
                                                           of the feedforward)
                  w = tanh(|v_m| / v_a)                    (the speed gate: 0 at rest)
                  theta += dt (gamma g^m w r phi / (1 + |phi|^2) - sigma (theta - theta0))
                  theta = theta0 + (theta - theta0) min(1, rho / |theta - theta0|)

* **The basis** is the offline network's hidden layer (both parts' units), split by the sign
  of the model's speed (v_s = 1e-4 rad/s: the model's speed carries no noise, so the split can
  be sharp): Coulomb friction and the gear's quadrant switch with that sign, which the
  network's smooth tanh(v / 0.03) input cannot follow at the slow end of every move.
* **The prior theta0** is fitted offline (``armsim.training.ann_adaptive``): the weights that
  make the feedforward fit identification data of the datasheet plant best, slow samples
  included; the online law starts from it and leaks back to it.
* **The law** is feedback-error learning (Kawato) on the whole last layer: the PI's output is
  the voltage the feedforward lacks, phi its regressor; normalised by 1 + |phi|^2, scaled down
  by the noise factor g to the power m, learning from the integrator only while the model
  moves (|s|: at rest the gear's static band holds a range of currents, so what the
  integrator holds there is not the model's error; the same gate on the payload law's
  integrator share), only while the model moves faster than about v_a = 0.05 rad/s (w: at a
  hold the loop is then ``ann``'s PI with a constant feedforward, the loop its gate passed;
  without w, weights adapting on the hold's error limit-cycled at 1.5-2 kg), with
  sigma-modification (leakage to theta0) and a projection onto the ball of radius rho around
  theta0.
* **Adaptation off** (``adapt=False``) is ``ann``'s law exactly: no basis term, ``ann``'s
  payload rates and range; ``tests/test_ann_adaptive.py`` checks the bits.

**Why it stays bounded** (the stability argument, docs/adaptive.md). (1) *Always*: the
projection keeps |theta - theta0| <= rho and p_hat in [0, p_max] whatever the excitation,
noise or plant, and phi and f0, f1 are bounded functions of the reference model's bounded
states, so the feedforward is bounded and the loop is ``ann``'s PI loop driven by a bounded
input. (2) *Where the feedforward error is linear in the weights* (r = phi . (theta* - theta)
+ d, |d| <= d_max: the premise of feedback-error learning, that the PI supplies what the
feedforward misses), V = |theta - theta*|^2 / (2 gamma g^m) has, inside the ball,
V' = -(phi . theta~)^2 / (1 + |phi|^2) - (sigma / gamma g^m) theta~ . (theta - theta0) + ...,
so with sigma-modification V' < 0 outside a ball of radius about
|theta* - theta0| + d_max / sigma: uniformly ultimately bounded (Ioannou and Sun, *Robust
Adaptive Control*, 1996, section 8.5), and the projection never increases V (theta* inside the
ball). (3) *Coupled to the loop*: near a hold the weights add gamma g^m |phi|^2 / (1 + |phi|^2)
< gamma g^m to the rate Gamma_e of ``controllers.ctff``'s hold quartic; ``ctff``'s Routh
conditions bound it, and the selection gate checks the loop for limit cycles.

The tuned rates may be one value per arm (a tuner's population in one batched plant).
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray

from armsim.jit import CompiledLaw, address_of, controller_cfunc, f8_array, kernel
from armsim.ops import per_arm
from armsim.reference_model import ReferenceModel
from controllers import prefilter as _pf
from controllers.ann import policy as _ann
from controllers.ann.network import (
    N_INPUTS,
    InverseDynamicsNet,
    features_of,
    hidden_of,
    outputs_of,
)

# The adaptive layer's tuned scalars: name -> (unit, what)
ADAPTIVE = {
    "gamma_theta": ("1/s", "the weights' adaptation rate"),
    "integral_share": ("1", "beta: the integrator's share in the weights' error signal"),
    "leak_per_s": ("1/s", "sigma: the leakage of the weights back to the prior"),
    "noise_exponent": ("1", "m: the weights' rate falls as the noise factor to this power"),
    "gamma_i_moving": ("kg/(V^2*s)", "the payload rate on the integrator, while moving"),
    "gamma_e_adaptive": ("kg/(V^2*s)", "the payload rate on the proportional term"),
}
# Fixed settings of the adaptive layer: name -> default
ADAPTIVE_FIXED = {"sign_speed_rad_s": 1e-4, "adapt_speed_rad_s": 0.05, "radius_v": 3.0,
                  "payload_max_adaptive_kg": 3.0}
ADAPTIVE_LIMITS = {"gamma_theta": (0.0, 1e4), "integral_share": (0.0, 100.0),
                   "leak_per_s": (0.0, 1e3), "noise_exponent": (0.0, 20.0),
                   "gamma_i_moving": (0.0, 1e6), "gamma_e_adaptive": (0.0, 1e6),
                   "sign_speed_rad_s": (1e-9, 10.0), "adapt_speed_rad_s": (1e-9, 10.0),
                   "radius_v": (0.0, 1e3),
                   "payload_max_adaptive_kg": (0.0, 100.0)}

# The flat params array: ann's (controllers.ann.policy), then these settings, the tuned rates
# (one row per name, one column per arm) and theta0 (K)
A_ON, A_SIGN_SPEED, A_ADAPT_SPEED, A_RADIUS, A_P_HI = range(5)
N_ASETTINGS = 5
GAMMA_TH, BETA, LEAK, NOISE_EXP, GAMMA_PI, GAMMA_PE = range(6)
N_ATUNED = 6
# state rows: ann's, then the weights theta (K rows)
THETA = _ann.N_STATE


def basis_size(hidden: int) -> int:
    """K, the basis of a network with ``hidden`` units per part: (2H + 1) units, twice."""
    return 2 * (2 * hidden + 1)


@kernel
def basis_of(wh, bh, z, sign_speed_rad_s, v_m, phi):
    """The basis phi (K,) of one row of raw features z at the model's speed v_m; returns
    |s|, s = tanh(v_m / v_s) (1 while the model moves, 0 at rest)."""
    hidden_of(wh, bh, z, phi)  # the hidden units into phi[:2H]
    return split_basis(phi, bh.size, sign_speed_rad_s, v_m)


@kernel
def split_basis(phi, m, sign_speed_rad_s, v_m):
    """The hidden units phi[:m] and a bias, split by the sign of the model's speed, into the
    basis phi (K,); returns |s| (:func:`basis_of`)."""
    phi[m] = 1.0
    sv = np.tanh(v_m * (1.0 / sign_speed_rad_s))
    up, down = 0.5 + 0.5 * sv, 0.5 - 0.5 * sv
    for j in range(m + 1):
        phi[m + 1 + j] = phi[j] * down
        phi[j] = phi[j] * up
    return abs(sv)


@kernel
def adaptive_arm(g, c, p, wh, bh, ao, lo, co, ag, ap, theta0, s, i, reference_rad,
                 measured_rad, z, phi):
    """Arm i's voltage (V) for one sample (the module docstring's law); ``z`` (7,) and
    ``phi`` (K,) scratch."""
    y_m, v_m, a_m, gain, kp, ki = _ann.model_arm(g, c, p, s, i, reference_rad, measured_rad)
    features_of(y_m, v_m, a_m, 1.0, 1.0, z)
    hidden_of(wh, bh, z, phi)  # the hidden units into phi[:2H], once for both uses
    f0, f1 = outputs_of(phi, ao, lo, co, z)
    e = y_m - measured_rad
    if ag[A_ON] == 0.0:  # ann's law
        return _ann.feedback_arm(g, s, i, f0 + s[_ann.P_HAT, i] * f1, f1, e, kp, ki,
                                 p[_ann.GAMMA_I, i], p[_ann.GAMMA_E, i], g[_ann.G_P_LO],
                                 g[_ann.G_P_HI])
    moving = split_basis(phi, bh.size, ag[A_SIGN_SPEED], v_m)
    k = phi.size
    learned, norm2 = 0.0, 1.0
    for j in range(k):
        learned += s[THETA + j, i] * phi[j]
        norm2 += phi[j] * phi[j]
    u = _ann.feedback_arm(g, s, i, f0 + s[_ann.P_HAT, i] * f1 + learned, f1, e, kp, ki,
                          ap[GAMMA_PI, i] * moving, ap[GAMMA_PE, i], g[_ann.G_P_LO],
                          ag[A_P_HI])
    dt = g[_ann.G_DT]
    adapting = math.tanh(abs(v_m) / ag[A_ADAPT_SPEED])  # the speed gate: 0 at rest
    step = dt * ap[GAMMA_TH, i] * gain ** ap[NOISE_EXP, i] * adapting / norm2 * (
        kp * e + ap[BETA, i] * moving * s[_ann.INTEGRAL, i])
    leak = dt * ap[LEAK, i]
    dist2 = 0.0
    for j in range(k):
        d = s[THETA + j, i] - theta0[j]
        d = d + step * phi[j] - leak * d
        s[THETA + j, i] = d
        dist2 += d * d
    scale = 1.0
    radius = ag[A_RADIUS]
    if dist2 > radius * radius:  # the projection onto the ball around theta0
        scale = radius / math.sqrt(dist2)
    for j in range(k):
        s[THETA + j, i] = theta0[j] + scale * s[THETA + j, i]
    return u


@kernel
def _adaptive_all(g, c, p, wh, bh, ao, lo, co, ag, ap, theta0, s, reference, measured,
                  out) -> None:
    z = np.empty(N_INPUTS)
    phi = np.empty(theta0.size)
    for i in range(out.size):
        out[i] = adaptive_arm(g, c, p, wh, bh, ao, lo, co, ag, ap, theta0, s, i, reference[i],
                              measured[i], z, phi)


def _adaptive_entry(n, t_s, reference, measured, volts, params, state):
    # ann's flat params (controllers.ann.policy), then the adaptive layer's (see above)
    a = address_of(params)
    g = f8_array(a, _ann.N_SETTINGS)
    h2 = 2 * int(g[_ann.G_HIDDEN])
    a += 8 * _ann.N_SETTINGS
    c = f8_array(a, _pf.N_COEFFICIENTS)
    a += 8 * _pf.N_COEFFICIENTS
    p = f8_array(a, (_ann.N_TUNED, n))
    a += 8 * _ann.N_TUNED * n
    wh = f8_array(a, (N_INPUTS, h2))
    a += 8 * N_INPUTS * h2
    bh = f8_array(a, h2)
    a += 8 * h2
    ao = f8_array(a, (h2, 2))
    a += 16 * h2
    lo = f8_array(a, (N_INPUTS, 2))
    a += 16 * N_INPUTS
    co = f8_array(a, 2)
    a += 16
    ag = f8_array(a, N_ASETTINGS)
    a += 8 * N_ASETTINGS
    ap = f8_array(a, (N_ATUNED, n))
    a += 8 * N_ATUNED * n
    k = 2 * (h2 + 1)
    theta0 = f8_array(a, k)
    _adaptive_all(g, c, p, wh, bh, ao, lo, co, ag, ap, theta0,
                  carray(state, (_ann.N_STATE + k, n)), carray(reference, n),
                  carray(measured, n), carray(volts, n))


_ADAPTIVE_CFUNC = controller_cfunc(_adaptive_entry)


def check_adaptive(scalars: dict) -> None:
    """Every scalar of :data:`ADAPTIVE` and :data:`ADAPTIVE_FIXED` present, finite and within
    :data:`ADAPTIVE_LIMITS` (arrays: every element; the fixed ones one number).

    Raises:
        ValueError: the first that is not, by name.
    """
    _ann.check_named(scalars, ADAPTIVE, ADAPTIVE_FIXED, ADAPTIVE_LIMITS, "adaptive scalar")


class AdaptiveNeuralController(_ann.NeuralFeedforwardController):
    """``ann``'s law with its network's hidden layer as a basis whose output weights adapt
    online (the module docstring).

    Args:
        net: the inverse-dynamics network (``ann``'s).
        scalars: ``ann``'s scalars (``controllers.ann.policy.TUNED`` and ``FIXED``).
        adaptive: every name of :data:`ADAPTIVE` (a value, or one per arm) and
            :data:`ADAPTIVE_FIXED`.
        theta0: the prior weights, (K,) = (:func:`basis_size` of the network's hidden units,).
        dt_s, voltage_limit_v, reference_model, info, n_arms: as ``ann``'s.
        adapt: False: ``ann``'s law exactly (no basis term, ``ann``'s payload rates).
    """

    name = "ann-adaptive"

    def __init__(self, net: InverseDynamicsNet, scalars: dict, adaptive: dict,
                 theta0: np.ndarray, dt_s: float, voltage_limit_v: float,
                 reference_model: ReferenceModel | None = None, info: dict | None = None,
                 n_arms: int = 1, adapt: bool = True) -> None:
        check_adaptive(adaptive)
        k = basis_size(net.hidden)
        theta0 = np.asarray(theta0, dtype=float)
        if theta0.shape != (k,) or not np.all(np.isfinite(theta0)):
            raise ValueError(f"theta0 must be {k} finite numbers (the basis of {net.hidden} "
                             f"hidden units per part), got shape {theta0.shape}")
        if not isinstance(adapt, bool):
            raise ValueError(f"adapt must be true or false, got {adapt!r}")
        self.adapt, self.theta0 = adapt, theta0.copy()
        self.adaptive = {key: adaptive[key] for key in (*ADAPTIVE, *ADAPTIVE_FIXED)}
        super().__init__(net, scalars, dt_s, voltage_limit_v, reference_model, info, n_arms)
        n = self.n_arms
        rates = np.array([np.broadcast_to(per_arm(adaptive[key], n, key), (n,))
                          for key in ADAPTIVE])
        settings = [1.0 if adapt else 0.0, adaptive["sign_speed_rad_s"],
                    adaptive["adapt_speed_rad_s"], adaptive["radius_v"],
                    adaptive["payload_max_adaptive_kg"]]
        self.params = np.concatenate([self.params, np.array(settings, dtype=float),
                                      rates.ravel(), self.theta0])
        self.state = np.zeros((_ann.N_STATE + k, n))
        self.prefilter.state = self.state[:_pf.N_STATE]
        self._call = None
        self.reset()

    def reset(self) -> None:
        super().reset()
        if self.state.shape[0] > THETA:  # (the base class resets before the weights exist)
            self.state[THETA:] = self.theta0[:, None] if self.adapt else 0.0

    @property
    def weights(self) -> np.ndarray:
        """The weights theta now: (K,) for one arm, (K, N) for N."""
        w = self.state[THETA:]
        return w[:, 0].copy() if self.n_arms == 1 else w.copy()

    def basis(self, angle_rad, velocity_rad_s, acceleration_rad_s2) -> np.ndarray:
        """phi (N, K) at model states given as floats or (N,) arrays (the law's basis)."""
        from controllers.ann.network import features

        z = features(angle_rad, velocity_rad_s, acceleration_rad_s2)
        v = np.broadcast_to(np.asarray(velocity_rad_s, dtype=float), (z.shape[0],))
        wh, bh = self.net.folded[:2]
        out = np.empty((z.shape[0], self.theta0.size))
        for r in range(z.shape[0]):
            basis_of(wh, bh, z[r], float(self.adaptive["sign_speed_rad_s"]), float(v[r]),
                     out[r])
        return out

    def compiled_law(self) -> CompiledLaw:
        """:func:`adaptive_arm` for the plant's compiled loop, on this controller's arrays."""
        return CompiledLaw(_ADAPTIVE_CFUNC(), self.params, self.state)

    def describe(self) -> dict:
        def plain(v):
            return v if isinstance(v, float | int) else np.asarray(v).tolist()

        return {**super().describe(), "adapt": self.adapt, "basis_size": int(self.theta0.size),
                "adaptive": {key: plain(v) for key, v in self.adaptive.items()}}
