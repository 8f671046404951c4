"""The flexible joint and the measurement delay (issue 21).

Physics, against independent models:

* the two hinges on one body are the two-inertia model: MuJoCo's joint-space inertia is
  [[I_link + A, I_link], [I_link, I_link]], and the motor's coupled step sees exactly the
  spring's torque k q_flex + c q_flex' as its load (the inertia it moves is the motor side's);
* the link against a held motor rings at sqrt((k + m g l_c) / I_link) with the damping ratio
  set; the free two-inertia mode (no motor torque, no gravity) at sqrt(k (1/I_link + 1/A));
* small-signal open- and closed-loop responses match python-control's linear model of the
  two-inertia plant with the motor's circuit, to first order in the physics step;
* the study PID, unstable on the linear flexible plant, ends in a limit cycle.

Then: rigid arms keep their bits beside flexible ones, the initial state is the static
deflection, a delay of d steps shifts the readings by d steps in every mode, and the new
fields travel through configs, Cases and shards; bad values give one-line errors.
"""

from __future__ import annotations

import json
import math
import shutil

import control as ct
import mujoco
import numpy as np
import pytest

from armsim.config import ConfigError, ExperimentConfig
from armsim.evaluate import cases_of
from armsim.faults import Faults, TorqueImpulse
from armsim.linear import pid_closed_loop, plant_ss
from armsim.metrics import tracking_metrics
from armsim.model import FLEX, MODEL_DIR, ModelError, build_model, load_spec
from armsim.motor import F_EXT
from armsim.params import ArmParams, MotorParams, ParamError, SensorParams, SimConfig
from armsim.plant import Plant
from armsim.references import RandomStepsReference, StepReference
from armsim.shards import ShardedPlant
from controllers import PID
from controllers.base import Controller
from controllers.voltage import OpenLoopVoltage

FLEX_ARM = ArmParams().with_flexible_joint()  # 15 Hz against a held motor at 0.5 kg, zeta 0.05
LINEAR = {"coulomb_friction_nm": 0.0}  # Coulomb friction has no linear model
IDEAL_GEAR = MotorParams(gear_efficiency=1.0)  # nor the gear's loss (test_core_closed_loop)
EXACT = SensorParams(counts_per_rev=0)


def crossings(x: np.ndarray) -> np.ndarray:
    """Indices i where x changes sign between i and i + 1."""
    s = np.signbit(x)
    return np.nonzero(s[1:] != s[:-1])[0]


def half_periods(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Times between successive zero crossings of x (linear interpolation)."""
    i = crossings(x)
    tc = t[i] - x[i] * (t[i + 1] - t[i]) / (x[i + 1] - x[i])
    return np.diff(tc)


def kicked(arm: ArmParams, motor: MotorParams, duration_s: float, xml=None):
    """Zero volts, a 1 ms, 5 N*m torque on the link at t = 0."""
    cfg = SimConfig(duration_s=duration_s)
    plant = Plant(arm, motor, EXACT, cfg, **({"xml_path": xml} if xml else {}))
    return plant.run(OpenLoopVoltage(1e-3, 24.0), np.zeros(cfg.n_steps),
                     faults=Faults((TorqueImpulse(0.0, 1e-3, 5.0),)))


# -- the model ----------------------------------------------------------------------------
def test_the_two_hinges_are_the_two_inertia_model():
    m = build_model([FLEX_ARM], [MotorParams()], 1e-3)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    i_link, a = FLEX_ARM.link_inertia_about_joint_kg_m2(), MotorParams().reflected_inertia_kg_m2
    np.testing.assert_allclose(full, [[i_link + a, i_link], [i_link, i_link]], rtol=1e-12)
    flex = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, FLEX)
    assert m.jnt_stiffness[flex] == FLEX_ARM.joint_stiffness_nm_per_rad
    assert m.dof_damping[m.jnt_dofadr[flex]] == FLEX_ARM.joint_damping_nm_s_per_rad
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    rigid = build_model([ArmParams()], [MotorParams()], 1e-3)
    assert rigid.njnt == 1 and not rigid.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    # a batch built from a flexible arm 0 gives its rigid arms no flex joint
    mixed = build_model([FLEX_ARM, ArmParams(), FLEX_ARM], [MotorParams()] * 3, 1e-3)
    names = [mujoco.mj_id2name(mixed, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(mixed.njnt)]
    assert names == ["shoulder", "flex", "a1_shoulder", "a2_shoulder", "a2_flex"]


def test_the_coupled_step_carries_the_motor_side_and_sees_the_spring_as_its_load():
    """The motor's exact step moves the motor side's inertia A alone: MuJoCo's row shoulder
    minus flex is A qacc_m = tau + k q_flex + c q_flex', so the external torque the step
    infers from MuJoCo's end speed is the spring's, at the step's start, to rounding. (With
    the total inertia in the coupling it is off by about 4 N*m.)"""
    arm = ArmParams(**LINEAR).with_flexible_joint()
    plant = Plant(arm, IDEAL_GEAR, EXACT, SimConfig(duration_s=0.3, initial_angle_rad=0.4))
    plant.reset()
    k, c = arm.joint_stiffness_nm_per_rad, arm.joint_damping_nm_s_per_rad
    fq, fv = plant._flex_q[0], plant._flex_v[0]
    spring, seen = [], []
    for j in range(200):
        spring.append(k * plant.data.qpos[fq] + c * plant.data.qvel[fv])
        plant.step(3.0 * math.sin(40.0 * j * 1e-3))
        seen.append(plant.motor.state[F_EXT, 0])
    assert np.ptp(spring) > 5.0
    np.testing.assert_allclose(seen, spring, rtol=0, atol=1e-11)


def test_the_link_rings_at_the_locked_motor_frequency():
    """A rotor of 1 kg*m^2 (A = 1849 kg*m^2 at the joint) holds the motor side still: the
    kicked link rings at wn = sqrt((k + m g l_c) / I_link), damped by zeta = c / (2 I_link
    wn). Measured 15.05 Hz against 15.01: the semi-implicit Euler step's own +0.28 % (its
    eigenvalues give 15.05 Hz)."""
    arm = ArmParams(**LINEAR, viscous_damping_nm_s_per_rad=0.0).with_flexible_joint()
    tr = kicked(arm, MotorParams(rotor_inertia_kg_m2=1.0), 0.4)
    i_link = arm.link_inertia_about_joint_kg_m2()
    wn = math.sqrt((arm.joint_stiffness_nm_per_rad + arm.gravity_moment_nm()) / i_link)
    zeta = arm.joint_damping_nm_s_per_rad / (2 * i_link * wn)
    v, t = tr.velocity_rad_s[3:], tr.time_s[3:]  # the motor side drifts at 3e-6 rad/s
    f = 1.0 / (2.0 * half_periods(t, v).mean())
    assert f == pytest.approx(wn * math.sqrt(1 - zeta**2) / (2 * math.pi), rel=5e-3)
    assert abs(arm.locked_motor_frequency_hz() - 15.0) < 1e-9  # the helper's definition
    # the decay of the speed's peaks (one between each two crossings): exp(-zeta wn t)
    i = crossings(v)
    peaks = [a + int(np.argmax(np.abs(v[a:b]))) for a, b in zip(i[:-1], i[1:], strict=True)]
    rate = -np.polyfit(t[peaks], np.log(np.abs(v[peaks])), 1)[0]
    assert rate == pytest.approx(zeta * wn, rel=0.02)


def test_the_free_two_inertia_resonance(tmp_path):
    """No gravity, a motor with negligible torque and back-EMF constants, no damping: after
    a kick the link's speed is the drift J/(A + I_link) plus the free mode at
    sqrt(k (1/I_link + 1/A)) (25.75 Hz; measured 25.78)."""
    for f in ("arm.xml", "scene.xml"):
        shutil.copy(MODEL_DIR / f, tmp_path / f)
    scene = tmp_path / "scene.xml"
    scene.write_text(scene.read_text().replace('gravity="0 0 -9.81"', 'gravity="0 0 0"'))
    arm = ArmParams(**LINEAR, viscous_damping_nm_s_per_rad=0.0).with_flexible_joint(
        damping_ratio=0.0)
    free = MotorParams(torque_constant_nm_per_a=1e-9, back_emf_constant_v_s_per_rad=1e-9,
                       gear_efficiency=1.0)
    tr = kicked(arm, free, 0.3, scene)
    drift = 5e-3 / (arm.link_inertia_about_joint_kg_m2() + free.reflected_inertia_kg_m2)
    f = 1.0 / (2.0 * half_periods(tr.time_s[3:], tr.velocity_rad_s[3:] - drift).mean())
    assert f == pytest.approx(arm.free_frequency_hz(free), rel=5e-3)
    assert arm.free_frequency_hz(free) == pytest.approx(25.75, abs=0.01)


def test_small_signals_match_python_controls_two_inertia_model():
    """Open loop (0.02 V step: the link's speed) and closed loop (the study's PI, kd = 0,
    stable on this plant: a 0.05 rad step of the link angle) against ``armsim.linear``'s
    two-inertia model. The closed loop's error is first order in the physics step: 1.0 % of
    the step at 1 ms, 0.5 % at 0.5 ms (the rigid arm's, 0.6 % at 1 ms)."""
    arm = ArmParams(**LINEAR).with_flexible_joint()
    lin = plant_ss(arm, IDEAL_GEAR)
    cfg = SimConfig(duration_s=0.6)
    tr = Plant(arm, IDEAL_GEAR, EXACT, cfg).run(OpenLoopVoltage(1e-3, 24.0, 0.02),
                                                np.zeros(cfg.n_steps))
    speed = ct.ss(lin.A, lin.B, [[0.0, 0.0, 0.0, 1.0, 0.0]], 0.0)
    w = 0.02 * np.squeeze(ct.step_response(speed, T=tr.time_s).outputs)
    assert np.max(np.abs(w - tr.velocity_rad_s)) < 0.01 * np.max(np.abs(w))
    amp, errors = 0.05, []
    loop = pid_closed_loop(lin, 25.0, 17.0, 0.0, 0.005, 1e-3)
    for h in (1e-3, 5e-4):
        cfg = SimConfig(duration_s=0.5, physics_dt_s=h, control_dt_s=1e-3)
        tr = Plant(arm, IDEAL_GEAR, EXACT, cfg).run(PID(1e-3, 24.0, kd=0.0),
                                                    StepReference(0.0, amp, 0.0))
        every = round(1e-3 / h)
        y = amp * np.squeeze(ct.step_response(loop, T=tr.time_s[::every]).outputs)
        errors.append(np.max(np.abs(y - tr.angle_rad[::every])) / amp)
    assert errors[0] < 0.015
    assert errors[1] < 0.6 * errors[0]


def test_the_study_pid_is_unstable_on_the_flexible_arm_and_limit_cycles():
    """The study gains (25/17/11) close the loop on the link angle through the spring: the
    linear model has a pole in the right half plane near the resonance; the current limit
    bounds it into a limit cycle."""
    pid = PID(1e-3, 24.0)
    loop = pid_closed_loop(plant_ss(FLEX_ARM, MotorParams()), pid.kp, pid.ki, pid.kd,
                           pid.tau_d, None)
    unstable = [p for p in loop.poles() if p.real > 0]
    assert unstable and 15.0 < abs(unstable[0].imag) / (2 * math.pi) < 40.0
    tr = Plant(FLEX_ARM, config=SimConfig(duration_s=2.0)).run(pid, StepReference(0.0, 0.5,
                                                                                  0.2))
    m = tracking_metrics(tr.time_s, tr.reference_rad, tr.angle_rad, tr.voltage_v,
                         tr.current_a, current_limit_a=10.0)
    assert m["LimitCycle"] == 1.0 and 15.0 < m["LimitCycleFrequency"] < 40.0
    assert np.all(np.isfinite(tr.angle_rad)) and np.max(np.abs(tr.angle_rad)) < 1.0


# -- the plant ----------------------------------------------------------------------------
def test_a_flexible_arm_starts_at_rest_in_its_static_deflection():
    arm = ArmParams(**LINEAR).with_flexible_joint()
    plant = Plant(arm, IDEAL_GEAR, EXACT, SimConfig(duration_s=0.1, initial_angle_rad=0.6))
    obs = plant.reset()
    assert obs.angle_rad == pytest.approx(0.6, abs=1e-15) and obs.velocity_rad_s == 0.0
    deflection = plant.data.qpos[plant._flex_q[0]]
    sag = -arm.gravity_moment_nm() * math.sin(0.6) / arm.joint_stiffness_nm_per_rad
    assert deflection == pytest.approx(sag, rel=1e-12)
    # the link does not accelerate (the motor side does: nothing holds it, no current yet)
    mujoco.mj_forward(plant.model, plant.data)
    link_acc = plant.data.qacc[plant._dadr] + plant.data.qacc[plant._flex_v[0]]
    assert abs(link_acc) < 1e-9
    # and the coupled step's first prediction is the motor side's load, the spring's pull
    assert plant.motor.state[F_EXT, 0] == pytest.approx(arm.joint_stiffness_nm_per_rad
                                                         * deflection, rel=1e-12)


def test_rigid_arms_beside_flexible_and_delayed_ones():
    """With islands each arm has its own solve: a rigid arm beside a flexible one (and a
    sensor without delay beside a delayed one) takes the steps it takes beside a rigid one,
    to rounding: MuJoCo's solver ends its iterations on a test scaled by the model's dof
    count and mean inertia, which the flexible neighbour's extra hinge changes (measured: the
    first difference, 3e-18 rad, after 432 steps, at most 1e-14 relative in 1 s; rigid
    neighbours of other payloads give the same bits). In the
    default shared solve every arm, flexible or not, is its single run to the batched
    tolerance. (Rigid arms in rigid models give the bits they gave before the flexible joint
    existed: the same model, the same arithmetic.)"""
    cfg = SimConfig(duration_s=1.0, initial_angle_rad=0.2)
    refs = [RandomStepsReference(seed=s, min_hold_s=0.2, max_hold_s=0.4) for s in range(2)]
    sensors = [SensorParams(noise_std_rad=1e-4), SensorParams(delay_s=0.004)]
    runs = {}
    for second in ("rigid", "flex"):
        arms = [ArmParams(), FLEX_ARM if second == "flex" else ArmParams(payload_kg=0.9)]
        plant = Plant(arms, sensor=sensors, config=cfg, seeds=[0, 1], islands=True)
        runs[second] = plant.run(PID(1e-3, 24.0, n_arms=2), refs)
    np.testing.assert_allclose(runs["rigid"].arm(0).data, runs["flex"].arm(0).data,
                               rtol=1e-12, atol=1e-12)
    assert not np.allclose(runs["rigid"].angle_rad[:, 1], runs["flex"].angle_rad[:, 1])
    shared = Plant([ArmParams(), FLEX_ARM], sensor=sensors, config=cfg, seeds=[0, 1]).run(
        PID(1e-3, 24.0, n_arms=2), refs)
    for k, arm in enumerate((ArmParams(), FLEX_ARM)):
        alone = Plant(arm, sensor=sensors[k], config=cfg, seeds=[k]).run(PID(1e-3, 24.0),
                                                                         refs[k])
        np.testing.assert_allclose(shared.arm(k).data, alone.data, rtol=0, atol=1e-9)


class Recorder(Controller):
    """Open-loop volts (a sine), the readings kept: a Python controller."""

    name = "recorder"

    def reset(self) -> None:
        self.readings = []

    def compute(self, t_s, reference_rad, measured_rad):
        self.readings.append(measured_rad)
        return 6.0 * math.sin(7.0 * t_s)


@pytest.mark.parametrize("arm", [ArmParams(), FLEX_ARM], ids=["rigid", "flexible"])
@pytest.mark.parametrize("control_dt_s,delay_s", [(1e-3, 7e-3), (5e-3, 3e-3)])
def test_a_delay_shifts_the_readings_by_whole_steps(arm, control_dt_s, delay_s):
    """Noise-free exact encoder, open-loop volts (so the motion does not depend on the
    readings): the reading at step k is the angle at step k - d (the initial angle before
    the start), in the Python-controller mode and in the step API."""
    cfg = SimConfig(duration_s=0.3, control_dt_s=control_dt_s, initial_angle_rad=0.3)
    spc, d = cfg.steps_per_control, round(delay_s / cfg.physics_dt_s)
    rec = Recorder(control_dt_s, 24.0)
    tr = Plant(arm, sensor=SensorParams(counts_per_rev=0, delay_s=delay_s),
               config=cfg).run(rec, StepReference())
    plain = Plant(arm, sensor=EXACT, config=cfg).run(Recorder(control_dt_s, 24.0),
                                                     StepReference())
    assert np.array_equal(tr.angle_rad, plain.angle_rad)  # the delay changes readings only
    steps = np.arange(len(rec.readings)) * spc
    expect = tr.angle_rad[np.maximum(steps - d, 0)]
    assert np.array_equal(rec.readings, expect)
    assert rec.readings[0] == 0.3 and np.ptp(expect) > 0.05
    # the step API reads the same
    plant = Plant(arm, sensor=SensorParams(counts_per_rev=0, delay_s=delay_s), config=cfg)
    obs = plant.reset(reference=StepReference())
    seen = [obs.measured_rad]
    while len(seen) < len(rec.readings):
        obs = plant.step(6.0 * math.sin(7.0 * obs.time_s))
        seen.append(obs.measured_rad)
    assert np.array_equal(seen, rec.readings)


def test_a_compiled_law_reads_the_delayed_angle_as_its_python_twin():
    cfg = SimConfig(duration_s=1.0)
    refs = [RandomStepsReference(seed=s, min_hold_s=0.2, max_hold_s=0.4) for s in range(2)]
    sensors = [SensorParams(delay_s=0.002, noise_std_rad=1e-4), SensorParams(delay_s=0.009)]
    runs = []
    for python in (False, True):
        pid = PID(1e-3, 24.0, kd=1.0, n_arms=2)
        if python:
            pid.compute = pid.compute  # an instance attribute: called from Python
        plant = Plant([FLEX_ARM, ArmParams()], sensor=sensors, config=cfg, seeds=[0, 1])
        runs.append(plant.run(pid, refs))
    for c, col in runs[0].columns.items():
        assert np.array_equal(col, runs[1].columns[c]), c
    undelayed = Plant([FLEX_ARM, ArmParams()], config=cfg).run(PID(1e-3, 24.0, kd=1.0,
                                                                   n_arms=2), refs)
    assert not np.allclose(undelayed.angle_rad, runs[0].angle_rad)


# -- configs, Cases, shards and bad values ------------------------------------------------
def test_config_round_trip_and_files(tmp_path):
    cfg = ExperimentConfig(arm=FLEX_ARM, sensor=SensorParams(delay_s=0.005))
    again = ExperimentConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert again == cfg and again.arm.flexible and again.sensor.delay_s == 0.005
    assert json.loads(json.dumps(ExperimentConfig().to_dict()))["arm"][
        "joint_stiffness_nm_per_rad"] is None  # rigid: JSON null
    path = tmp_path / "flex.json"
    path.write_text(json.dumps({"arm": {"joint_stiffness_nm_per_rad": 454.0,
                                        "joint_damping_nm_s_per_rad": 0.5},
                                "sensor": {"delay_s": 0.002}}))
    loaded = ExperimentConfig.from_file(path)
    assert loaded.arm.joint_stiffness_nm_per_rad == 454.0 and loaded.sensor.delay_s == 0.002
    assert ArmParams(joint_stiffness_nm_per_rad=math.inf) == ArmParams()  # inf: rigid
    bad = {"arm": {"joint_stiffness_nm_per_rad": -1.0}, "sensor": {"delay_s": 0.0015}}
    for key, value in bad.items():
        path.write_text(json.dumps({key: value}))
        with pytest.raises(ConfigError) as err:
            ExperimentConfig.from_file(path)
        msg = str(err.value)
        assert "\n" not in msg and str(path.name) in msg and next(iter(value)) in msg, msg


@pytest.mark.parametrize("make,match", [
    (lambda: ArmParams(joint_stiffness_nm_per_rad=-5.0), "joint_stiffness_nm_per_rad"),
    (lambda: ArmParams(joint_stiffness_nm_per_rad=math.nan), "joint_stiffness_nm_per_rad"),
    (lambda: ArmParams(joint_stiffness_nm_per_rad="stiff"), "joint_stiffness_nm_per_rad"),
    (lambda: ArmParams(joint_damping_nm_s_per_rad=0.1), "needs a flexible joint"),
    (lambda: FLEX_ARM.__class__(joint_stiffness_nm_per_rad=100.0,
                                joint_damping_nm_s_per_rad=-1.0), "joint_damping"),
    (lambda: SensorParams(delay_s=-1e-3), "delay_s"),
    (lambda: SensorParams(delay_s=2.0), "delay_s"),
    (lambda: Plant(sensor=SensorParams(delay_s=2.5e-3)), "whole number of physics steps"),
    (lambda: Plant(ArmParams(joint_stiffness_nm_per_rad=454.0),
                   config=SimConfig(physics_dt_s=5e-3, control_dt_s=5e-3)), "physics_dt_s"),
    (lambda: ArmParams().locked_motor_frequency_hz(), "rigid"),
    (lambda: ArmParams().with_flexible_joint(-15.0), "frequency_hz"),
])
def test_bad_values_give_one_line_errors(make, match):
    with pytest.raises(ParamError, match=match) as err:
        make()
    assert "\n" not in str(err.value)


def test_a_custom_mjcf_may_not_name_a_joint_flex(tmp_path):
    for f in ("arm.xml", "scene.xml"):
        shutil.copy(MODEL_DIR / f, tmp_path / f)
    arm = tmp_path / "arm.xml"
    arm.write_text(arm.read_text().replace('<joint class="gearmotor" name="shoulder"/>',
                                           '<joint class="gearmotor" name="shoulder"/>\n'
                                           '        <joint name="flex" axis="0 1 0"/>'))
    with pytest.raises(ModelError, match="'flex'"):
        load_spec(tmp_path / "scene.xml")


def test_cases_and_shards_mix_plants():
    """A Cases of rigid, flexible and delayed arms, with a payload change and a torque on the
    links, runs as their single plants, on one batched plant and in shards."""
    cfg = SimConfig(duration_s=0.8)
    triples = [(ArmParams(), MotorParams(), SensorParams()),
               (FLEX_ARM, MotorParams(), SensorParams()),
               (ArmParams(payload_kg=1.0), MotorParams(), SensorParams(delay_s=0.003)),
               (FLEX_ARM, MotorParams(), SensorParams(delay_s=0.01))]
    refs = [StepReference(0.0, 0.4 + 0.1 * k, 0.1) for k in range(4)]
    kgs = np.array([0.2, 1.0, 0.0, 1.5])
    faults = Faults((TorqueImpulse(0.5, 0.05, 2.0),))
    cases = cases_of(triples, refs, cfg, payload_events=[(0.4, kgs)], faults=faults)
    batch = cases.run(cases.plant(), PID(1e-3, 24.0, kd=1.0, n_arms=4))
    shards = ShardedPlant(cases.arms, cases.motors, cases.sensors, cfg, shard_arms=2,
                          threads=2).run(lambda sl: PID(1e-3, 24.0, kd=1.0, n_arms=2),
                                         cases.references, [(0.4, kgs)], faults)
    for k, (arm, motor, sensor) in enumerate(triples):
        alone = Plant(arm, motor, sensor, cfg).run(PID(1e-3, 24.0, kd=1.0), refs[k],
                                                   [(0.4, float(kgs[k]))], faults)
        np.testing.assert_allclose(batch.arm(k).data, alone.data, rtol=0, atol=1e-9)
        np.testing.assert_allclose(shards.arm(k).data, alone.data, rtol=0, atol=1e-9)


@pytest.mark.slow
def test_run_arm_takes_a_flexible_delayed_config(tmp_path, armsim_run):
    """run_arm.py --config (in process) with the new fields runs; a bad delay exits 2 with
    one line naming the file."""
    good = tmp_path / "flex.json"
    good.write_text(json.dumps({"arm": FLEX_ARM.to_dict(), "sensor": {"delay_s": 0.002},
                                "sim": {"duration_s": 1.0}}))
    code, _, err = armsim_run("run_arm.py", "--config", good, "--no-video", "--out",
                              tmp_path / "out")
    assert code == 0, err
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert json.dumps(FLEX_ARM.joint_stiffness_nm_per_rad) in json.dumps(manifest)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"sensor": {"delay_s": 0.0005}, "sim": {"physics_dt_s": 1e-3}}))
    code, _, err = armsim_run("run_arm.py", "--config", bad, "--no-video", "--out",
                              tmp_path / "bad")
    assert code == 2 and "bad.json" in err and "delay_s" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "bad").exists()
