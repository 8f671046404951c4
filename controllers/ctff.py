"""Computed-torque feedforward from the datasheet model with a 2-DOF PI on the reference model's
error (``ctff``), and its adaptive version with online payload and friction estimates and
noise-scheduled gains (``ctff-adaptive``).

The baseline a control engineer builds for this plant. At each sample k (period h), from the
reference model's state (``controllers.prefilter.ModelPrefilter``, wn = 3 rad/s, zeta = 1 by
default), never from the measurement::

    model:              y_m, v_m at k,  a = (v_m[k+1] - v_m[k]) / h   (the step's mean)
    joint torque:       tau = J(p) a + b v_m + Fc tanh(v_m / v_f) + G(p) sin(y_m)
    gear (4 quadrants): s = (1 + tanh(tau v_m / P_g)) / 2          (1: the motor drives)
                        i = tau (s / eta + (1 - s) eta) / (N Kt)
    winding:            V_ff = R i + L (i[k] - i[k-1]) / h + Ke N v_m (+ V_add)
    PI on model error:  e = y_m - y,  u = V_ff + kp e + I + ki e h
    anti-windup:        I += ki e h unless |u| > V_max and the step deepens it
    output:             clip(u, -V_max, V_max)

V_add is a voltage a law built on this one adds to the feedforward (``neural-fly``'s learned
residual, ``controllers.neural_fly``; 0 here): an input row of the state (``FF_ADDED``), as the
feedforward voltage and the noise factor of the last sample are output rows (``FF_VOLTS``,
``NOISE_FACTOR``).

J(p) = m_link l^2 / 3 + p (l^2 + 2/5 r^2) + N^2 J_rotor and G(p) = g (m_link l / 2 + p l)
(``armsim.params``: ``link_inertia_about_joint_kg_m2``, ``reflected_inertia_kg_m2``,
``gravity_moment_nm``); b, Fc the bearing's viscous and Coulomb friction. The gear's quadrants
are those of ``armsim.motor``: while the motor drives the load (tau v > 0) the output is
eta N Kt i, so i = tau / (eta N Kt); back-driven (tau v < 0) it is N Kt i / eta, so
i = eta tau / (N Kt). **At rest** (v_m = 0) the Coulomb term is 0 and the blend sits at its
middle, i = G sin(y) (1/eta + eta) / (2 N Kt): inside the static band
[eta (G sin y - Fc), (G sin y + Fc) / eta] / (N Kt) in which the gear holds the arm, so the
feedforward never pushes a held arm out of it.

**The model is the controller's, not the plant's.** Every number comes from the nominal
parameters (``armsim.params`` defaults) or from a config file given as ``model`` (its ``arm``
and ``motor`` sections, the format of ``run_arm.py --config``): a plant that differs from them
is a model error, as on a real bench. ``ctff`` holds the payload at the model's
(``payload_kg``, default the datasheet arm's 0.5 kg).

**Choices, measured** (nominal plant, the true payload in the model, feedback gains 0,
training seeds 100-102 x 0-1.5 kg, mean ReferenceModelMSE):

* *The widths* v_f = 1e-4 rad/s and P_g = 1e-6 W: the model's velocity carries no noise, so
  the signs can be sharp; 4.4e-10 rad^2, the same at 10x narrower; 7.7e-8 at 10x wider, 1.4e-6
  at v_f = 1e-3, P_g = 1e-3 (a 2-5 % wide blend starves the slow end of every move).
* *Where in the step*: the model's state at the sample with the step's mean acceleration (as
  ``ann``). The step's mean velocity and angle instead: 1.4e-8 (MuJoCo's semi-implicit Euler,
  q[k+1] = q[k] + h w[k+1], already puts the motion half a step late).
* *L di/dt* (L/R = 0.27 ms, shorter than the 1 ms step): with it 4.4e-10, without 2.2e-9; a
  reference step of 0.7 rad jumps the current by about 0.5 A, 0.04 V of L di/dt for a sample.
  With the PI closed (kp 200, ki 400) the two differ by 5 % (2.8e-11 and 3.0e-11).

**ctff-adaptive** adds what the neural feedforward ``ann`` has (``controllers.ann_ff.policy``),
so that a comparison isolates what its network adds, and a friction estimate:

* **Payload** p_hat, by feedback-error learning (a gradient law on the model's voltage error,
  the PI's output, with the regressor Y = dV_ff/dp = R c (l_p a + g_p sin y_m) / (N Kt),
  c = s / eta + (1 - s) eta, l_p = l^2 + 2/5 r^2, g_p = g l)::

      p_hat += h Y (gamma_i w I + gamma_e kp e),      clipped to [p_min, p_max]

  with w = |tanh(v_m / v_f)|: the integrator's share learns only while the model moves. At
  rest the gear's static band holds any current in a range 2.8x wide (0.5 kg at 0.6 rad,
  ``armsim.motor``), so what the integrator holds there is not the model's error, and
  integrating it into p_hat (a second integrator behind a dead band) hunts: with w = 1 in the
  scoreboard's hold case (1.2 kg picked up at rest), p_hat swung between 0.45 and 1.94 kg and
  the arm hunted +-0.7 mrad for the 4 s; with w, 5e-6 rad, and the training cases' MSE the same
  (6.45e-10 and 6.44e-10).

* **Coulomb friction** Fc_hat, the same law on its regressor Y_f = dV_ff/dFc =
  R c tanh(v_m / v_f) / (N Kt) (zero at rest, where friction cannot be told from the gear's
  band)::

      Fc_hat += h gamma_f Y_f (I + kp e),              clipped to [0, Fc_max]

  It pays: on training seeds x 0-1.5 kg (gamma_i 30, gamma_e 25), ReferenceModelMSE with
  friction x2 fell from 1.5e-8 to 4.3e-9 with gamma_f = 10, with friction x2 and R +30 % from
  3.9e-8 to 9.4e-9, nominal alike. It must be slower than the payload's: through one move
  sgn(v) and sin(y) both keep their sign, so the two estimates compete for the same voltage
  error (at gamma_i = gamma_e = gamma_f = 10 and 2 kg, Fc_hat ran to its 1 N*m bound in the
  first move and p_hat took four moves instead of one to come within 3 %).
* **Noise-scheduled gains**, the classical scheduling ``ann`` uses (:class:`NoiseSchedule`):
  the noise level from the second difference of the reading, d2 = y[k] - 2 y[k-1] + y[k-2]
  (std sqrt(6) sigma for white noise of std sigma), s2 += (1 - exp(-h / tau_n)) (d2^2/6 - s2),
  g = 1 / (1 + sqrt(s2) / sigma0); kp g, ki g^q.
* **Ring-scheduled gains** (off unless ``ring0_rad`` is given; :class:`RingSchedule`): a loop that
  goes unstable on a joint resonance, a delay or a free play oscillates in the reference-model
  error e = y_m - y at a few to some tens of Hz, where the tracking error of a stable loop is
  small. The error band-passed to ``schedules.RING_BAND_HZ`` (3-40 Hz, first order each side), its
  mean square over ``ring_rms_s`` (50 ms by default; longer lets a short transient pass and
  catches what is sustained), and the envelope a of its RMS (instant attack, exponential release
  over ``ring_release_s``) give the factor g_r = 1 / (1 + (a / a0)^2) on both gains (with the
  noise factor: g = g_n g_r), so the loop keeps its full gains where nothing rings and drops them
  to a stable level once it does (an auto-detuning of the kind servo drives do on a detected
  resonance). The linearisation (``armsim analyze``) is about the converged state, a = 0: g_r = 1.
  *Its weakness*: g_r is a function of the amplitude now, so a loop unstable at the full gains
  has a describing-function equilibrium, a sustained oscillation at the RMS a* where the
  detuned gain is the critical one, kp g_r(a*) = k_c: a* = a0 sqrt(kp / k_c - 1), above the
  limit-cycle detector's 0.5 mrad whenever a0 is of that order; a release lets the gain come
  back and the ring restart.
* **The ratchet law** (``ring_rate_per_s`` given; off by default): the same band and mean
  square, and a detune level d that integrates the excess of the band's RMS over a0, after
  the sensor noise's share is taken out::

      rms_x = sqrt(max(0, ms - c kappa s2)),   d += h rate max(0, rms_x / a0 - 1),
      d <- min(d, 1 / g_min - 1),   d decays over ring_release_s,   g_r = 1 / (1 + d)

  with s2 the noise schedule's variance estimate, kappa the band filter's white-noise
  variance gain (:func:`controllers.schedules.band_noise_gain`, 0.10 at 1 ms) and c
  ``ring_noise_factor`` (the mean square over a few tens of ms of band-limited noise scatters
  by about its mean, so c > 1), g_min ``ring_floor``. *Stability*: d is an integral of the
  excess, so its only equilibria have rms_x <= a0: there is no sustained oscillation of band
  RMS above a0 at any gain (the envelope law's a* does not exist). A loop unstable at kp
  grows until rms_x crosses a0, then d rises, past d_c = kp / k_c - 1 (the mean square lags,
  so it overshoots), the loop is linearly stable at the gain kp / (1 + d), and the ring
  decays exponentially instead of settling: d only stops growing once rms_x < a0, and with
  a release long against the run d stays above d_c. The floor bounds what a false trigger
  costs and keeps some feedback for the adaptation (its rates use the scheduled kp); it is
  stable where kp g_min is (the training structures' margins decide it, by the tuning).
  ``tests/test_ctff.py`` checks d's rate against the band filter's closed-form gain, the cap,
  the release, and on a linear resonant plant at twice its critical gain (from its
  eigenvalues) that the envelope law sustains an oscillation and the ratchet's does not.

**Stability** (the argument). (1) *Bounded, always*: the projections keep p_hat in
[p_min, p_max] and Fc_hat in [0, Fc_max] whatever the excitation, noise or model error, and the
feedforward sees only the reference model's states, so it is a bounded signal; the loop is
``ctff``'s PI loop with a bounded input, and nothing drifts without bound. (2) *Converging
near a hold*: at angle y (a = 0, the arm sliding slowly in one gear quadrant: output gain
g_q = eta N Kt / R driving or N Kt / (eta R) driven, damping D = b + g_q Ke N, total inertia
M), with z = integral(e), p~ = p - p_hat and F~ = Fc - Fc_hat, the linearised loop and laws are

      M e'' + D e' + g_q (kp e + ki z) = g_q (Y p~ + Y_f F~),
      p~' = -Y (gamma_i w ki z + gamma_e kp e),   F~' = -gamma_f Y_f (ki z + kp e),

whose characteristic polynomial is s times (:meth:`ArmModel.hold_polynomial`)

      M s^4 + D s^3 + g_q kp s^2 + g_q (ki + kp Gamma_e) s + g_q ki Gamma_i,
      Gamma_e = gamma_e Y^2 + gamma_f Y_f^2,   Gamma_i = gamma_i w Y^2 + gamma_f Y_f^2.

While the model still creeps (|v_m| >> v_f: w = 1, Y_f at its sliding value) it is a quartic;
the root s = 0 says that one angle shows only the sum Y p~ + Y_f F~, which converges; the moves
between holds, where sin y and a change, separate the two. By Routh-Hurwitz the quartic is
exponentially stable iff every coefficient is positive, a3 a2 > a4 a1 (i.e. ki / kp + Gamma_e
< D / M) and a3 a2 a1 > a4 a1^2 + a3^2 a0 (:func:`routh_stable`). At an exact hold (v_m = 0:
w = 0, Y_f = 0) a0 = 0 and what is left is the cubic M s^3 + D s^2 + g_q kp s + g_q (ki + kp
gamma_e Y^2), stable iff ki / kp + gamma_e Y^2 < D / M; there p_hat takes the share
kp gamma_e Y^2 / (ki + kp gamma_e Y^2) of a payload error and the integrator the rest
(``tests/test_ctff.py`` checks both the rate and the share on an ideal gear, and the Routh
conditions for the shipped gains over payloads 0-2.5 kg, 0 < |y| <= 0.8 rad, both quadrants,
noise up to 5e-3 rad). Where the arm sticks in the gear's band the loop is open (e held): I and
the estimates move only until the voltage leaves the band, so a hold alone on the real gear
does not identify the payload; the moves do. (3) *Moving*: the laws are gradient steps on
(u_fb)^2 / 2, u_fb the model's voltage error; slow against the loop, averaging gives the same
convergence wherever the moves excite Y (Anderson et al., *Stability of Adaptive Systems:
Passivity and Averaging Analysis*, 1986).

**Tuning bounds** (:data:`TUNING_BOUNDS`; the shipped gains files record the bounds
``scripts/tune_pid.py`` used, and ``tests/test_ctff.py`` checks that they are these): kp in [0,
200] V/rad and ki in [0, 400] V/(rad*s), the 2-DOF PIDs'. The rates are bounded by the Routh
conditions at the 2-DOF bounds' corner (kp 200, ki 400, D / M = 15.8 /s driving at 2.5 kg; Y^2
<= 0.46 (V/kg)^2 at |y| <= 0.8 rad, Y_f^2 = 0.10 (V/(N*m))^2): gamma_e in [0, 20] kg/(V^2*s)
and gamma_f in [0, 20] N*m/(V^2*s) (Gamma_e <= 11.2 /s, with ki / kp = 2 under 15.8), gamma_i
in [0, 100] kg/(V^2*s) (the third condition holds at all bounds together). sigma0 in [1e-4,
1e-2] rad (from about one encoder count to twice the largest noise any case has) and the
exponent q in [1, 2] (q >= 1: ki / kp does not grow with the noise, so the second condition
never worsens); the nominal cases have no noise, so sigma0 and q are tuned on the randomised
cases only.

The law is :func:`ctff_arm` (compiled, ``armsim.jit``), one arm at a time: the prefilter's
compiled functions, :func:`feedforward_of` (``ArmModel.feedforward`` calls it), the schedules
of ``controllers.schedules`` and the PI of ``controllers.pid`` (``model_pi``); the plant's
compiled loop samples it (:meth:`ComputedTorque.compiled_law`) and ``compute`` calls it from
Python (floats for one arm, (N,) arrays for N arms). kp, ki, gamma_i, gamma_e, gamma_f,
sigma0_rad, ki_exponent and the ring settings may be one value per arm (a tuner's
population).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, astuple, dataclass
from pathlib import Path

import numpy as np
from numba import carray

from armsim.jit import CompiledLaw, LawCall, address_of, clip, controller_cfunc, f8_array, kernel
from armsim.ops import per_arm
from armsim.params import ArmParams, MotorParams, ParamError
from armsim.reference_model import ReferenceModel
from controllers import prefilter as _pf
from controllers.base import Controller
from controllers.pid import check_gain, model_pi
from controllers.prefilter import ModelPrefilter
from controllers.schedules import (
    N_NOISE_STATE,
    N_RING_STATE,
    N_S2,
    RING_FLOOR,
    RING_NOISE_FACTOR,
    RING_RELEASE_S,
    RING_RMS_S,
    NoiseSchedule,
    RingSchedule,
    noise_gain_arm,
    ring_gain_arm,
    scheduled_gains,
)

FRICTION_SPEED_RAD_S = 1e-4  # v_f: width of the Coulomb term's smooth sign (rad/s)
GEAR_POWER_W = 1e-6  # P_g: width of the gear's quadrant blend, in tau * v (W)
DEFAULT_GAINS = {"kp": 200.0, "ki": 400.0}  # the 2-DOF bounds' corner (untuned defaults)
# ctff-adaptive's rates and schedule: name -> (default, allowed low, allowed high, unit).
# Tuned values ship in controllers/gains/.
ADAPTIVE = {
    "gamma_i": (10.0, 0.0, 1e6, "kg/(V^2*s)"),
    "gamma_e": (10.0, 0.0, 1e6, "kg/(V^2*s)"),
    "gamma_f": (1.0, 0.0, 1e6, "N*m/(V^2*s)"),
    "sigma0_rad": (2e-3, 1e-9, 10.0, "rad"),
    "ki_exponent": (1.0, 0.0, 10.0, "1"),
}
# What scripts/tune_pid.py searches (see the module docstring for why)
TUNING_BOUNDS = {"kp": (0.0, 200.0), "ki": (0.0, 400.0), "gamma_i": (0.0, 100.0),
                 "gamma_e": (0.0, 20.0), "gamma_f": (0.0, 20.0), "sigma0_rad": (1e-4, 1e-2),
                 "ki_exponent": (1.0, 2.0)}
NOISE_TAU_S = 0.2  # the noise estimate's time constant (s), as ann's
RING_BOUNDS = {"ring0_rad": (1e-9, 10.0), "ring_release_s": (1e-3, 1e4),
               "ring_rms_s": (1e-3, 10.0), "ring_rate_per_s": (1e-6, 1e6),
               "ring_floor": (1e-6, 1.0), "ring_noise_factor": (0.0, 1e3)}
PAYLOAD_RANGE_KG = (0.0, 2.5)  # p_hat's projection
COULOMB_MAX_NM = 1.0  # Fc_hat's projection: [0, this] (5.6x the datasheet's 0.18 N*m)

# ArmModel.vector(): the model's numbers in the order of its fields
(M_J0, M_JP, M_G0, M_GP, M_VISC, M_FC, M_KT, M_ETA, M_RES, M_IND, M_KE, M_PAYLOAD) = range(12)
N_MODEL = 12


@kernel
def feedforward_of(k, payload_kg, coulomb_nm, q, v, a, inv_friction_speed, inv_gear_power):
    """:meth:`ArmModel.feedforward` on the model vector ``k`` (``ArmModel.vector``), with
    1 / v_f and 1 / P_g."""
    sin_q, sgn_v = math.sin(q), math.tanh(v * inv_friction_speed)
    tau = ((k[M_J0] + payload_kg * k[M_JP]) * a + k[M_VISC] * v + coulomb_nm * sgn_v
           + (k[M_G0] + payload_kg * k[M_GP]) * sin_q)
    s = 0.5 + 0.5 * math.tanh(tau * v * inv_gear_power)
    eta = k[M_ETA]
    amps_per_nm = (s / eta + (1.0 - s) * eta) / k[M_KT]
    current = amps_per_nm * tau
    volts_per_nm = k[M_RES] * amps_per_nm
    dv_dp = volts_per_nm * (k[M_JP] * a + k[M_GP] * sin_q)
    return (k[M_RES] * current + k[M_KE] * v, dv_dp, volts_per_nm * sgn_v, current,
            abs(sgn_v))


# The flat params array: these settings, the model (ArmModel.vector), the prefilter's
# coefficients, then the per-arm rows (one column per arm)
(S_DT, S_VMAX, S_INV_VF, S_INV_PG, S_ADAPTIVE, S_RING, S_P_LO, S_P_HI, S_FC_HI, S_ALPHA, S_HP,
 S_LP) = range(12)
N_SETTINGS = 12
(R_KP, R_KI, R_GAMMA_I, R_GAMMA_E, R_GAMMA_F, R_SIGMA0, R_KI_EXP, R_RING0, R_MS, R_DECAY,
 R_RATE, R_DETUNE_MAX, R_BAND_NOISE) = range(13)
N_ROWS = 13
# state rows: the prefilter's, these, the noise schedule's, the ring schedule's. FF_ADDED: the
# voltage a composing law adds to the feedforward (an input, V); FF_VOLTS, NOISE_FACTOR: the
# last sample's feedforward (V, V_add in it) and noise factor g (outputs)
(INTEGRAL, P_HAT, FC_HAT, CURRENT, FF_STARTED, FF_ADDED, FF_VOLTS,
 NOISE_FACTOR) = range(_pf.N_STATE, _pf.N_STATE + 8)
NOISE = _pf.N_STATE + 8
RING = NOISE + N_NOISE_STATE
N_STATE = RING + N_RING_STATE


@kernel
def model_state_arm(c, s, i, reference_rad, measured_rad, dt):
    """Arm i's reference-model state at this sample, (y_m, v_m, the step's mean acceleration
    a), from the prefilter's coefficients ``c`` and its rows of the state ``s``, which then
    step with r (``controllers.prefilter.advance_arm``)."""
    x0, x1 = _pf.advance_arm(c, s, i, reference_rad, measured_rad)
    v_m = _pf.velocity_of(c, x0, x1)
    return (_pf.output_of(c, x0, x1), v_m,
            (_pf.velocity_of(c, s[_pf.X0, i], s[_pf.X1, i]) - v_m) / dt)


@kernel
def ctff_arm(g, k, c, p, s, i, reference_rad, measured_rad):
    """Arm i's voltage (V) for one sample: the module docstring's law (``ctff``, or
    ``ctff-adaptive`` where ``g[S_ADAPTIVE]``), on the settings ``g``, the model ``k``, the
    prefilter's coefficients ``c``, the per-arm rows ``p`` and the state ``s``."""
    dt = g[S_DT]
    y_m, v_m, a = model_state_arm(c, s, i, reference_rad, measured_rad, dt)
    v_ff, dv_dp, dv_dfc, current, moving = feedforward_of(
        k, s[P_HAT, i], s[FC_HAT, i], y_m, v_m, a, g[S_INV_VF], g[S_INV_PG])
    if s[FF_STARTED, i] == 0.0:
        s[CURRENT, i], s[FF_STARTED, i] = current, 1.0
    v_ff = v_ff + k[M_IND] * (current - s[CURRENT, i]) / dt + s[FF_ADDED, i]
    s[CURRENT, i], s[FF_VOLTS, i] = current, v_ff
    e = y_m - measured_rad
    kp, ki = p[R_KP, i], p[R_KI, i]
    adaptive = g[S_ADAPTIVE] != 0.0
    if adaptive:
        gain = noise_gain_arm(s, NOISE, i, measured_rad, g[S_ALPHA], p[R_SIGMA0, i])
        s[NOISE_FACTOR, i] = gain
        if g[S_RING] != 0.0:
            gain = gain * ring_gain_arm(s, RING, i, e, g[S_HP], g[S_LP], p[R_MS, i],
                                        p[R_DECAY, i], p[R_RING0, i], p[R_RATE, i],
                                        p[R_BAND_NOISE, i] * s[NOISE + N_S2, i],
                                        p[R_DETUNE_MAX, i])
        kp, ki = scheduled_gains(kp, ki, gain, p[R_KI_EXP, i])
    vmax = g[S_VMAX]
    u, integral = model_pi(s[INTEGRAL, i], e, kp, ki, dt, vmax, v_ff)
    s[INTEGRAL, i] = integral
    if adaptive:  # the projected gradient laws
        pv = kp * e
        s[P_HAT, i] = clip(s[P_HAT, i] + dt * dv_dp * (p[R_GAMMA_I, i] * moving * integral
                                                       + p[R_GAMMA_E, i] * pv),
                           g[S_P_LO], g[S_P_HI])
        s[FC_HAT, i] = clip(s[FC_HAT, i] + dt * p[R_GAMMA_F, i] * dv_dfc * (integral + pv),
                            0.0, g[S_FC_HI])
    return clip(u, -vmax, vmax)


@kernel
def _ctff_all(g, k, c, p, s, reference, measured, out) -> None:
    for i in range(out.size):
        out[i] = ctff_arm(g, k, c, p, s, i, reference[i], measured[i])


def _ctff_entry(n, t_s, reference, measured, volts, params, state):
    a = address_of(params)
    g = f8_array(a, N_SETTINGS)
    a += 8 * N_SETTINGS
    k = f8_array(a, N_MODEL)
    a += 8 * N_MODEL
    c = f8_array(a, _pf.N_COEFFICIENTS)
    a += 8 * _pf.N_COEFFICIENTS
    _ctff_all(g, k, c, f8_array(a, (N_ROWS, n)), carray(state, (N_STATE, n)),
              carray(reference, n), carray(measured, n), carray(volts, n))


_CTFF_CFUNC = controller_cfunc(_ctff_entry)


@dataclass(frozen=True)
class ArmModel:
    """The controller's model of arm, gear and motor (SI units), linear in the payload p.

    Attributes:
        inertia_kg_m2: J(0): the link about the hinge plus N^2 J_rotor.
        inertia_per_kg_m2: dJ/dp = l^2 + 2/5 r^2 (the payload sphere at the tip).
        gravity_nm: G(0) = g m_link l / 2. gravity_per_kg_nm: dG/dp = g l (N*m/kg).
        viscous_nm_s_per_rad: b. coulomb_nm: Fc.
        torque_per_amp_nm_per_a: N Kt (the ideal gear's). efficiency: eta.
        resistance_ohm: R. inductance_h: L. emf_v_s_per_rad: Ke N at the joint.
        payload_kg: the model's payload (ctff's fixed p, ctff-adaptive's start).
    """

    inertia_kg_m2: float
    inertia_per_kg_m2: float
    gravity_nm: float
    gravity_per_kg_nm: float
    viscous_nm_s_per_rad: float
    coulomb_nm: float
    torque_per_amp_nm_per_a: float
    efficiency: float
    resistance_ohm: float
    inductance_h: float
    emf_v_s_per_rad: float
    payload_kg: float

    @classmethod
    def from_params(cls, arm: ArmParams | None = None,
                    motor: MotorParams | None = None) -> ArmModel:
        """The model of the given parameters (default: the datasheet's, ``armsim.params``)."""
        arm, motor = arm or ArmParams(), motor or MotorParams()
        j = arm.link_inertia_about_joint_kg_m2
        return cls(inertia_kg_m2=j(0.0) + motor.reflected_inertia_kg_m2,
                   inertia_per_kg_m2=j(1.0) - j(0.0),
                   gravity_nm=arm.gravity_moment_nm(0.0),
                   gravity_per_kg_nm=arm.gravity_moment_nm(1.0) - arm.gravity_moment_nm(0.0),
                   viscous_nm_s_per_rad=arm.viscous_damping_nm_s_per_rad,
                   coulomb_nm=arm.coulomb_friction_nm,
                   torque_per_amp_nm_per_a=motor.ideal_joint_torque_per_amp_nm_per_a,
                   efficiency=motor.gear_efficiency, resistance_ohm=motor.resistance_ohm,
                   inductance_h=motor.inductance_h,
                   emf_v_s_per_rad=motor.back_emf_constant_v_s_per_rad * motor.gear_ratio,
                   payload_kg=arm.payload_kg)

    @classmethod
    def from_file(cls, path: str | Path) -> ArmModel:
        """The model of a config file's ``arm`` and ``motor`` sections (a missing one: the
        datasheet's), e.g. a ``run_arm.py --config`` file.

        Raises:
            ValueError: the file cannot be read, is not a JSON object, or a section is bad.
        """
        p = Path(path)
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ValueError(f"model file {p}: cannot read it as JSON ({exc})") from None
        if not isinstance(data, dict):
            raise ValueError(f"model file {p}: need a JSON object with 'arm' and/or 'motor'")
        parts = {}
        for key, kind in (("arm", ArmParams), ("motor", MotorParams)):
            section = data.get(key, {})
            if not isinstance(section, dict):
                raise ValueError(f"model file {p}: '{key}' must be an object")
            try:
                parts[key] = kind.from_dict(section)
            except (ParamError, TypeError) as exc:
                raise ValueError(f"model file {p}: {key}: {exc}") from None
        return cls.from_params(parts["arm"], parts["motor"])

    def vector(self) -> np.ndarray:
        """The model's numbers in the order of its fields (the compiled law's ``k``)."""
        return np.array(astuple(self), dtype=float)

    def feedforward(self, payload_kg: float, coulomb_nm: float, angle_rad: float,
                    velocity_rad_s: float, acceleration_rad_s2: float,
                    friction_speed_rad_s: float = FRICTION_SPEED_RAD_S,
                    gear_power_w: float = GEAR_POWER_W) -> tuple:
        """The voltage that moves the model along (angle, velocity, acceleration), without the
        winding's L di/dt (it needs the last sample's current), and its regressors (the law's
        own compiled function, :func:`feedforward_of`).

        Args:
            payload_kg, coulomb_nm: the payload and Coulomb friction to use.

        Returns:
            (R i + Ke N v in V, dV/dp in V/kg, dV/dFc in V/(N*m), the current i in A, and
            |tanh(v / v_f)|: 1 while the model moves, 0 at rest).
        """
        return feedforward_of(self.vector(), float(payload_kg), float(coulomb_nm),
                              float(angle_rad), float(velocity_rad_s),
                              float(acceleration_rad_s2), 1.0 / friction_speed_rad_s,
                              1.0 / gear_power_w)

    def hold_polynomial(self, payload_kg: float, angle_rad: float, kp: float, ki: float,
                        gamma_i: float = 0.0, gamma_e: float = 0.0, gamma_f: float = 0.0,
                        driving: bool = True) -> np.ndarray:
        """The quartic (s^4 ... s^0) of the PI loop and the adaptation laws linearised near a
        hold, sliding slowly in one gear quadrant (see the module docstring).

        Args:
            kp, ki: the gains in effect (the noise schedule's kp g, ki g^q).
            gamma_i, gamma_e, gamma_f: the rates in effect (at an exact hold, where the model
                is at rest, gamma_i and gamma_f act as 0: pass 0).
            driving: the motor drives the load (else the load back-drives it).
        """
        eta, k, r = self.efficiency, self.torque_per_amp_nm_per_a, self.resistance_ohm
        g_q = (eta if driving else 1.0 / eta) * k / r  # N*m/V
        mass = self.inertia_kg_m2 + payload_kg * self.inertia_per_kg_m2
        damping = self.viscous_nm_s_per_rad + g_q * self.emf_v_s_per_rad
        y = self.gravity_per_kg_nm * math.sin(angle_rad) / g_q  # dV/dp, V/kg
        y_f = 1.0 / g_q  # dV/dFc, V/(N*m)
        gamma_e_sum = gamma_e * y * y + gamma_f * y_f * y_f
        gamma_i_sum = gamma_i * y * y + gamma_f * y_f * y_f
        return np.array([mass, damping, g_q * kp, g_q * (ki + kp * gamma_e_sum),
                         g_q * ki * gamma_i_sum])


def routh_stable(coefficients) -> bool:
    """Routh-Hurwitz for a quartic a4 s^4 + ... + a0: every root in the open left half-plane."""
    a4, a3, a2, a1, a0 = (float(c) for c in coefficients)
    return bool(min(a4, a3, a2, a1, a0) > 0 and a3 * a2 > a4 * a1
                and a3 * a2 * a1 > a4 * a1 * a1 + a3 * a3 * a0)


def _positive(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not (
            math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _in_range(name: str, value, low: float, high: float, scalar: bool = False) -> None:
    arr = None if isinstance(value, bool | str) or value is None else \
        np.asarray(value, dtype=float)
    if arr is None or arr.ndim > (0 if scalar else 1) or not (
            np.all(np.isfinite(arr)) and np.all((arr >= low) & (arr <= high))):
        each = "" if scalar else " (or one per arm)"
        raise ValueError(f"{name} must be a number in [{low:g}, {high:g}]{each}, got {value!r}")


class ComputedTorque(Controller):
    """``ctff``: the datasheet model's computed-torque feedforward and a PI on the reference
    model's error, with conditional-integration anti-windup (see the module docstring).

    Args:
        dt_s: sample time (s); the prefilter is discretised at it.
        voltage_limit_v: output saturation (V).
        kp: V/rad. ki: V/(rad*s). One value or one per arm (defaults 200, 400).
        payload_kg: the model's payload (kg; default the model arm's, 0.5 kg nominal).
        model: a config file (JSON) whose ``arm`` and ``motor`` sections are the model
            (default: the datasheet's, ``armsim.params``).
        arm, motor: the model's parameters as objects (instead of ``model``).
        friction_speed_rad_s: v_f, the Coulomb term's smooth-sign width (rad/s).
        gear_power_w: P_g, the gear blend's width in tau * v (W).
        model_wn_rad_s, model_zeta: the reference model.
        n_arms: arms driven at once ((n_arms,) arrays in and out if > 1).
    """

    name = "ctff"

    def __init__(self, dt_s: float, voltage_limit_v: float, kp: float = DEFAULT_GAINS["kp"],
                 ki: float = DEFAULT_GAINS["ki"], payload_kg: float | None = None,
                 model: str | None = None, arm: ArmParams | None = None,
                 motor: MotorParams | None = None,
                 friction_speed_rad_s: float = FRICTION_SPEED_RAD_S,
                 gear_power_w: float = GEAR_POWER_W, model_wn_rad_s: float = 3.0,
                 model_zeta: float = 1.0, n_arms: int = 1) -> None:
        super().__init__(dt_s, voltage_limit_v)
        if isinstance(n_arms, bool) or not isinstance(n_arms, int) or n_arms < 1:
            raise ValueError(f"n_arms must be an integer >= 1, got {n_arms!r}")
        for n, g in (("kp", kp), ("ki", ki)):
            check_gain(n, g)
        if model is not None and (arm is not None or motor is not None):
            raise ValueError("give the model as a file (model) or as parameters (arm, motor), "
                             "not both")
        self.model_file = None if model is None else str(model)
        self.model = ArmModel.from_params(arm, motor) if model is None else \
            ArmModel.from_file(model)
        p0 = self.model.payload_kg if payload_kg is None else payload_kg
        _in_range("payload_kg", p0, 0.0, 100.0, scalar=True)
        self.n_arms = n_arms
        self.kp, self.ki = per_arm(kp, n_arms, "kp"), per_arm(ki, n_arms, "ki")
        self.payload_kg = float(p0)
        self.friction_speed_rad_s = _positive("friction_speed_rad_s", friction_speed_rad_s)
        self.gear_power_w = _positive("gear_power_w", gear_power_w)
        self.reference_model = ReferenceModel(model_wn_rad_s, model_zeta)
        self.prefilter = ModelPrefilter(self.reference_model, self.dt_s)
        self.schedule = self._schedule()
        self.ring = self._ring()
        self.params = self._params()
        self.state = np.zeros((N_STATE, n_arms))
        self._share_state()
        self._call: LawCall | None = None  # compute's entry, made at its first call
        self.reset()

    def _schedule(self) -> NoiseSchedule:
        return NoiseSchedule(None, self.dt_s, NOISE_TAU_S, self.n_arms)

    def _ring(self) -> RingSchedule:
        return RingSchedule(None, self.dt_s, n_arms=self.n_arms)

    def _rows(self) -> dict:
        """The per-arm rows of the params (ctff: its gains; the rest unused)."""
        return {R_KP: self.kp, R_KI: self.ki, R_SIGMA0: 1.0, R_KI_EXP: 1.0, R_RING0: 1.0,
                R_MS: 0.0, R_DECAY: 0.0, R_RATE: 0.0, R_DETUNE_MAX: 0.0, R_BAND_NOISE: 0.0}

    def _settings(self) -> dict:
        return {S_P_LO: self.payload_kg, S_P_HI: self.payload_kg,
                S_FC_HI: self.model.coulomb_nm}

    def _params(self) -> np.ndarray:
        g = np.zeros(N_SETTINGS)
        g[S_DT], g[S_VMAX] = self.dt_s, self.voltage_limit_v
        g[S_INV_VF] = 1.0 / self.friction_speed_rad_s
        g[S_INV_PG] = 1.0 / self.gear_power_w
        for key, value in self._settings().items():
            g[key] = value
        rows = np.zeros((N_ROWS, self.n_arms))
        for key, value in self._rows().items():
            rows[key] = value
        return np.concatenate([g, self.model.vector(), self.prefilter.coefficients,
                               rows.ravel()])

    def _share_state(self) -> None:
        self.prefilter.state = self.state[:_pf.N_STATE]
        self.schedule.state = self.state[NOISE:NOISE + N_NOISE_STATE]
        self.ring.state = self.state[RING:RING + N_RING_STATE]

    def __setstate__(self, state: dict) -> None:  # unpickled views are copies: share again
        self.__dict__.update(state)
        self._share_state()

    def reset(self) -> None:
        self.state[:] = 0.0  # the prefilter at rest at the first reading, no readings yet
        self.state[P_HAT] = self.payload_kg
        self.state[FC_HAT] = self.model.coulomb_nm

    @property
    def payload_estimate_kg(self):
        """The payload estimate p_hat now (kg; ctff: the model's)."""
        return self._row(P_HAT)

    @property
    def coulomb_estimate_nm(self):
        """The Coulomb friction estimate now (N*m; ctff: the model's)."""
        return self._row(FC_HAT)

    @property
    def _integral(self):
        """The integrator (V)."""
        return self._row(INTEGRAL)

    def compute(self, t_s: float, reference_rad, measured_rad):
        if self._call is None:
            self._call = LawCall(self.compiled_law(), self.n_arms)
        return self._call(t_s, reference_rad, measured_rad)

    def compiled_law(self) -> CompiledLaw:
        """:func:`ctff_arm` for the plant's compiled loop, on this controller's arrays."""
        return CompiledLaw(_CTFF_CFUNC(), self.params, self.state)

    def describe(self) -> dict:
        return {**super().describe(), "kp_v_per_rad": _plain(self.kp),
                "ki_v_per_rad_s": _plain(self.ki), "anti_windup": "conditional integration",
                "model": {"file": self.model_file, **asdict(self.model)},
                "payload_kg": self.payload_kg,
                "friction_speed_rad_s": self.friction_speed_rad_s,
                "gear_power_w": self.gear_power_w,
                "reference_model": self.reference_model.to_dict()}


def _plain(v):
    return v if isinstance(v, float | int) else np.asarray(v).tolist()


class AdaptiveComputedTorque(ComputedTorque):
    """``ctff-adaptive``: :class:`ComputedTorque` with online payload and Coulomb-friction
    estimates (projected gradient laws) and noise-scheduled PI gains (the module docstring).

    Args:
        dt_s, voltage_limit_v, kp, ki, model, arm, motor, friction_speed_rad_s, gear_power_w,
            model_wn_rad_s, model_zeta, n_arms: as for :class:`ComputedTorque`.
        gamma_i: kg/(V^2*s), the payload rate on the integrator. gamma_e: kg/(V^2*s), the
            payload rate on the proportional term. gamma_f: N*m/(V^2*s), the friction rate.
            sigma0_rad: the noise at which the gains halve (rad). ki_exponent: ki falls as g
            to this power. Each one value or one per arm.
        payload_kg: the payload estimate's start (kg; default the model arm's).
        payload_min_kg, payload_max_kg: its projection (kg).
        coulomb_max_nm: the friction estimate's projection is [0, this] (N*m); it starts at
            the model's Fc.
        noise_tau_s: the noise estimate's time constant (s).
        ring0_rad: the ring schedule's a0 (rad; :class:`RingSchedule`; None, the default:
            no ring schedule). ring_release_s: its envelope's release time constant (s).
            ring_rms_s: its mean square's time constant (s). ring_rate_per_s: the ratchet
            law's rate (1/s; None, the default: the envelope law). ring_floor: its smallest
            g_r. ring_noise_factor: how many times the sensor noise's share of the band's mean
            square it subtracts. Each one value or one per arm.
    """

    name = "ctff-adaptive"

    def __init__(self, dt_s: float, voltage_limit_v: float, kp: float = DEFAULT_GAINS["kp"],
                 ki: float = DEFAULT_GAINS["ki"], gamma_i: float = ADAPTIVE["gamma_i"][0],
                 gamma_e: float = ADAPTIVE["gamma_e"][0],
                 gamma_f: float = ADAPTIVE["gamma_f"][0],
                 sigma0_rad: float = ADAPTIVE["sigma0_rad"][0],
                 ki_exponent: float = ADAPTIVE["ki_exponent"][0],
                 payload_kg: float | None = None, payload_min_kg: float = PAYLOAD_RANGE_KG[0],
                 payload_max_kg: float = PAYLOAD_RANGE_KG[1],
                 coulomb_max_nm: float = COULOMB_MAX_NM, noise_tau_s: float = NOISE_TAU_S,
                 model: str | None = None, arm: ArmParams | None = None,
                 motor: MotorParams | None = None,
                 friction_speed_rad_s: float = FRICTION_SPEED_RAD_S,
                 gear_power_w: float = GEAR_POWER_W, model_wn_rad_s: float = 3.0,
                 model_zeta: float = 1.0, n_arms: int = 1, ring0_rad: float | None = None,
                 ring_release_s: float = RING_RELEASE_S, ring_rms_s: float = RING_RMS_S,
                 ring_rate_per_s: float | None = None, ring_floor: float = RING_FLOOR,
                 ring_noise_factor: float = RING_NOISE_FACTOR) -> None:
        if ring0_rad is not None:
            _in_range("ring0_rad", ring0_rad, *RING_BOUNDS["ring0_rad"])
        _in_range("ring_release_s", ring_release_s, *RING_BOUNDS["ring_release_s"])
        _in_range("ring_rms_s", ring_rms_s, *RING_BOUNDS["ring_rms_s"])
        if ring_rate_per_s is not None:
            if ring0_rad is None:
                raise ValueError("ring_rate_per_s needs ring0_rad (the RMS above which the "
                                 "ratchet detunes)")
            _in_range("ring_rate_per_s", ring_rate_per_s, *RING_BOUNDS["ring_rate_per_s"])
        _in_range("ring_floor", ring_floor, *RING_BOUNDS["ring_floor"])
        _in_range("ring_noise_factor", ring_noise_factor, *RING_BOUNDS["ring_noise_factor"])
        self._ring_schedule = RingSchedule(ring0_rad, dt_s, ring_release_s, n_arms, ring_rms_s,
                                           rate_per_s=ring_rate_per_s, floor=ring_floor,
                                           noise_factor=ring_noise_factor)
        self.ring_floor = per_arm(ring_floor, n_arms, "ring_floor")
        self.ring_noise_factor = per_arm(ring_noise_factor, n_arms, "ring_noise_factor")
        self.ring_rate_per_s = None if ring_rate_per_s is None else \
            per_arm(ring_rate_per_s, n_arms, "ring_rate_per_s")
        self.ring_release_s = per_arm(ring_release_s, n_arms, "ring_release_s")
        self.ring_rms_s = per_arm(ring_rms_s, n_arms, "ring_rms_s")
        rates = {"gamma_i": gamma_i, "gamma_e": gamma_e, "gamma_f": gamma_f,
                 "sigma0_rad": sigma0_rad, "ki_exponent": ki_exponent}
        for n, v in rates.items():
            _in_range(n, v, ADAPTIVE[n][1], ADAPTIVE[n][2])
        for n, v in (("payload_min_kg", payload_min_kg), ("payload_max_kg", payload_max_kg),
                     ("coulomb_max_nm", coulomb_max_nm)):
            _in_range(n, v, 0.0, 100.0, scalar=True)
        self.noise_tau_s = _positive("noise_tau_s", noise_tau_s)
        self._sigma0 = sigma0_rad
        self.gamma_i, self.gamma_e, self.gamma_f, self.ki_exponent = (
            per_arm(rates[n], n_arms, n) for n in ("gamma_i", "gamma_e", "gamma_f",
                                                   "ki_exponent"))
        self.payload_min_kg, self.payload_max_kg = float(payload_min_kg), float(payload_max_kg)
        self.coulomb_max_nm = float(coulomb_max_nm)
        super().__init__(dt_s, voltage_limit_v, kp, ki, payload_kg, model, arm, motor,
                         friction_speed_rad_s, gear_power_w, model_wn_rad_s, model_zeta,
                         n_arms)
        if not self.payload_min_kg <= self.payload_kg <= self.payload_max_kg:
            raise ValueError(f"need payload_min_kg <= payload_kg <= payload_max_kg, got "
                             f"{self.payload_min_kg:g}, {self.payload_kg:g}, "
                             f"{self.payload_max_kg:g}")
        if not self.model.coulomb_nm <= self.coulomb_max_nm:
            raise ValueError(f"coulomb_max_nm ({self.coulomb_max_nm:g}) must be at least the "
                             f"model's Coulomb friction ({self.model.coulomb_nm:g} N*m)")

    def _schedule(self) -> NoiseSchedule:
        return NoiseSchedule(self._sigma0, self.dt_s, self.noise_tau_s, self.n_arms)

    def _ring(self) -> RingSchedule:
        return self._ring_schedule

    def _rows(self) -> dict:
        ring = self.ring
        return {**super()._rows(), R_GAMMA_I: self.gamma_i, R_GAMMA_E: self.gamma_e,
                R_GAMMA_F: self.gamma_f, R_SIGMA0: self.schedule.sigma0,
                R_KI_EXP: self.ki_exponent, R_MS: ring.ms_rate, R_DECAY: ring.decay,
                R_RATE: ring.rate, R_DETUNE_MAX: ring.detune_max,
                R_BAND_NOISE: ring.noise_gain * ring.noise_factor,
                **({} if ring.ring0 is None else {R_RING0: ring.ring0})}

    def _settings(self) -> dict:
        return {S_ADAPTIVE: 1.0, S_RING: float(self.ring.ring0 is not None),
                S_P_LO: self.payload_min_kg, S_P_HI: self.payload_max_kg,
                S_FC_HI: self.coulomb_max_nm, S_ALPHA: self.schedule.alpha,
                S_HP: self.ring.hp, S_LP: self.ring.lp}

    def describe(self) -> dict:
        return {**super().describe(), "gamma_i_kg_per_v2_s": _plain(self.gamma_i),
                "gamma_e_kg_per_v2_s": _plain(self.gamma_e),
                "gamma_f_nm_per_v2_s": _plain(self.gamma_f),
                "sigma0_rad": _plain(self.schedule.sigma0),
                "ki_exponent": _plain(self.ki_exponent), "noise_tau_s": self.noise_tau_s,
                "ring0_rad": None if self.ring.ring0 is None else _plain(self.ring.ring0),
                "ring_release_s": _plain(self.ring_release_s),
                "ring_rms_s": _plain(self.ring_rms_s),
                "ring_rate_per_s": None if self.ring_rate_per_s is None else
                _plain(self.ring_rate_per_s), "ring_floor": _plain(self.ring_floor),
                "ring_noise_factor": _plain(self.ring_noise_factor),
                "payload_range_kg": [self.payload_min_kg, self.payload_max_kg],
                "coulomb_range_nm": [0.0, self.coulomb_max_nm]}
