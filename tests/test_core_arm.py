"""The arm in MuJoCo against closed forms, and the payload that changes mid-run."""

import math
import re

import mujoco
import numpy as np
import pytest

from armsim.model import DEFAULT_XML, MODEL_DIR
from armsim.params import GRAVITY_M_S2, ArmParams, MotorParams, SensorParams, SimConfig
from armsim.plant import Plant
from armsim.references import StepReference
from controllers import PID

FRICTIONLESS = ArmParams(viscous_damping_nm_s_per_rad=0.0, coulomb_friction_nm=0.0)


@pytest.mark.parametrize("payload", [0.0, 0.5, 2.0])
def test_small_angle_period(payload):
    arm = ArmParams(payload_kg=payload, viscous_damping_nm_s_per_rad=0.0,
                    coulomb_friction_nm=0.0)
    sim = Plant(arm, config=SimConfig(physics_dt_s=1e-4))
    m, d = sim.model, sim.data
    sim.reset(angle_rad=0.02)
    assert d.qpos[0] == 0.02
    n = int(6.0 / 1e-4)
    th = np.empty(n)
    for k in range(n):
        th[k] = d.qpos[0]
        mujoco.mj_step(m, d)
    t = np.arange(n) * 1e-4
    # upward zero crossings, linearly interpolated
    k = np.nonzero((th[:-1] < 0) & (th[1:] >= 0))[0]
    tc = t[k] - th[k] * 1e-4 / (th[k + 1] - th[k])
    period = np.mean(np.diff(tc))
    expected = 2 * math.pi * math.sqrt(sim.total_inertia_kg_m2 / arm.gravity_moment_nm())
    # finite amplitude adds theta0^2/16 = 2.5e-5; Euler at 0.1 ms adds less than 1e-4
    assert period == pytest.approx(expected, rel=2e-4)


@pytest.mark.parametrize("payload", [0.0, 0.5, 1.0, 2.0])
def test_holding_torque_is_m_g_lc(payload):
    sim = Plant(FRICTIONLESS)
    sim.set_payload(payload)
    m, d = sim.model, sim.data
    d.qpos[0] = math.pi / 2
    d.qvel[0] = 0.0
    d.qacc[0] = 0.0
    mujoco.mj_inverse(m, d)
    l_, ml = FRICTIONLESS.link_length_m, FRICTIONLESS.link_mass_kg
    expected = GRAVITY_M_S2 * (ml * l_ / 2 + payload * l_)
    assert d.qfrc_inverse[0] == pytest.approx(expected, rel=1e-12)


def test_payload_change_refreshes_derived_constants():
    sim = Plant(FRICTIONLESS)
    sim.set_payload(1.7)
    pid = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, "payload")
    assert sim.model.body_mass[pid] == 1.7
    assert sim.model.body_subtreemass[1] == pytest.approx(FRICTIONLESS.link_mass_kg + 1.7)
    fresh = Plant(ArmParams(payload_kg=1.7, viscous_damping_nm_s_per_rad=0.0,
                             coulomb_friction_nm=0.0))
    np.testing.assert_allclose(sim.model.actuator_acc0, fresh.model.actuator_acc0, rtol=1e-12)
    np.testing.assert_allclose(sim.model.dof_invweight0, fresh.model.dof_invweight0, rtol=1e-12)


def test_payload_change_takes_effect_mid_run():
    """Holding the arm horizontal, the steady current lies in the gearbox's static band before
    and after the payload is picked up (frictionless joint, so the band is the gear's alone).

    A stuck gear holds the load G = m g l_c with any motor current i in
    eta G / (N Kt) <= i <= G / (eta N Kt) (``armsim.motor``): where in the band the PID's
    integrator leaves it depends on how the arm came to rest (stuck a few mrad off the
    reference, the integrator ramps the current slowly through the band until the arm breaks
    away), so the band, the held angle and a current without jumps (no chatter) are what the
    physics fixes.
    """
    cfg = SimConfig(duration_s=12.0, initial_angle_rad=math.pi / 2)
    sim = Plant(FRICTIONLESS, sensor=SensorParams(counts_per_rev=0), config=cfg)
    traj = sim.run(PID(1e-3, 24.0), StepReference(math.pi / 2, math.pi / 2, 0.0),
                   payload_events=[(6.0, 1.5)])
    assert traj.angle_rad[0] == math.pi / 2  # starts where it is held
    motor = MotorParams()
    k, eta = motor.ideal_joint_torque_per_amp_nm_per_a, motor.gear_efficiency
    for kg, window in ((0.5, (traj.time_s > 5.0) & (traj.time_s < 6.0)),
                       (1.5, traj.time_s > 11.0)):
        g = FRICTIONLESS.gravity_moment_nm(kg)
        current = traj.current_a[window]
        assert eta * g / k <= current.min() and current.max() <= g / (eta * k), kg
        assert np.abs(np.diff(current)).max() < 1e-3 * g / k  # no chatter
        assert np.all(np.abs(traj.angle_rad[window] - math.pi / 2) < 0.01)
    assert np.all(traj.payload_kg[traj.time_s >= 6.0] == 1.5)
    assert np.all(traj.payload_kg[traj.time_s < 6.0] == 0.5)
    assert sim.payload_kg == 0.5  # restored after the run


def test_mjcf_numbers_agree_with_parameter_defaults():
    """One source per number: the MJCF's nominal values are the dataclass defaults. The built
    model's joint damping is 0 by design: the bearing's b is part of the coupled motor step
    (``armsim.motor``), and the XML's damping attribute carries its nominal value."""
    raw = mujoco.MjModel.from_xml_path(str(DEFAULT_XML))
    built = Plant().model
    for name in ("body_mass", "body_ipos", "body_inertia", "dof_armature",
                 "dof_frictionloss", "geom_size", "body_pos"):
        np.testing.assert_allclose(getattr(raw, name), getattr(built, name), rtol=1e-6,
                                   err_msg=name)
    assert raw.dof_damping[0] == pytest.approx(ArmParams().viscous_damping_nm_s_per_rad)
    assert built.dof_damping[0] == 0.0


def test_readme_table_matches_code():
    text = (MODEL_DIR / "README.md").read_text()
    params = {**MotorParams().to_dict(), **ArmParams().to_dict()}
    for name, value in params.items():
        if value is None:  # a feature off by default (the flexible joint's stiffness)
            assert re.search(rf"`{name}`\s*\|\s*none\b", text), name
            continue
        if isinstance(value, str):  # a choice (the drive)
            assert re.search(rf"`{name}`\s*\|\s*{value}\s*\|", text), name
            continue
        match = re.search(rf"`{name}`\s*\|\s*([-0-9.e]+)", text)
        assert match, f"arm_models/README.md does not list {name}"
        assert float(match.group(1)) == pytest.approx(value), name


def test_model_has_no_warnings_after_stepping():
    sim = Plant()
    for _ in range(2000):
        sim.data.ctrl[0] = 1.0
        mujoco.mj_step(sim.model, sim.data)
    assert all(w.number == 0 for w in sim.data.warning)


def test_hinge_axis_is_horizontal():
    m = mujoco.MjModel.from_xml_path(str(DEFAULT_XML))
    axis = m.jnt_axis[0]
    assert abs(axis @ np.array([0, 0, 1.0])) < 1e-12
    assert abs(np.linalg.norm(axis) - 1.0) < 1e-12
