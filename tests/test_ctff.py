"""The model-based controllers ``ctff`` and ``ctff-adaptive`` (controllers.ctff): the
feedforward against closed forms of the datasheet arm, the feedforward alone following the
reference model, the payload estimate converging at the rate the hold's linearisation
predicts and staying in its bounds, one arm against a batch, the shipped gains against the
Routh conditions, and bad options."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from armsim.errors import UserError
from armsim.params import ArmParams, MotorParams, SensorParams, SimConfig
from armsim.plant import Plant
from armsim.reference_model import ReferenceModel
from armsim.references import RandomStepsReference
from controllers import registry
from controllers.ctff import (
    TUNING_BOUNDS,
    AdaptiveComputedTorque,
    ArmModel,
    ComputedTorque,
    routh_stable,
)

H = 1e-3  # s, the control period here
G = 9.81
# the datasheet arm, written out (armsim/params.py, arm_models/README.md)
R, K, ETA, KE_N = 0.299, 43 * 0.0302, 0.72, 43 * 0.0302  # ohm, N*m/A, 1, V*s/rad
FC, B = 0.18, 0.01  # N*m, N*m*s/rad


def _gravity(p):  # m g l_c of link (0.2 kg, centre 0.15 m) and tip payload (0.3 m)
    return G * (0.2 * 0.15 + p * 0.3)


def _inertia(p):  # thin rod about its end + tip sphere (r 0.025 m) + N^2 J_rotor
    return 0.2 * 0.3**2 / 3 + p * 0.3**2 + 0.4 * p * 0.025**2 + 43**2 * 142e-7


def _reference(n: int, seed: int = 7) -> np.ndarray:  # the suite's kind; not a test seed
    return RandomStepsReference(seed=seed, low_rad=-0.7, high_rad=0.7, min_hold_s=1.0,
                                max_hold_s=3.0).sample(np.arange(n) * H)


class _Recorder:
    """Passes a controller through and records its estimates at every sample."""

    def __init__(self, ctrl) -> None:
        self.ctrl, self.name = ctrl, ctrl.name
        self.payload, self.coulomb = [], []

    def reset(self) -> None:
        self.ctrl.reset()

    def compute(self, t_s, reference_rad, measured_rad):
        u = self.ctrl.compute(t_s, reference_rad, measured_rad)
        self.payload.append(np.copy(self.ctrl.payload_estimate_kg))
        self.coulomb.append(np.copy(self.ctrl.coulomb_estimate_nm))
        return u


# -- the feedforward against closed forms ------------------------------------------------
@pytest.mark.parametrize("payload", [0.0, 0.5, 1.5])
@pytest.mark.parametrize("angle", [-0.7, 0.3, 1.2])
def test_holding_voltage_is_mid_band_and_quadrants_are_the_gears(payload, angle):
    """At rest the feedforward is R G sin(y) (1/eta + eta) / (2 N Kt), inside the gear's
    static band; creeping up (the motor drives) R (G sin y + Fc + b v) / (eta N Kt) + Ke N v,
    creeping down (back-driven) R eta (G sin y - Fc + b v) / (N Kt) + Ke N v."""
    m = ArmModel.from_params()
    grav = _gravity(payload) * math.sin(angle)
    rest, _, dv_dfc, _, moving = m.feedforward(payload, FC, angle, 0.0, 0.0)
    assert rest == pytest.approx(R * grav * (1 / ETA + ETA) / 2 / K, rel=1e-12, abs=1e-15)
    # the static band of |i| that holds the arm, the sign of i that of the load
    band = (ETA * (abs(grav) - FC) / K, (abs(grav) + FC) / (ETA * K))
    assert band[0] < abs(rest) / R < band[1] and rest * grav >= 0
    assert dv_dfc == 0.0 and moving == 0.0  # no friction regressor, no learning from I
    for v in (1e-2, -1e-2):  # sliding slowly either way: the gear's quadrant decides
        volts, *_ = m.feedforward(payload, FC, angle, v, 0.0)
        torque = grav + math.copysign(FC, v) + B * v
        amps = torque / (ETA * K) if torque * v > 0 else ETA * torque / K
        assert volts == pytest.approx(R * amps + KE_N * v, rel=1e-9)


def test_inertia_and_payload_regressor():
    """Accelerating while sliding forward: V = R (J(p) a + b v + Fc + G sin y) / (eta N Kt)
    + Ke N v, and dV/dp = R (dJ/dp a + g l sin y) / (eta N Kt)."""
    m = ArmModel.from_params()
    p, y, v, a = 0.8, 0.4, 1.1, 5.0
    volts, dv_dp, dv_dfc, current, moving = m.feedforward(p, FC, y, v, a)
    torque = _inertia(p) * a + B * v + FC + _gravity(p) * math.sin(y)
    assert current == pytest.approx(torque / (ETA * K), rel=1e-12)
    assert volts == pytest.approx(R * torque / (ETA * K) + KE_N * v, rel=1e-12)
    dj = 0.3**2 + 0.4 * 0.025**2
    assert dv_dp == pytest.approx(R * (dj * a + G * 0.3 * math.sin(y)) / (ETA * K), rel=1e-12)
    assert dv_dfc == pytest.approx(R / (ETA * K), rel=1e-12) and moving == 1.0


def test_controller_holds_with_the_feedforward_at_rest():
    """ctff with zero gains, at rest at its reference, outputs the holding voltage (to the
    prefilter's rest state, whose velocity is 0 to rounding)."""
    c = ComputedTorque(H, 24.0, kp=0.0, ki=0.0, payload_kg=1.0)
    for _ in range(3):
        u = c.compute(0.0, 0.5, 0.5)
    assert u == pytest.approx(R * _gravity(1.0) * math.sin(0.5) * (1 / ETA + ETA) / 2 / K,
                              rel=1e-8)


def test_model_file_is_the_model():
    """A config file's arm and motor sections are the model; the plant is not consulted."""
    m = ArmModel.from_params(ArmParams(link_length_m=0.4, link_mass_kg=0.35),
                             MotorParams(resistance_ohm=0.45))
    assert m.gravity_per_kg_nm == pytest.approx(G * 0.4)
    assert m.gravity_nm == pytest.approx(G * 0.35 * 0.2)
    assert m.resistance_ohm == 0.45


def test_model_option_reads_a_config_file(tmp_path):
    path = tmp_path / "bench.json"
    path.write_text(json.dumps({"arm": {"link_length_m": 0.4}, "motor": {"gear_efficiency":
                                                                          0.6}}))
    c = registry.make_controller("ctff", H, 24.0, options={"model": str(path)})
    assert c.model == ArmModel.from_params(ArmParams(link_length_m=0.4),
                                           MotorParams(gear_efficiency=0.6))
    assert c.describe()["model"]["file"] == str(path)


# -- the feedforward alone, and the adaptation, in the loop ----------------------------------
@pytest.mark.parametrize("payload", [0.0, 1.5])
def test_feedforward_alone_follows_the_reference_model(payload):
    """On the nominal plant with the true payload, feedback off, the arm stays within one
    sample of the model's motion, h max|v_m|: the feedforward inverts the plant's
    continuous equations, and what it cannot invert (the voltage held over the step, MuJoCo's
    semi-implicit Euler, the exact-ZOH model) shifts the motion by at most a sample. A wrong
    payload (0.5 kg in the model) breaks that bound."""
    n = 8000
    r = _reference(n)
    y_model = ReferenceModel().simulate(r, H, y0=0.0)
    bound = np.max(np.abs(np.diff(y_model)))  # h max|v_m|
    plant = Plant(ArmParams(payload_kg=payload), config=SimConfig(duration_s=n * H))
    traj = plant.run(ComputedTorque(H, 24.0, kp=0.0, ki=0.0, payload_kg=payload), r)
    err = np.abs(traj.angle_rad - y_model)
    assert np.ptp(traj.angle_rad) > 0.5  # it moved
    assert err.max() < bound
    wrong = plant.run(ComputedTorque(H, 24.0, kp=0.0, ki=0.0, payload_kg=0.5), r)
    assert np.abs(wrong.angle_rad - y_model).max() > bound


def test_payload_estimate_at_a_hold_moves_as_the_linearisation_predicts():
    """Holding 0.6 rad with 1.2 kg while the estimate starts at 0.5 kg, on an ideal gear with
    no Coulomb friction (no static band: the linearisation holds), the controller given that
    plant as its model: the estimate's error decays at the slowest root of the exact hold's
    cubic (ArmModel.hold_polynomial with the integrator's share off, the model at rest) and
    settles at the share ki / (ki + kp gamma_e Y^2) of the initial error that the integrator
    keeps."""
    motor = MotorParams(gear_efficiency=1.0)
    model_arm = ArmParams(payload_kg=0.5, coulomb_friction_nm=0.0)
    cfg = SimConfig(duration_s=5.0, initial_angle_rad=0.6)
    plant = Plant(ArmParams(payload_kg=1.2, coulomb_friction_nm=0.0), motor,
                  SensorParams(counts_per_rev=0), cfg)
    ctrl = AdaptiveComputedTorque(H, 24.0, gamma_i=10.0, gamma_e=10.0, gamma_f=10.0,
                                  arm=model_arm, motor=motor)
    rec = _Recorder(ctrl)
    plant.run(rec, np.full(cfg.n_steps, 0.6))
    err = np.array(rec.payload) - 1.2
    y = G * 0.3 * math.sin(0.6) * R / K  # dV/dp at the hold, V/kg (eta = 1)
    share = 400.0 / (400.0 + 200.0 * 10.0 * y * y)
    assert err[-1] == pytest.approx(share * (0.5 - 1.2), rel=0.02)
    cubic = ctrl.model.hold_polynomial(1.2, 0.6, 200.0, 400.0, 0.0, 10.0)[:4]
    slowest = max(np.roots(cubic).real)
    left = np.abs(err - err[-1])
    t = np.arange(err.size) * H
    window = (left < 0.05) & (left > 1e-4)
    rate = np.polyfit(t[window], np.log(left[window]), 1)[0]
    assert rate == pytest.approx(slowest, rel=0.05)


def test_payload_estimate_learns_from_moves_on_the_real_gear():
    """On the nominal plant (gear band, Coulomb friction) the moves of a random-step
    reference identify the payload (friction adaptation off): from 0.5 kg to within 3 % of
    each true payload by the end of the first move (this reference's first step, at 2.25 s,
    holds until 4.8 s), within 1 % after 8 s."""
    n = 8000
    r = _reference(n)
    for true in (0.0, 1.0, 2.0):  # one arm at a time: floats are faster than 3-arm arrays
        plant = Plant(ArmParams(payload_kg=true), config=SimConfig(duration_s=n * H))
        rec = _Recorder(AdaptiveComputedTorque(H, 24.0, gamma_f=0.0))
        plant.run(rec, r)
        scale = max(true, 1.0)  # 0 kg: within 3 % of 1 kg
        assert abs(rec.payload[4790] - true) < 0.03 * scale, rec.payload[4790]
        assert abs(rec.payload[-1] - true) < 0.01 * scale, rec.payload[-1]


def test_estimates_stay_in_their_projections():
    """A 3 kg payload with p_max 2.5, an empty arm with p_min 0.3, heavy noise and fast rates:
    the estimates never leave [p_min, p_max] and [0, Fc_max], and reach the bounds."""
    n = 4000
    for true, bound in ((3.0, 2.5), (0.0, 0.3)):
        plant = Plant(ArmParams(payload_kg=true), sensor=SensorParams(noise_std_rad=5e-3),
                      config=SimConfig(duration_s=n * H))
        rec = _Recorder(AdaptiveComputedTorque(
            H, 24.0, gamma_i=100.0, gamma_e=20.0, gamma_f=20.0, payload_kg=0.5,
            payload_min_kg=0.3, payload_max_kg=2.5, coulomb_max_nm=0.4))
        plant.run(rec, _reference(n))
        p, f = np.array(rec.payload), np.array(rec.coulomb)
        assert p.min() >= 0.3 and p.max() <= 2.5 and f.min() >= 0.0 and f.max() <= 0.4
        assert bound in (p.max(), p.min())  # it reached the bound and stayed within


# -- the pieces against the project's own -------------------------------------------------
def _readings(n: int = 1500, noise: float = 0.0, seed: int = 3):
    """A measured angle sequence (a lagging, noisy copy of the reference's model)."""
    rng = np.random.default_rng(seed)
    r = _reference(n, seed=seed)
    y = ReferenceModel(2.0, 1.0).simulate(r, H, y0=0.0) + rng.normal(0, noise, n)
    return r, y


def test_one_arm_equals_arm_k_of_a_batch():
    """Per-arm gains and rates: each arm of a batch gives what a single-arm controller
    gives on the same readings (voltages and estimates, to the bit: one compiled law)."""
    r, y = _readings(noise=1e-3)
    per = {"kp": [50.0, 120.0, 200.0], "ki": [100.0, 250.0, 400.0],
           "gamma_i": [1.0, 30.0, 90.0], "gamma_e": [0.0, 5.0, 18.0],
           "gamma_f": [0.0, 3.0, 15.0], "sigma0_rad": [5e-4, 2e-3, 8e-3],
           "ki_exponent": [1.0, 1.4, 2.0]}
    ys = y[:, None] + np.array([0.0, 0.01, -0.02])  # each arm its own readings
    batch = AdaptiveComputedTorque(H, 24.0, n_arms=3, **{k: np.array(v) for k, v in
                                                          per.items()})
    singles = [AdaptiveComputedTorque(H, 24.0, **{k: v[j] for k, v in per.items()})
               for j in range(3)]
    fixed = ComputedTorque(H, 24.0, kp=np.array(per["kp"]), ki=np.array(per["ki"]), n_arms=3)
    fixed1 = [ComputedTorque(H, 24.0, kp=per["kp"][j], ki=per["ki"][j]) for j in range(3)]
    for k in range(r.size):
        u = batch.compute(k * H, r[k], ys[k])
        uf = fixed.compute(k * H, r[k], ys[k])
        for j in range(3):
            assert singles[j].compute(k * H, r[k], ys[k, j]) == u[j]
            assert fixed1[j].compute(k * H, r[k], ys[k, j]) == uf[j]
    for j in range(3):
        assert singles[j].payload_estimate_kg == batch.payload_estimate_kg[j]
        assert singles[j].coulomb_estimate_nm == batch.coulomb_estimate_nm[j]


# -- the stability argument ----------------------------------------------------------------
def test_routh_matches_the_roots():
    rng = np.random.default_rng(0)
    for _ in range(2000):
        c = np.concatenate([[1.0], rng.uniform(-0.2, 3.0, 4) ** 3])
        assert routh_stable(c) == bool(np.all(np.roots(c).real < 0))


@pytest.mark.parametrize("name", ["ctff-tuned", "ctff-adaptive-tuned", "ctff-adaptive-robust"])
def test_shipped_gains_meet_the_hold_conditions(name):
    """Over payloads 0-2.5 kg, 0 < |y| <= 0.8 rad, both gear quadrants, the model creeping
    (every rate on) and at an exact hold (the integrator's share and the friction rate off),
    and the noise schedule's gains at noise up to 5e-3 rad: every root of the hold's
    polynomial in the left half-plane."""
    if name not in registry.shipped_gains():
        pytest.skip(f"{name} not shipped")
    g = registry.read_gains(registry.shipped_gains()[name])
    for key, (lo, hi) in g.data["bounds"].items():  # tuned within the documented bounds
        assert (lo, hi) == TUNING_BOUNDS[key]
    ctrl = registry.make_controller(g.controller, H, 24.0, options=g.options)
    m = ctrl.model
    cases = [(0.0, 0.0, 0.0)]  # ctff: the PI alone
    levels = [1.0]
    if g.controller == "ctff-adaptive":
        gi, ge, gf = float(ctrl.gamma_i), float(ctrl.gamma_e), float(ctrl.gamma_f)
        cases = [(gi, ge, gf), (0.0, ge, 0.0)]  # creeping; an exact hold
        levels = [1.0 / (1.0 + s / float(ctrl.schedule.sigma0)) for s in (0, 1e-3, 5e-3)]
    q = float(getattr(ctrl, "ki_exponent", 1.0))
    for level in levels:
        kp, ki = float(ctrl.kp) * level, float(ctrl.ki) * level**q
        for p in np.linspace(0.0, 2.5, 11):
            for y in np.linspace(0.05, 0.8, 16):
                for driving in (True, False):
                    for rates in cases:
                        c = m.hold_polynomial(p, y, kp, ki, *rates, driving)
                        if c[4] == 0.0:  # s times a cubic
                            assert np.all(np.roots(c[:4]).real < 0), (p, y, driving, rates)
                        else:
                            assert routh_stable(c), (p, y, driving, level, rates)


# -- bad options --------------------------------------------------------------------------
@pytest.mark.parametrize("options, message", [
    ({"kp": -1.0}, "kp must be a finite gain"),
    ({"gamma_i": -0.1}, "gamma_i must be a number in"),
    ({"gamma_e": [1.0, 2.0]}, "gamma_e: need one value or one per arm"),
    ({"sigma0_rad": 0.0}, "sigma0_rad must be a number in"),
    ({"ki_exponent": float("nan")}, "ki_exponent must be a number in"),
    ({"payload_kg": 3.0}, "need payload_min_kg <= payload_kg <= payload_max_kg"),
    ({"payload_min_kg": -1.0}, "payload_min_kg must be a number in"),
    ({"coulomb_max_nm": 0.1}, "coulomb_max_nm (0.1) must be at least"),
    ({"friction_speed_rad_s": 0.0}, "friction_speed_rad_s must be a finite number > 0"),
    ({"noise_tau_s": -1.0}, "noise_tau_s must be a finite number > 0"),
    ({"model": "no/such/file.json"}, "cannot read it as JSON"),
    ({"model": "x.json", "arm": ArmParams()}, "not both"),
])
def test_bad_options_give_a_clear_value_error(options, message):
    with pytest.raises(ValueError) as exc:
        AdaptiveComputedTorque(H, 24.0, n_arms=3 if "gamma_e" in options else 1, **options)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_bad_model_file_and_registry_errors(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"arm": {"link_length_m": -1}}))
    with pytest.raises(ValueError, match="model file .*bad.json: arm: link_length_m"):
        ComputedTorque(H, 24.0, model=str(bad))
    bad.write_text("[1, 2]")
    with pytest.raises(ValueError, match="need a JSON object"):
        ComputedTorque(H, 24.0, model=str(bad))
    with pytest.raises(UserError, match="controller ctff: kp must be"):  # one line, a UserError
        registry.make_controller("ctff", H, 24.0, options={"kp": 1e9})
    with pytest.raises(UserError, match="has no option 'gamma_i'"):
        registry.make_controller("ctff", H, 24.0, options={"gamma_i": 1.0})
    with pytest.raises(ValueError, match="n_arms must be an integer"):
        ComputedTorque(H, 24.0, n_arms=0)


def test_tune_takes_ctff_adaptive(tmp_path, monkeypatch, armsim_run):
    """tune_pid.py's wiring for ctff-adaptive: its rate ranges become bounds, kd (which it
    lacks) is not defaulted in, and the file it writes is a gains file the registry reads.
    The optimiser itself is replaced by one that returns the lower bounds (the optimiser is
    tests/test_tuning.py's; the shipped files are the real runs)."""
    from armsim.training import tuning

    def lower_bounds(spec, log=None, objective=None):
        options = {k: lo for k, (lo, _) in spec.bounds.items()}
        return tuning.TuningResult(spec, options, 0.0, 0, 0, [], 0.0)

    monkeypatch.setattr(tuning, "tune_gains", lower_bounds)
    out = tmp_path / "g.json"
    code, _, err = armsim_run("tune_pid.py", "--controller", "ctff-adaptive", "--gamma-i-range",
                              "1", "100", "--quiet", "--out", out)
    assert code == 0, err
    g = registry.read_gains(out)
    assert g.controller == "ctff-adaptive" and g.data["bounds"] == {
        "kp": [0.0, 200.0], "ki": [0.0, 400.0], "gamma_i": [1.0, 100.0]}
    assert g.options["gamma_i"] == 1.0
    code, _, err = armsim_run("tune_pid.py", "--controller", "ctff", "--kd-range", "0", "1",
                              "--out", tmp_path / "h.json")
    assert code == 2 and "kd" in err


# -- the ring schedule (issue 32) ---------------------------------------------------------------
def _ring_response(schedule, error):
    return np.array([schedule.gain(e) for e in error])


def test_the_ring_schedule_is_off_by_default():
    from controllers.ctff import AdaptiveComputedTorque

    c = AdaptiveComputedTorque(1e-3, 24.0)
    assert c.ring.ring0 is None
    assert all(c.ring.gain(e) == 1.0 for e in (0.0, 0.1, -3.0))
    assert c.describe()["ring0_rad"] is None


def test_the_ring_schedule_cuts_the_gains_on_a_resonance_and_not_on_the_model_motion():
    """A 15 Hz oscillation of 5 mrad in the error drives g_r below 0.2 within 0.2 s; a 0.5 Hz
    error of the same amplitude (the reference model's band, a first-order high-pass at 3 Hz
    passes a sixth of it) keeps g_r above 1/2; once the ringing stops the gains come back
    with the release time constant."""
    from controllers.ctff import RingSchedule

    dt, a0 = 1e-3, 1e-3
    t = np.arange(0.0, 1.0, dt)
    ring = RingSchedule(a0, dt, release_s=0.5)
    g = _ring_response(ring, 5e-3 * np.sin(2 * np.pi * 15.0 * t))
    assert g[int(0.2 / dt):].max() < 0.2
    env = ring.envelope
    g_after = _ring_response(ring, np.zeros(int(0.5 / dt)))  # quiet for one release time
    assert ring.envelope == pytest.approx(env * math.exp(-1.0), rel=0.05)
    assert g_after[-1] > g[-1]
    slow = RingSchedule(a0, dt, release_s=0.5)
    assert _ring_response(slow, 5e-3 * np.sin(2 * np.pi * 0.5 * t)).min() > 0.5


def test_the_ring_schedule_of_many_arms_is_that_of_each():
    from controllers.ctff import RingSchedule

    dt = 1e-3
    rng = np.random.default_rng(3)
    err = rng.normal(0.0, 2e-3, (300, 3))
    a0, rel = np.array([1e-3, 3e-3, 1e-2]), np.array([0.5, 2.0, 20.0])
    rms = np.array([0.02, 0.05, 0.3])
    many = RingSchedule(a0, dt, rel, n_arms=3, rms_s=rms)
    g_many = np.array([many.gain(e) for e in err])
    for j in range(3):
        one = RingSchedule(float(a0[j]), dt, float(rel[j]), rms_s=float(rms[j]))
        np.testing.assert_array_equal(_ring_response(one, err[:, j]), g_many[:, j])


# -- the ring schedule's ratchet law ------------------------------------------------------------
def test_the_band_noise_gain_is_the_band_filters_white_noise_variance():
    """noise_gain (a sum of the band filter's squared impulse response) against the variance
    of white noise run through the schedule's own band state (Monte Carlo over 40 arms of
    10 k samples each, the first 2 s left out: 4 %)."""
    from controllers.ctff import RingSchedule

    dt, arms = 1e-3, 40
    ring = RingSchedule(1.0, dt, n_arms=arms)
    x = np.random.default_rng(7).normal(0.0, 1.0, (10_000, arms))
    band = np.empty(x.shape)
    for k, e in enumerate(x):
        ring.gain(e)
        band[k] = ring.state[2]
    assert np.var(band[2000:]) == pytest.approx(ring.noise_gain, rel=0.04)
    assert 0.05 < ring.noise_gain < 0.2  # about (40 - 3) pi / 2 Hz of a 500 Hz band


def test_the_ratchet_grows_at_its_closed_form_rate_caps_at_the_floor_and_releases():
    """A sinusoid of band RMS a > a0 (amplitude A at 15 Hz through the band filter's gain
    |H|, from its difference equations) raises d by rate * (a / a0 - 1) per
    second once the mean square has settled; d stops at 1 / floor - 1 (g_r = floor); quiet,
    d decays with the release; below a0, d never moves; the noise share is subtracted."""
    from controllers.ctff import RingSchedule

    dt, f, amp, a0, rate = 1e-3, 15.0, 2e-3, 5e-4, 2.0
    probe = RingSchedule(1.0, dt)
    hp, lp, z = probe.hp, probe.lp, np.exp(2j * np.pi * f * dt)
    # the band's transfer function from its difference equations, at f
    gain_f = abs(hp * (1 - 1 / z) / (1 - hp / z) * lp / (1 - (1 - lp) / z))
    a = gain_f * amp / math.sqrt(2.0)
    t = np.arange(0.0, 2.0, dt)
    sine = amp * np.sin(2 * np.pi * f * t)
    ring = RingSchedule(a0, dt, release_s=1e4, rms_s=0.2, rate_per_s=rate, floor=0.01)
    _ring_response(ring, sine[:1000])  # the mean square settles (5 time constants)
    d1 = ring.envelope
    _ring_response(ring, sine[1000:])
    assert (ring.envelope - d1) / 1.0 == pytest.approx(rate * (a / a0 - 1.0), rel=0.02)
    capped = RingSchedule(a0, dt, release_s=1e4, rate_per_s=1e4, floor=0.1)
    g = _ring_response(capped, sine)
    assert capped.envelope == pytest.approx(9.0) and g[-1] == pytest.approx(0.1)
    released = RingSchedule(a0, dt, release_s=0.5, rate_per_s=1e4, floor=0.1)
    _ring_response(released, sine)
    _ring_response(released, np.zeros(500))  # the mean square falls below a0^2 (10 of its tau)
    d = released.envelope
    _ring_response(released, np.zeros(500))
    assert released.envelope == pytest.approx(d * math.exp(-1.0), rel=0.01)
    quiet = RingSchedule(1.2 * a, dt, rate_per_s=1e4)
    assert _ring_response(quiet, sine[:1000]).min() == 1.0 and quiet.envelope == 0.0
    noisy = RingSchedule(0.8 * a, dt, rate_per_s=1e4, noise_factor=1.0)
    assert np.all([noisy.gain(e, (a / 0.8) ** 2 / noisy.noise_gain) == 1.0 for e in sine])


def _resonant_loop(kp: float, ring=None, n: int = 6000):
    """A linear resonant plant (a 15 Hz mode, damping ratio 0.05, 3 samples of delay, 1 kHz)
    under u = -kp g_r y from a 1 mrad start: the output, and the closed loop's spectral radius
    at a gain, from its companion matrix."""
    dt, w, z, delay = 1e-3, 2 * np.pi * 15.0, 0.05, 3
    # zero-order-hold discretisation of w^2 / (s^2 + 2 z w s + w^2), by the matrix exponential
    a = np.array([[0.0, 1.0], [-w * w, -2 * z * w]])
    b = np.array([0.0, w * w])
    m = np.zeros((3, 3))
    m[:2, :2], m[:2, 2] = a * dt, b * dt
    from scipy.linalg import expm

    e = expm(m)
    ad, bd = e[:2, :2], e[:2, 2]

    def radius(k):
        size = 2 + delay
        cl = np.zeros((size, size))
        cl[:2, :2] = ad
        cl[:2, 2 + delay - 1] = bd  # the oldest queued input acts
        cl[2, 0] = -k  # u[k] = -k y[k] enters the queue
        for j in range(1, delay):
            cl[2 + j, 2 + j - 1] = 1.0
        return max(abs(np.linalg.eigvals(cl)))

    x, queue, y = np.array([1e-3, 0.0]), [0.0] * delay, np.empty(n)
    for k in range(n):
        y[k] = x[0]
        g = 1.0 if ring is None else ring.gain(-x[0])
        queue.append(-kp * g * x[0])
        x = ad @ x + bd * queue.pop(0)
    return y, radius


def test_a_loop_above_its_critical_gain_does_not_sustain_an_oscillation_with_the_ratchet():
    """The describing-function argument in the module docstring, on a linear plant: at twice
    its critical gain (found from the closed loop's eigenvalues) the fixed-gain loop grows, the
    envelope law with a0 well above the detector's 0.5 mrad settles into a sustained
    oscillation near a0 sqrt(k / k_c - 1) (its equilibrium), and the ratchet's loop ends with
    a gain below k_c and its oscillation decayed to nothing."""
    from scipy.optimize import brentq

    from controllers.ctff import RingSchedule

    _, radius = _resonant_loop(0.0, n=1)
    k_c = brentq(lambda k: radius(k) - 1.0, 1e-3, 50.0)
    kp = 2.0 * k_c
    assert radius(kp) > 1.0 > radius(0.9 * k_c)
    grown, _ = _resonant_loop(kp)
    assert np.abs(grown[-500:]).max() > 10 * 1e-3
    env = RingSchedule(2e-3, 1e-3, release_s=1.0)
    held, _ = _resonant_loop(kp, env)
    late = np.abs(held[-2000:]).max()
    assert late > 0.5e-3  # sustained at the detector's threshold and above
    ratchet = RingSchedule(2e-3, 1e-3, release_s=1e4, rate_per_s=200.0, floor=0.05)
    quiet, _ = _resonant_loop(kp, ratchet)
    g_end = 1.0 / (1.0 + ratchet.envelope)
    assert kp * g_end < k_c and radius(kp * g_end) < 1.0
    assert np.abs(quiet[-1000:]).max() < 1e-3 * np.abs(quiet).max()
