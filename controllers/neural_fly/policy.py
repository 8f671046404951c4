"""Neural-Fly for the arm at run time: ``ctff-adaptive``'s feedback (its PI, reference model,
noise and ring schedules, from a gains file) around the datasheet model's feedforward plus a
learned residual phi(x) . a whose linear coefficients a adapt online by Neural-Fly's composite
law (O'Connell et al., Science Robotics 2022), with a gain matrix P.

At each control sample k (period h), for N arms at once::

    reference model:  x_m = (y_m, v_m, a_m)       (ctff's prefilter; never the measurement)
    feedforward:      u_ff = V_nom(x_m) + phi(x_m) . a      (V_nom: ctff's ArmModel at its p0)
    feedback:         u = u_ff + kp g e + I  (ctff-adaptive's PI, anti-windup, schedules)
    measured state:   x_f = (q_f, v_f, a_f) = F(s) [y]       (a state-variable filter of the
                      reading, critically damped at ``filter_hz``; no differentiation of raw
                      noise), u_f = F(s) [u_{k-1}]           (the same filter on the voltage)
    measured residual y_r = u_f - V_nom(x_f)                 (volts; what the model misses)
    composite law:    e_p = phi(x_f) . a - y_r   (prediction error),  s_v = u - u_ff (the
                      feedback's voltage: the tracking error in volts)
                      r = w_f g^2 / R0,  w_f = tanh(|v_f| / v_a)  (the speed gate, noise)
                      P <- P + h (Q I - 2 lambda P)
                      P <- P - h r P phi phi^T P / (1 + h r phi^T P phi)
                      a <- a - h r P phi e_p / (1 + h r phi^T P phi)
                           + h k_s g^m w_m P phi_m s_v - h lambda (a - a0)
                      a <- a0 + (a - a0) min(1, rho / |a - a0|)          (projection)

with phi = phi(x_f), phi_m = phi(x_m), w_m = tanh(|v_m| / v_a) and g the noise factor of
``controllers.schedules.noise_gain`` (1 without noise, falling as the measured noise grows: the
rate schedule). The continuous law it discretises is Neural-Fly's
a' = -lambda a - P phi^T R^-1 (phi a - y) + P phi^T s,  P' = -2 lambda P + Q - P phi^T R^-1 phi P;
the P step is the exact rank-one (Sherman-Morrison) update of the information form, so P stays
symmetric positive definite for any step. The stability argument and its assumptions are in
docs/neural-fly.md.

**The features** phi(x) = (net(z(x)), dV/dp(x), dV/dFc(x), 1): a small tanh network whose
weights were meta-learned across training plants (``armsim.training.neural_fly``: DAIML), on
the inputs ``inputs_of(q, v, a)``, beside the datasheet model's own regressors (its payload and
Coulomb terms, ``controllers.ctff.ArmModel.feedforward``) and a constant; the layers arrive with
spectral normalisation already folded in.

**Where each piece lives.** The reference model, the feedforward, the PI and the schedules are
``ctff-adaptive``'s compiled law itself (``controllers.ctff.ctff_arm``), called once per
sample with the learned part phi(x_m) . a as its added feedforward (its ``FF_ADDED`` row); the
model's state x_m of the sample comes from the same compiled step on a copy of the
prefilter's rows (``ctff.model_state_arm``), the model's voltage V_nom and regressors from
``ctff.feedforward_of``, and the feedforward the law applied and its noise factor g from its
output rows. What is neural-fly's own (the features, the state filter, the composite law) is
numpy here, so the plant runs it as a Python controller.
"""

from __future__ import annotations

import math

import numpy as np

from armsim.jit import kernel
from controllers import ctff
from controllers import prefilter as _pf
from controllers.ctff import AdaptiveComputedTorque, _in_range

# the network's inputs: z(q, v, a), scaled to order one on the suite's moves
VELOCITY_SCALE_RAD_S = 1.0
ACCELERATION_SCALE_RAD_S2 = 5.0
SIGN_SPEED_RAD_S = 0.02  # the width of the inputs' smooth sign of the speed
N_INPUTS = 5

# the law's settings: name -> (unit, low, high, what)
LAW = {
    "leak_per_s": ("1/s", 0.0, 100.0, "lambda: the coefficients' leakage to a0 (and P's)"),
    "q_per_s": ("1/s", 0.0, 1e6, "Q = q I: the gain matrix's growth"),
    "r0_v2_s": ("V^2*s", 1e-9, 1e6, "R0: the prediction error's weight is 1 / R0"),
    "p0": ("1", 0.0, 1e6, "P's start, p0 I"),
    "tracking_gain": ("1/V", 0.0, 1e6, "k_s: the tracking term's weight"),
    "noise_exponent": ("1", 0.0, 20.0, "m: the tracking term falls as g^m"),
    "radius": ("1", 0.0, 1e3, "rho: the projection's radius around a0"),
    "adapt_speed_rad_s": ("rad/s", 1e-6, 10.0, "v_a: the speed gate's width"),
    "filter_hz": ("Hz", 0.1, 200.0, "the measured-state filter's corner"),
    "model_rates": ("1", 0.0, 1.0, "1: ctff-adaptive's payload and friction estimates run "
                                   "too (the nominal model adapts, phi . a learns the rest)"),
}


def inputs_of(angle_rad, velocity_rad_s, acceleration_rad_s2) -> np.ndarray:
    """z (N, 5): sin q, cos q, v / 1 rad/s, a / 5 rad/s^2, tanh(v / 0.02 rad/s)."""
    q = np.atleast_1d(np.asarray(angle_rad, dtype=float))
    v = np.broadcast_to(np.asarray(velocity_rad_s, dtype=float), q.shape)
    a = np.broadcast_to(np.asarray(acceleration_rad_s2, dtype=float), q.shape)
    return np.stack([np.sin(q), np.cos(q), v / VELOCITY_SCALE_RAD_S,
                     a / ACCELERATION_SCALE_RAD_S2, np.tanh(v / SIGN_SPEED_RAD_S)], axis=-1)


N_KNOWN = 2  # the model's own regressors dV/dp, dV/dFc (controllers.ctff.ArmModel)


class Features:
    """phi(z, k) = (tanh layers of z ..., a linear last layer; k; 1): (N, K) from the inputs
    z (N, 5) and the model's regressors k (N, 2) = (dV/dp, dV/dFc) at the same state: the
    physics the model already has (a payload, a Coulomb friction) beside what it learns.

    Args:
        layers: [(W (n_in, n_out), b (n_out,)), ...], spectral normalisation folded in.
    """

    def __init__(self, layers: list[tuple[np.ndarray, np.ndarray]]) -> None:
        if not layers:
            raise ValueError("the feature network needs at least one layer")
        n = N_INPUTS
        for j, (w, b) in enumerate(layers):
            w, b = np.asarray(w, dtype=float), np.asarray(b, dtype=float)
            if w.ndim != 2 or w.shape[0] != n or b.shape != (w.shape[1],) or not (
                    np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
                raise ValueError(f"feature layer {j}: need W ({n}, m) and b (m,), finite; got "
                                 f"{w.shape} and {b.shape}")
            n = w.shape[1]
        self.layers = [(np.asarray(w, dtype=float), np.asarray(b, dtype=float))
                       for w, b in layers]
        self.size = n + N_KNOWN + 1

    def __call__(self, z: np.ndarray, known: np.ndarray) -> np.ndarray:
        h = z
        for j, (w, b) in enumerate(self.layers):  # einsum's own loop, not BLAS: each row's
            h = np.einsum("ni,ij->nj", h, w) + b  # sums in one order, whatever the threads
            if j < len(self.layers) - 1:
                h = np.tanh(h)
        return np.concatenate([h, known, np.ones((h.shape[0], 1))], axis=1)

    def at(self, angle_rad, velocity_rad_s, acceleration_rad_s2, dv_dp, dv_dfc) -> np.ndarray:
        z = inputs_of(angle_rad, velocity_rad_s, acceleration_rad_s2)
        known = np.column_stack([np.broadcast_to(dv_dp, (z.shape[0],)),
                                 np.broadcast_to(dv_dfc, (z.shape[0],))])
        return self(z, known)


class StateFilter:
    """A state-variable filter: (x_f, x_f', x_f'') of a signal through
    w^2 / (s^2 + 2 w s + w^2), stepped exactly (the zero-order-hold discretisation) at h."""

    def __init__(self, corner_hz: float, dt_s: float, n: int) -> None:
        w = 2.0 * math.pi * corner_hz
        a = np.array([[0.0, 1.0], [-w * w, -2.0 * w]])
        # exp(A h) and its input column by the matrix exponential of the augmented system
        m = np.zeros((3, 3))
        m[:2, :2], m[1, 2] = a * dt_s, w * w * dt_s
        e = _expm(m)
        self.ad, self.bd, self.w, self.n, self.h = e[:2, :2], e[:2, 2], w, n, float(dt_s)
        self.reset()

    def reset(self) -> None:
        self.x = None

    def step(self, signal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Take this sample in, held for a step; returns the state after it (x_f, x_f') and
        the step's mean acceleration (x_f'[k+1] - x_f'[k]) / h (as ``ctff`` takes the
        model's: a held staircase input ripples the end-of-step acceleration, its mean is
        exact)."""
        u = np.broadcast_to(np.asarray(signal, dtype=float), (self.n,))
        if self.x is None:  # at rest at the first sample
            self.x = np.stack([u.copy(), np.zeros(self.n)])
        v0 = self.x[1]
        self.x = np.einsum("ij,jn->in", self.ad, self.x) + self.bd[:, None] * u
        x, v = self.x
        return x, v, (v - v0) / self.h


def _expm(m: np.ndarray) -> np.ndarray:
    """exp(m) by scaling and squaring a Taylor series (m small: 3x3 here)."""
    k = max(0, int(math.ceil(math.log2(max(np.abs(m).sum(axis=1).max(), 1e-300)))) + 4)
    a = m / 2.0**k
    out, term = np.eye(m.shape[0]), np.eye(m.shape[0])
    for j in range(1, 20):
        term = term @ a / j
        out = out + term
    for _ in range(k):
        out = out @ out
    return out


@kernel
def _model_states(c, s, reference, measured, dt, out) -> None:
    """Every arm's (y_m, v_m, a) of this sample into ``out`` (3, N), stepping ``s`` (a copy
    of the prefilter's rows)."""
    for i in range(reference.size):
        out[0, i], out[1, i], out[2, i] = ctff.model_state_arm(c, s, i, reference[i],
                                                               measured[i], dt)


@kernel
def _feedforwards(k, payload, coulomb, q, v, a, inv_friction_speed, inv_gear_power,
                  out) -> None:
    """``ctff.feedforward_of`` for every arm: (V, dV/dp, dV/dFc, i, moving) rows of ``out``
    (5, N)."""
    for i in range(q.size):
        (out[0, i], out[1, i], out[2, i], out[3, i], out[4, i]) = ctff.feedforward_of(
            k, payload[i], coulomb[i], q[i], v[i], a[i], inv_friction_speed, inv_gear_power)


def _column(x, n: int) -> np.ndarray:
    return np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=float), (n,)))


def check_law(law: dict) -> None:
    """Every name of :data:`LAW` present, a finite number within its bounds.

    Raises:
        ValueError: the first that is not, by name.
    """
    for key, (_, low, high, _) in LAW.items():
        if key not in law:
            raise ValueError(f"the law needs {key}")
        _in_range(key, law[key], low, high, scalar=True)


class NeuralFlyController(AdaptiveComputedTorque):
    """``ctff-adaptive``'s feedback with a meta-learned residual feedforward phi(x) . a whose
    coefficients a adapt by the composite law (the module docstring).

    Args:
        features: the feature network (:class:`Features`).
        a0: the prior coefficients (K,).
        law: every name of :data:`LAW`.
        feedback: ``ctff-adaptive``'s options (kp, ki, sigma0_rad, ring0_rad, ...); its
            payload and friction rates are set to 0 (the learned layer adapts instead).
        dt_s, voltage_limit_v, n_arms: as ``ctff-adaptive``'s.
        arm, motor: the model's parameters (default the datasheet's).
        adapt: False: a stays at a0 (the learned prior alone).
        info: provenance (the checkpoint) for ``describe``.
    """

    name = "neural-fly"

    def __init__(self, features: Features, a0: np.ndarray, law: dict, feedback: dict,
                 dt_s: float, voltage_limit_v: float, n_arms: int = 1, arm=None, motor=None,
                 adapt: bool = True, info: dict | None = None) -> None:
        check_law(law)
        a0 = np.asarray(a0, dtype=float)
        if a0.shape != (features.size,) or not np.all(np.isfinite(a0)):
            raise ValueError(f"a0 must be {features.size} finite numbers, got {a0.shape}")
        if not isinstance(adapt, bool):
            raise ValueError(f"adapt must be true or false, got {adapt!r}")
        rates = ("gamma_i", "gamma_e", "gamma_f")
        fb = {k: v for k, v in feedback.items() if k not in rates}
        if law.get("model_rates", 0.0) >= 0.5:
            fb.update({k: feedback[k] for k in rates if k in feedback})
        else:
            fb.update(dict.fromkeys(rates, 0.0))
        self.features, self.a0, self.law, self.adapt = features, a0.copy(), dict(law), adapt
        self.feedback, self.info = dict(fb), dict(info or {})
        self.filter = StateFilter(law["filter_hz"], dt_s, n_arms)
        self.volt_filter = StateFilter(law["filter_hz"], dt_s, n_arms)
        super().__init__(dt_s, voltage_limit_v, arm=arm, motor=motor, n_arms=n_arms, **fb)
        # the projection's radius, named as ann-adaptive's (the adaptation run reads it)
        self.adaptive = {"radius_v": float(law["radius"])}
        self.record = None  # set to a list to collect (x_f, y_r, w_f) rows (training)
        self._model_vector = self.model.vector()

    @property
    def theta0(self) -> np.ndarray:
        return self.a0

    def reset(self) -> None:
        super().reset()
        n, k = self.n_arms, self.a0.size
        self.coefficients = np.tile(self.a0, (n, 1))
        self.gain_matrix = np.tile(np.eye(k) * self.law["p0"], (n, 1, 1))
        self.filter.reset()
        self.volt_filter.reset()
        self._u_last = None
        self._phi_m = None
        self._moving_m = None

    @property
    def weights(self) -> np.ndarray:
        """a now: (K,) for one arm, (K, N) for N."""
        return self.coefficients[0].copy() if self.n_arms == 1 else self.coefficients.T.copy()

    def _nominal(self, angle_rad, velocity_rad_s, acceleration_rad_s2) -> np.ndarray:
        """(5, N): the model's (V_nom, dV/dp, dV/dFc, i, moving) at these states, at its
        payload and friction estimates now (``ctff.feedforward_of``)."""
        n, s = self.n_arms, self.state
        out = np.empty((5, n))
        _feedforwards(self._model_vector, _column(s[ctff.P_HAT], n),
                      _column(s[ctff.FC_HAT], n), _column(angle_rad, n),
                      _column(velocity_rad_s, n), _column(acceleration_rad_s2, n),
                      1.0 / self.friction_speed_rad_s, 1.0 / self.gear_power_w, out)
        return out

    def compute(self, t_s: float, reference_rad, measured_rad):
        n, s = self.n_arms, self.state
        r, y = _column(reference_rad, n), _column(measured_rad, n)
        # this sample's model state (the law itself steps the prefilter: here a copy does)
        x_m = np.empty((3, n))
        _model_states(self.prefilter.coefficients, np.array(s[:_pf.N_STATE]), r, y,
                      self.dt_s, x_m)
        y_m, v_m, a_m = x_m
        _, dv_dp, dv_dfc = self._nominal(y_m, v_m, a_m)[:3]
        self._phi_m = self.features.at(y_m, v_m, a_m, dv_dp, dv_dfc)
        self._moving_m = np.tanh(np.abs(v_m) / self.law["adapt_speed_rad_s"])
        s[ctff.FF_ADDED] = np.einsum("nk,nk->n", self._phi_m, self.coefficients)
        u = super().compute(t_s, reference_rad, measured_rad)  # ctff-adaptive's law
        ua = np.atleast_1d(np.asarray(u, dtype=float))
        # the measured state and the voltage that acted since the last sample, filtered alike
        qf, vf, af = self.filter.step(y)
        uf = self.volt_filter.step(ua if self._u_last is None else self._u_last)[0]
        self._u_last = ua.copy()
        nominal, dp, dfc = self._nominal(qf, vf, af)[:3]
        residual = uf - nominal
        gate_f = np.tanh(np.abs(vf) / self.law["adapt_speed_rad_s"])
        phi = self.features.at(qf, vf, af, dp, dfc)
        if self.record is not None:
            self.record.append(np.column_stack([qf, vf, af, residual, gate_f, dp, dfc]))
        if self.adapt:
            self._composite(phi, residual, gate_f, ua - s[ctff.FF_VOLTS])
        return u

    def noise_factor(self) -> np.ndarray:
        """g (N,): the noise schedule's factor at the last sample (ctff-adaptive's law's)."""
        return self.state[ctff.NOISE_FACTOR].copy()

    def _composite(self, phi, residual, gate_f, feedback_v) -> None:
        law, h = self.law, self.dt_s
        g = self.noise_factor()
        a, p = self.coefficients, self.gain_matrix
        k = a.shape[1]
        lam = law["leak_per_s"]
        # the gain matrix: growth and leakage, then the measurement's rank-one update
        p = p * (1.0 - 2.0 * lam * h) + (h * law["q_per_s"]) * np.eye(k)
        r = gate_f * g * g / law["r0_v2_s"]
        p_phi = np.einsum("nij,nj->ni", p, phi)
        denom = 1.0 + h * r * np.einsum("ni,ni->n", phi, p_phi)
        err = np.einsum("ni,ni->n", phi, a) - residual
        a = a - (h * r * err / denom)[:, None] * p_phi
        # the tracking term on the feedforward's own regressor, then the leakage
        track = h * law["tracking_gain"] * g ** law["noise_exponent"] * self._moving_m
        a = a + (track * feedback_v)[:, None] * np.einsum("nij,nj->ni", p, self._phi_m)
        a = a - (h * lam) * (a - self.a0)
        p = p - (h * r / denom)[:, None, None] * p_phi[:, :, None] * p_phi[:, None, :]
        self.gain_matrix = 0.5 * (p + np.transpose(p, (0, 2, 1)))
        d = a - self.a0
        dist = np.sqrt(np.einsum("ni,ni->n", d, d))
        scale = np.minimum(1.0, law["radius"] / np.maximum(dist, 1e-300))
        self.coefficients = self.a0 + d * scale[:, None]

    def describe(self) -> dict:
        return {**super().describe(), "adapt": self.adapt, "basis_size": int(self.a0.size),
                "law": dict(self.law), "feedback": dict(self.feedback), **self.info}
