"""One plant for N >= 1 arms: arm k of a batch is a single-arm run, for every feature; the
step API is the rollout's own stepping; the scalar and array forms of the laws agree."""

import math
import shutil
from dataclasses import replace

import numpy as np
import pytest

from armsim.errors import DivergenceError
from armsim.faults import (
    EncoderDropout,
    Faults,
    PayloadChange,
    SensorNoise,
    SupplySag,
    TorqueImpulse,
)
from armsim.model import MODEL_DIR
from armsim.ops import ARRAY, SCALAR
from armsim.params import ArmParams, MotorParams, ParamError, SensorParams, SimConfig
from armsim.plant import Plant
from armsim.references import RandomStepsReference, StepReference
from armsim.trajectory import ARM_COLUMNS
from controllers import PID
from controllers.ann_mrc import load_controller

CFG = SimConfig(duration_s=3.0)
SENSOR = SensorParams(noise_std_rad=1e-4)
REFS = [RandomStepsReference(seed=s, min_hold_s=0.3, max_hold_s=1.0) for s in range(4)]
ALL_FAULTS = {
    "sensor_noise": Faults((SensorNoise(0.5, 1.0, 0.01),)),
    "encoder_dropout": Faults((EncoderDropout(1.0, 0.3),)),
    "encoder_stuck": Faults((EncoderDropout(0.8, 0.4, 0.3),)),
    "supply_sag": Faults((SupplySag(0.6, 0.5, 0.0),)),  # dead supply
    "torque_impulse": Faults((TorqueImpulse(1.2, 0.1, 3.0),)),
    "payload_change": Faults((PayloadChange(1.7, 1.5),)),
}


def single(payload, seed, ref, faults=None, events=(), xml=None, **pid):
    kw = {} if xml is None else {"xml_path": xml}
    plant = Plant(ArmParams(payload_kg=payload), sensor=SENSOR,
                  config=SimConfig(duration_s=CFG.duration_s, seed=seed), **kw)
    return plant.run(PID(1e-3, 24.0, **pid), ref, payload_events=events, faults=faults).data


def test_arm_k_of_a_batch_matches_a_single_arm_run():
    payloads, kps = [0.0, 0.5, 1.3, 2.0], [25.0, 25.0, 30.0, 20.0]
    after = [1.0, 0.0, 0.5, 2.0]
    batch = Plant([ArmParams(payload_kg=p) for p in payloads], sensor=SENSOR, config=CFG,
                  seeds=[10, 11, 12, 13])
    bt = batch.run(PID(1e-3, 24.0, kp=kps, n_arms=4), REFS, payload_events=[(1.5, after)])
    for k in range(4):
        tr = single(payloads[k], 10 + k, REFS[k], events=[(1.5, after[k])], kp=kps[k])
        np.testing.assert_allclose(bt.arm(k).data, tr, rtol=0, atol=1e-9)


@pytest.mark.parametrize("kind", list(ALL_FAULTS))
def test_every_fault_gives_the_same_result_single_and_batched(kind):
    """Each fault in arm 1 of a 3-arm batch (arms 0 and 2 fault-free) equals a single run."""
    faults = [Faults(), ALL_FAULTS[kind], Faults()]
    batch = Plant([ArmParams(payload_kg=p) for p in (0.3, 0.8, 1.1)], sensor=SENSOR, config=CFG,
                  seeds=[1, 2, 3])
    bt = batch.run(PID(1e-3, 24.0, n_arms=3), REFS[1:4], faults=faults)
    for k, payload in enumerate((0.3, 0.8, 1.1)):
        tr = single(payload, k + 1, REFS[k + 1], faults=faults[k])
        np.testing.assert_allclose(bt.arm(k).data, tr, rtol=0, atol=1e-9, err_msg=kind)
    clean = single(0.8, 2, REFS[2])
    assert not np.allclose(bt.arm(1).data, clean)  # the fault changed that arm


def test_a_custom_mjcf_runs_the_same_single_and_batched(tmp_path):
    for f in ("arm.xml", "scene.xml"):
        shutil.copy(MODEL_DIR / f, tmp_path / f)
    text = (tmp_path / "scene.xml").read_text().replace('gravity="0 0 -9.81"',
                                                          'gravity="0 0 -4.0"')
    (tmp_path / "scene.xml").write_text(text)
    xml = tmp_path / "scene.xml"
    batch = Plant([ArmParams(payload_kg=p) for p in (0.2, 0.9)], sensor=SENSOR, config=CFG,
                  seeds=[0, 1], xml_path=xml)
    bt = batch.run(PID(1e-3, 24.0, n_arms=2), REFS[:2])
    for k, payload in enumerate((0.2, 0.9)):
        np.testing.assert_allclose(bt.arm(k).data, single(payload, k, REFS[k], xml=xml), rtol=0,
                                   atol=1e-9)
    # and the custom model is used: lower gravity, another trajectory than the default
    assert not np.allclose(bt.arm(1).data, single(0.9, 1, REFS[1]))


def test_per_arm_motors_and_friction_match_single_runs():
    arms = [ArmParams(), ArmParams(coulomb_friction_nm=0.36, viscous_damping_nm_s_per_rad=0.02)]
    motors = [MotorParams(), MotorParams(resistance_ohm=0.299 * 1.3)]
    bt = Plant(arms, motors, SENSOR, CFG, seeds=[0, 0]).run(PID(1e-3, 24.0, n_arms=2),
                                                            REFS[0])
    for k in range(2):
        tr = Plant(arms[k], motors[k], SENSOR, CFG).run(PID(1e-3, 24.0), REFS[0])
        np.testing.assert_allclose(bt.arm(k).data, tr.data, rtol=0, atol=1e-9)
    assert not np.allclose(bt.arm(0).data, bt.arm(1).data)


def test_batched_ann_matches_single_arm_runs():
    """Three arms of one batch against three single runs. The controller is the same kernel
    per arm (equal to the bit on equal inputs), but the batched plant differs from single ones
    in the last bit (5e-17 N*m at the first step); with ann's high gains it grows to about
    2e-7 over the 2 s (measured), so the bar is 1e-6 (the
    next arm's payload instead of its own changes the angle by 4e-2 rad, the current by 12 A)."""
    cfg = SimConfig(duration_s=2.0)
    payloads = [0.0, 0.7, 1.5]
    bt = Plant([ArmParams(payload_kg=p) for p in payloads], config=cfg).run(
        load_controller(n_arms=3), REFS[:3])
    for k in range(3):
        tr = Plant(ArmParams(payload_kg=payloads[k]), config=cfg).run(load_controller(),
                                                                      REFS[k])
        np.testing.assert_allclose(bt.arm(k).data, tr.data, rtol=0, atol=1e-6)


def test_step_api_is_the_rollout():
    """reset + step with the controller outside gives the rollout's trajectory exactly."""
    plant = Plant(sensor=SENSOR, config=SimConfig(duration_s=1.0, control_dt_s=5e-3))
    ref = StepReference(0.0, 0.4, 0.1)
    rolled = plant.run(PID(5e-3, 24.0), ref, faults=ALL_FAULTS["supply_sag"]).data
    pid = PID(5e-3, 24.0)
    obs = plant.reset(reference=ref, faults=ALL_FAULTS["supply_sag"])
    r = ref.sample(np.arange(plant.n_steps) * 1e-3)
    while obs.time_s < 1.0 - 1e-9:
        obs = plant.step(pid.compute(obs.time_s, float(r[round(obs.time_s / 1e-3)]),
                                     obs.measured_rad))
    np.testing.assert_array_equal(plant.trajectory().data, rolled)
    assert obs.time_s == pytest.approx(1.0)
    assert obs.angle_rad == pytest.approx(plant.data.qpos[0])
    with pytest.raises(RuntimeError, match="horizon"):
        plant.step(0.0)


def test_step_api_observation_of_n_arms():
    plant = Plant(config=SimConfig(duration_s=0.5), n_arms=3)
    obs = plant.reset(angle_rad=np.array([0.0, 0.2, -0.2]))
    assert obs.measured_rad.shape == (3,)
    np.testing.assert_allclose(obs.angle_rad, [0.0, 0.2, -0.2])
    for _ in range(100):
        obs = plant.step(np.array([6.0, 0.0, -6.0]))
    assert obs.velocity_rad_s[0] > 0 > obs.velocity_rad_s[2]
    assert obs.current_a.shape == (3,)


def test_batch_divergence_names_the_arm():
    batch = Plant(config=SimConfig(duration_s=1.0), n_arms=2)
    batch.max_speed_rad_s = np.array([0.5, 0.5])
    refs = np.zeros((1000, 2))
    refs[:, 1] = 1.0
    with pytest.raises(DivergenceError, match=r"arm\(s\) 1"):
        batch.run(PID(1e-3, 24.0, n_arms=2), refs)


def test_bad_plant_settings():
    with pytest.raises(ParamError, match="seed"):
        Plant(n_arms=2, seeds=[1])
    with pytest.raises(ParamError, match="payload"):
        Plant([ArmParams(), ArmParams()]).set_payload([0.5, -1.0])
    with pytest.raises(ParamError, match="different lengths"):
        Plant([ArmParams()] * 2, [MotorParams()] * 3)
    with pytest.raises(ParamError, match="counts_per_rev"):
        Plant(sensor=[SensorParams(), SensorParams(counts_per_rev=0)])


@pytest.mark.parametrize("x", [-3.5, -1.0, -0.0, 0.0, 0.3, 2.0, 7.25, math.pi])
def test_scalar_and_array_ops_agree_to_the_bit(x):
    xs = np.array([x, -x, 0.5 * x])
    for i, v in enumerate(xs):
        assert SCALAR.clip(float(v), -1.0, 2.0) == ARRAY.clip(xs, -1.0, 2.0)[i]
        assert SCALAR.where(v > 0, v, -v) == ARRAY.where(xs > 0, xs, -xs)[i]
        assert SCALAR.floor(float(v) / 0.3 + 0.5) == ARRAY.floor(xs / 0.3 + 0.5)[i]
    assert SCALAR.all_finite(x) and ARRAY.all_finite(xs)
    assert not SCALAR.all_finite(math.nan) and not ARRAY.all_finite(np.array([x, math.inf]))


def test_set_parameters_is_a_new_plant_to_the_bit():
    """A plant given new friction, payload, motor and sensor parameters (set_parameters: no
    recompiling) runs exactly as a plant built with them, payload change included, and holds
    the compiler's statistics of the new masses and armature; what the compiled model holds
    (the link, a second hinge) is refused in one line."""
    cfg = SimConfig(duration_s=0.6, control_dt_s=0.002)
    a0, m0, s0 = ArmParams(), MotorParams(), SensorParams()
    arms = [replace(a0, coulomb_friction_nm=0.05, static_friction_nm=0.02, payload_kg=0.0),
            replace(a0, viscous_damping_nm_s_per_rad=0.05, friction_asymmetry=0.3,
                    payload_kg=1.3)]
    motors = [replace(m0, resistance_ohm=3.1, rotor_inertia_kg_m2=2e-6),
              replace(m0, current_limit_a=2.0, gear_efficiency=0.7, gear_static_loss=0.4)]
    sensors = [replace(s0, offset_rad=0.01), s0]
    ref = StepReference(0.0, 0.8, 0.05)

    def run(plant):
        law = PID(cfg.control_dt_s, m0.supply_voltage_v, kp=30.0, ki=5.0, kd=0.5, n_arms=2)
        cols = plant.run(law, ref, payload_events=[(0.3, 0.7)]).columns
        return {**cols, "measured_rad": plant.observe().measured_rad}

    reused = Plant([a0, a0], [m0, m0], [s0, s0], cfg)
    run(reused)
    reused.set_parameters(arms, motors, sensors)
    fresh = Plant(arms, motors, sensors, cfg)
    got, want = run(reused), run(fresh)
    for k in (*ARM_COLUMNS, "measured_rad"):
        assert np.array_equal(got[k], want[k]), k
    for k in ("meaninertia", "meanmass"):  # the solver's scale follows M
        assert getattr(reused.model.stat, k) == getattr(fresh.model.stat, k), k
    assert np.array_equal(reused.model.body_mass, fresh.model.body_mass)
    with pytest.raises(ParamError, match="link_length_m.*build a new Plant"):
        reused.set_parameters(replace(a0, link_length_m=0.4))
    with pytest.raises(ParamError, match="rigid arms only"):
        reused.set_parameters(a0.with_flexible_joint(15.0, 0.05))
