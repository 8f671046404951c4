"""Backlash: a gear free play between motor and link (``ArmParams.backlash_rad``), checked
against closed forms (static deflection, coasting through the play), an independent ODE of
the flank contact, and energy; single and batched; the rigid arm unchanged."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from armsim.model import FLEX, JOINT, build_model
from armsim.params import ArmParams, MotorParams, ParamError, SensorParams, SimConfig
from armsim.plant import Plant
from armsim.references import StepReference
from controllers import registry

MOTOR = MotorParams()


def _bare(arm: ArmParams, dt: float):
    """The model with gravity and friction off: only the free play and its flanks act."""
    m = build_model([arm], [MOTOR], dt)
    m.opt.gravity[:] = 0.0
    m.dof_frictionloss[:] = 0.0
    d = mujoco.MjData(m)
    dof = {n: int(m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)])
           for n in (JOINT, FLEX)}
    return m, d, dof[JOINT], dof[FLEX]


def _reduced_inertia(arm: ArmParams) -> float:
    return 1.0 / (1.0 / arm.link_inertia_about_joint_kg_m2() + 1.0 / MOTOR.reflected_inertia_kg_m2)


def test_rigid_arm_builds_the_same_model():
    """backlash_rad 0 (the default) adds no hinge: the rigid model, byte for byte."""
    rigid = build_model([ArmParams()], [MOTOR], 1e-3)
    explicit = build_model([ArmParams(backlash_rad=0.0, backlash_stiffness_nm_per_rad=5.0)],
                           [MOTOR], 1e-3)
    assert rigid.nq == rigid.nv == 1 and mujoco.mj_name2id(rigid, mujoco.mjtObj.mjOBJ_JOINT,
                                                           FLEX) == -1
    for name in ("dof_armature", "dof_frictionloss", "jnt_range", "body_mass", "body_inertia",
                 "jnt_solref", "jnt_solimp", "opt.disableflags"):
        a, b = (np.asarray(eval(f"m.{name}", {"m": m})) for m in (rigid, explicit))  # noqa: S307
        np.testing.assert_array_equal(a, b, err_msg=name)


def test_static_deflection_is_half_the_play_plus_the_flank_spring():
    arm = ArmParams(backlash_rad=2e-3)
    m, d, _, f = _bare(arm, 1e-4)
    for tau in (0.5, -2.0):
        mujoco.mj_resetData(m, d)
        d.qfrc_applied[f] = tau  # a torque between gear output and link
        for _ in range(40000):
            mujoco.mj_step(m, d)
            d.qvel[:] *= 0.999  # settle
        want = arm.static_deflection_rad(tau)
        assert want == pytest.approx(math.copysign(1e-3 + abs(tau) / 2000.0, tau))
        assert d.qpos[f] == pytest.approx(want, rel=1e-6)


@pytest.mark.parametrize("damping", [0.0, 1.0])
def test_coasting_through_the_play_then_the_flank(damping):
    """The link coasts at v0 through the play with the motor at rest (no torque passes), meets
    the flank at t = (w/2)/v0 and bounces off the spring-damper: contact time and exit speed
    as the ODE mu r'' = -max(K r + C r', 0) gives them; kinetic energy never grows."""
    w, v0, h = 2e-3, 0.2, 1e-5
    arm = ArmParams(backlash_rad=w, backlash_damping_nm_s_per_rad=damping)
    m, d, s, f = _bare(arm, h)
    d.qvel[f] = v0  # the link moves, the motor side is at rest
    mass = np.zeros((m.nv, m.nv))

    def energy() -> float:
        mujoco.mj_fullM(m, d, mass)
        return 0.5 * float(d.qvel @ mass @ d.qvel)

    mujoco.mj_forward(m, d)
    e0, t_hit = energy(), None
    t_meet = 0.5 * w / v0
    mu, k_c = _reduced_inertia(arm), arm.backlash_stiffness_nm_per_rad
    steps = int(round((t_meet + 3 * math.pi * math.sqrt(mu / k_c)) / h))
    record = []
    for k in range(steps):
        mujoco.mj_step(m, d)
        t = (k + 1) * h
        if t < t_meet - h:  # inside the play: nothing moves the motor, the link keeps v0
            assert abs(d.qvel[s]) < 1e-15 and d.qvel[f] == pytest.approx(v0, rel=1e-12)
        if t_hit is None and d.qpos[f] > 0.5 * w:
            t_hit = t
        record.append((t, d.qpos[f], d.qvel[f], energy()))
    assert t_hit == pytest.approx(t_meet, abs=2 * h)
    rec = np.array(record)
    assert np.all(rec[:, 3] <= e0 * (1 + 1e-3))  # the flank never adds energy
    # the contact as an independent ODE in the relative coordinate r = q_flex - w/2

    def rhs(_, x):
        return [x[1], -max(k_c * x[0] + damping * x[1], 0.0) / mu]

    def leave(_, x):
        return x[0] + 1e-12 if x[1] < 0 else 1.0

    leave.terminal, leave.direction = True, -1
    sol = solve_ivp(rhs, (0, 1.0), [0.0, v0], events=leave, rtol=1e-10, atol=1e-14,
                    max_step=1e-5)
    t_contact, v_exit = sol.t_events[0][0], sol.y_events[0][0][1]
    if damping == 0:
        assert t_contact == pytest.approx(math.pi * math.sqrt(mu / k_c), rel=1e-3)
        assert v_exit == pytest.approx(-v0, rel=1e-3)
    first = int(np.argmax(rec[:, 1] > 0.5 * w))
    last = first + int(np.argmax(rec[first:, 1] <= 0.5 * w))  # the first sample off the flank
    sim_contact = rec[last, 0] - rec[first, 0]
    assert sim_contact == pytest.approx(t_contact, rel=0.02)
    after = rec[last + 1]
    assert after[2] == pytest.approx(v_exit, rel=0.02)  # the relative speed after the bounce
    assert after[3] <= e0 * (1 + 1e-3) and (damping == 0 or after[3] < 0.9 * e0)


def test_single_and_batched_agree():
    arms = [ArmParams(), ArmParams(backlash_rad=2e-3), ArmParams(backlash_rad=0.5e-3)]
    cfg = SimConfig(duration_s=2.0, initial_angle_rad=0.0)
    ref = StepReference(0.0, -0.3, 0.5)  # gravity's torque reverses: the play is crossed
    batch = Plant(arms, MOTOR, SensorParams(), cfg).run(
        registry.make_controller("pid2dof", 1e-3, 24.0, 3, {}), ref)
    for k, arm in enumerate(arms):
        one = Plant(arm, MOTOR, SensorParams(), cfg).run(
            registry.make_controller("pid2dof", 1e-3, 24.0, 1, {}), ref)
        np.testing.assert_allclose(batch.columns["angle_rad"][:, k],
                                   one.columns["angle_rad"][:, 0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(batch.columns["current_a"][:, k],
                                   one.columns["current_a"][:, 0], rtol=0, atol=1e-6)


def test_the_play_changes_the_run_and_starts_at_rest_on_a_flank():
    """Starting at 0.5 rad, gravity rests the link on a flank (the plant's static deflection):
    the link starts at the angle asked and, held on that flank, moves as the rigid arm does
    until the move through 0 reverses the load and the play opens."""
    cfg = SimConfig(duration_s=3.0, initial_angle_rad=0.5)
    ref = StepReference(0.5, -0.3, 0.5)
    gains = registry.choice("pid2dof-ff-tuned").options  # kd 0.5: no ringing on the flanks
    runs = {}
    for w in (0.0, 2e-3):
        plant = Plant(ArmParams(backlash_rad=w), MOTOR, SensorParams(), cfg)
        tr = plant.run(registry.make_controller("pid2dof", 1e-3, 24.0, 1, gains), ref)
        y = tr.columns["angle_rad"][:, 0]
        assert abs(y[0] - 0.5) < 1e-9
        runs[w] = y
    diff = np.abs(runs[2e-3] - runs[0.0])
    assert np.max(diff[:500]) < 0.5e-3  # within the flank's compliance, |tau| / K = 0.6 mrad
    assert np.max(diff) > 1e-3


@pytest.mark.parametrize("fields, says", [
    ({"backlash_rad": -1e-3}, "backlash_rad"),
    ({"backlash_rad": 1.0}, "backlash_rad"),
    ({"backlash_rad": 1e-3, "backlash_stiffness_nm_per_rad": 0.0}, "backlash_stiffness"),
    ({"backlash_rad": 1e-3, "joint_stiffness_nm_per_rad": 400.0}, "one second hinge"),
])
def test_bad_backlash_is_refused(fields, says):
    with pytest.raises(ParamError, match=says):
        ArmParams(**fields)


def test_a_flank_too_stiff_for_the_step_is_refused():
    arm = ArmParams(backlash_rad=1e-3, backlash_stiffness_nm_per_rad=1e5)
    with pytest.raises(ParamError, match="backlash contact"):
        Plant(arm, MOTOR, SensorParams(), SimConfig(duration_s=1.0))


def test_the_flanks_keep_their_stiffness_when_the_payload_changes():
    """mj_setConst after a payload change moves the hinge's dof_invweight0, which MuJoCo's
    soft limit scales by: the plant rescales the flanks, so the static deflection stays
    w/2 + tau/K at any payload."""
    arm = ArmParams(backlash_rad=2e-3)
    plant = Plant(arm, MOTOR, SensorParams(), SimConfig(duration_s=1.0, physics_dt_s=1e-4,
                                                        control_dt_s=1e-4))
    m = plant.model
    f = int(m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, FLEX)])
    for payload in (0.0, 1.5):
        plant.set_payload(payload)
        d = mujoco.MjData(m)
        m.opt.gravity[:] = 0.0
        d.qfrc_applied[f] = 1.0
        for _ in range(40000):
            mujoco.mj_step(m, d)
            d.qvel[:] *= 0.999
        assert d.qpos[f] == pytest.approx(1e-3 + 1.0 / 2000.0, rel=1e-5), payload
