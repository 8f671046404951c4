"""The drives and friction models a real actuator has (``armsim.motor``, ``armsim.params``):
a current-commanded drive and a disabled one (coast) against an independent ODE, the Stribeck
static level against the analytic stick/slip threshold, energy (friction never adds any), the
encoder offset, the offset torque, and a batch against single runs."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from armsim.params import ArmParams, MotorParams, ParamError, SensorParams, SimConfig
from armsim.plant import Plant
from controllers.voltage import OpenLoopVoltage

IDEAL = MotorParams(gear_efficiency=1.0)  # no gear loss: the ODE below is the whole plant
FREE_ARM = ArmParams(coulomb_friction_nm=0.0)
EXACT = SensorParams(counts_per_rev=0)


class _Cols:
    def __init__(self, time_s, columns):
        self.time_s, self.columns = time_s, columns


def _run(arm, motor, command, duration_s=2.0, angle=0.0, enabled=None, n=1):
    cfg = SimConfig(duration_s=duration_s, initial_angle_rad=angle)
    plant = Plant(arm, motor, EXACT, cfg, n_arms=n)
    steps = cfg.n_steps
    on = None if enabled is None else np.broadcast_to(enabled, (steps,))
    law = OpenLoopVoltage(cfg.control_dt_s, 1e9, profile=[[0.0, command]])
    traj = plant.run(law, np.zeros(steps), drive_enabled=on)
    return plant, _Cols(traj.time_s, {k: v[:, 0] for k, v in traj.columns.items()})


def _pendulum(plant, arm, torque_nm, damping, angle, t):
    """J th'' = tau - G sin(th) - b th', solved by scipy to 1e-10."""
    j, g = plant.total_inertia_kg_m2, arm.gravity_moment_nm()
    sol = solve_ivp(lambda _, x: [x[1], (torque_nm - g * math.sin(x[0]) - damping * x[1]) / j],
                    (0, t[-1]), [angle, 0.0], t_eval=t, rtol=1e-10, atol=1e-12)
    return sol.y[0]


def test_current_drive_is_a_torque_source_with_no_back_emf():
    """A 1 A command on an ideal gear: the arm swings as the pendulum J th'' = N Kt i -
    G sin th - b th' (no electrical damping), the current is the command, and the voltage
    recorded is the one the drive applied, R i + Ke N w."""
    motor = replace(IDEAL, drive="current")
    plant, traj = _run(FREE_ARM, motor, 1.0)
    t, c = traj.time_s, traj.columns
    ode = _pendulum(plant, FREE_ARM, motor.ideal_joint_torque_per_amp_nm_per_a * 1.0,
                    FREE_ARM.viscous_damping_nm_s_per_rad, 0.0, t)
    assert np.max(np.abs(c["angle_rad"] - ode)) < 3e-3 * np.max(np.abs(ode))
    assert np.all(c["current_a"][1:] == 1.0)
    emf = motor.back_emf_constant_v_s_per_rad * motor.gear_ratio
    v = motor.resistance_ohm * 1.0 + emf * c["velocity_rad_s"]  # at the step's end speed
    assert np.max(np.abs(c["voltage_v"][:-1] - v[1:])) < 1e-9


def test_current_drive_clips_at_the_limit():
    motor = replace(IDEAL, drive="current", current_limit_a=2.0)
    _, traj = _run(FREE_ARM, motor, 50.0, duration_s=0.2)
    assert np.max(traj.columns["current_a"]) == 2.0


def test_disabled_drive_coasts_as_a_free_pendulum():
    """Drive off from 0.6 rad: no current, no back-EMF braking; the arm is the free pendulum
    with the bearing's damping only. The same arm with the drive on at 0 V is braked by the
    motor's electrical damping (about 4 N*m*s/rad) and barely swings."""
    plant, traj = _run(FREE_ARM, IDEAL, 0.0, angle=0.6, enabled=False)
    t, c = traj.time_s, traj.columns
    ode = _pendulum(plant, FREE_ARM, 0.0, FREE_ARM.viscous_damping_nm_s_per_rad, 0.6, t)
    assert np.max(np.abs(c["angle_rad"] - ode)) < 5e-3
    assert np.all(c["current_a"] == 0.0) and np.all(c["voltage_v"] == 0.0)
    _, braked = _run(FREE_ARM, IDEAL, 0.0, angle=0.6)
    assert np.min(braked.columns["angle_rad"]) > 0.0 > np.min(c["angle_rad"]) + 0.5


def test_drive_switched_off_mid_run_drops_the_current():
    cfg_steps = 1000
    on = np.arange(cfg_steps) < 500
    _, traj = _run(FREE_ARM, IDEAL, 6.0, duration_s=1.0, enabled=on)
    i = traj.columns["current_a"]
    assert abs(i[499]) > 0.5 and np.all(i[501:] == 0.0)


@pytest.mark.parametrize("factor, sticks", [(0.95, True), (1.05, False)])
def test_stribeck_static_level_is_the_break_away_torque(factor, sticks):
    """Stick/slip, analytic: from rest a torque below Fc + Fs leaves the joint stuck (the
    friction row's 1e-4 softness lets it creep under a micro-radian, without chatter: the
    speed never changes sign), one above it breaks away."""
    arm = replace(FREE_ARM, coulomb_friction_nm=0.2, static_friction_nm=0.3,
                  stribeck_speed_rad_s=0.05)
    motor = replace(IDEAL, drive="current")
    torque = factor * 0.5
    _, traj = _run(arm, motor, torque / motor.ideal_joint_torque_per_amp_nm_per_a,
                   duration_s=0.5)
    moved = np.max(np.abs(traj.columns["angle_rad"]))
    if sticks:
        assert moved < 1e-6
        assert np.all(traj.columns["velocity_rad_s"] >= 0.0)
    else:
        assert moved > 1e-3


def test_static_gear_loss_raises_the_break_away_torque_with_the_load():
    """The gear's static loss c_s K |i| adds to the band at rest in proportion to the
    transmitted torque: 0.3 N*m breaks away from F0 = 0.2 N*m with c_s = 0 and sticks with
    c_s = 0.5 (band 0.2 + 0.5 x 0.3 = 0.35 N*m)."""
    arm = replace(FREE_ARM, coulomb_friction_nm=0.2, stribeck_speed_rad_s=0.05)
    i = 0.3 / IDEAL.ideal_joint_torque_per_amp_nm_per_a
    moved = []
    for loss in (0.0, 0.5):
        motor = replace(IDEAL, drive="current", gear_static_loss=loss)
        _, traj = _run(arm, motor, i, duration_s=0.5)
        moved.append(np.max(np.abs(traj.columns["angle_rad"])))
    assert moved[0] > 1e-3 and moved[1] < 1e-6


@pytest.mark.parametrize(("asym", "load"), [(0.0, "current"), (0.6, "current"),
                                           (0.0, "transmitted")])
def test_friction_never_adds_energy(asym, load):
    """Coasting from 1.2 rad with Stribeck, asymmetric Coulomb and viscous friction (and the
    gear's loss on the torque it transmits): the mechanical energy (kinetic + gravity) never
    rises by more than the step's rounding."""
    arm = replace(ArmParams(), coulomb_friction_nm=0.05, static_friction_nm=0.08,
                  stribeck_speed_rad_s=0.2, friction_asymmetry=asym)
    plant, traj = _run(arm, MotorParams(gear_load=load), 0.0, duration_s=4.0, angle=1.2,
                       enabled=False)
    th, w = traj.columns["angle_rad"], traj.columns["velocity_rad_s"]
    energy = 0.5 * plant.total_inertia_kg_m2 * w**2 + arm.gravity_moment_nm() * (1 - np.cos(th))
    assert np.max(np.diff(energy)) < 1e-6 * energy[0]
    assert energy[-1] < 0.5 * energy[0]


def test_asymmetry_makes_the_friction_depend_on_the_direction():
    """Constant torques +-tau above the static level: the positive run, against the stronger
    Coulomb level F0 (1 + a), gains less speed than the negative one."""
    arm = replace(FREE_ARM, coulomb_friction_nm=0.3, friction_asymmetry=0.5)
    motor = replace(IDEAL, drive="current")
    i = 0.6 / motor.ideal_joint_torque_per_amp_nm_per_a
    ends = [abs(_run(arm, motor, s * i, duration_s=0.1)[1].columns["velocity_rad_s"][-1])
            for s in (1, -1)]
    assert ends[0] < 0.8 * ends[1]


def test_encoder_offset_and_offset_torque():
    """The encoder reads the angle + offset_rad; a constant offset torque holds the free,
    undriven pendulum at asin(tau / G)."""
    arm = replace(FREE_ARM, offset_torque_nm=0.5, viscous_damping_nm_s_per_rad=1.0)
    plant = Plant(arm, IDEAL, SensorParams(counts_per_rev=0, offset_rad=0.03),
                  SimConfig(duration_s=20.0))
    steps = plant.config.n_steps
    obs = plant.reset(drive_enabled=np.zeros(steps, dtype=bool))
    assert obs.measured_rad == pytest.approx(0.03, abs=1e-15)
    for _ in range(steps - 1):
        obs = plant.step(0.0)
    assert obs.angle_rad == pytest.approx(math.asin(0.5 / arm.gravity_moment_nm()), abs=1e-4)
    assert obs.measured_rad - obs.angle_rad == pytest.approx(0.03, abs=1e-12)


def test_a_batch_of_mixed_drives_matches_single_runs():
    """Arms with a voltage drive, a current drive and Stribeck friction, and a gear loss on
    the transmitted torque, in one plant: each matches its own single-arm run."""
    arms = [FREE_ARM, replace(FREE_ARM, static_friction_nm=0.1, stribeck_speed_rad_s=0.1),
            FREE_ARM]
    motors = [MotorParams(), replace(MotorParams(), drive="current"),
              MotorParams(gear_load="transmitted", gear_static_loss=0.3)]
    cfg = SimConfig(duration_s=1.0)
    law = OpenLoopVoltage(cfg.control_dt_s, 1e9, profile=[[0.0, 1.0], [0.5, -2.0]])
    batch = Plant(arms, motors, EXACT, cfg).run(law, np.zeros(cfg.n_steps))
    for k in range(3):
        one = Plant(arms[k], motors[k], EXACT, cfg).run(
            OpenLoopVoltage(cfg.control_dt_s, 1e9, profile=[[0.0, 1.0], [0.5, -2.0]]),
            np.zeros(cfg.n_steps))
        np.testing.assert_allclose(batch.columns["angle_rad"][:, k], one.columns["angle_rad"][:, 0],
                                   atol=1e-9)


def test_bad_drive_and_friction_values_are_refused():
    with pytest.raises(ParamError, match="drive must be one of voltage, current"):
        MotorParams(drive="torque")
    with pytest.raises(ParamError, match="stribeck_speed_rad_s"):
        ArmParams(stribeck_speed_rad_s=0.0)
    with pytest.raises(ParamError, match="friction_asymmetry"):
        ArmParams(friction_asymmetry=1.5)


def test_transmitted_gear_load_makes_the_rotor_heavier_through_a_lossy_gear():
    """``gear_load = "transmitted"``, drive off, from rest at 0.5 rad, no other friction: the
    gear passes only the rotor's inertial torque, so the link spinning the rotor up sees it as
    J_r / eta and the rotor driving the link back as eta J_r (the textbook reflected inertia
    of a lossy gear). The speed at the bottom and the angle reached beyond are those of energy
    with those inertias; with ``gear_load = "current"`` (no current: no gear loss) the free
    pendulum's."""
    arm = ArmParams(link_length_m=0.1, link_mass_kg=0.001, payload_kg=0.49,
                    payload_radius_m=0.001, viscous_damping_nm_s_per_rad=0.0,
                    coulomb_friction_nm=0.0)
    motor = MotorParams(resistance_ohm=2.8, torque_constant_nm_per_a=1.06e-3,
                        back_emf_constant_v_s_per_rad=1.06e-3, rotor_inertia_kg_m2=2.3e-8,
                        gear_ratio=288.35, gear_efficiency=0.6, supply_voltage_v=7.4,
                        current_limit_a=2.0)
    mgl, th0 = arm.gravity_moment_nm(), 0.5
    j_l, j_r, eta = arm.link_inertia_about_joint_kg_m2(), motor.reflected_inertia_kg_m2, 0.6
    for load, j_up, j_down in (("current", j_l + j_r, j_l + j_r),
                               ("transmitted", j_l + j_r / eta, j_l + eta * j_r)):
        _, traj = _run(arm, replace(motor, gear_load=load), 0.0, duration_s=0.6,
                           angle=th0, enabled=False)
        th, w = traj.columns["angle_rad"], traj.columns["velocity_rad_s"]
        first = np.argmax(np.diff(np.sign(w[1:])) != 0) + 1  # the first turning point
        w_bottom = math.sqrt(2 * mgl * (1 - math.cos(th0)) / j_up)
        assert np.max(np.abs(w[:first])) == pytest.approx(w_bottom, rel=2e-3), load
        th1 = math.acos(1 - j_down / j_up * (1 - math.cos(th0)))
        assert -th[first] == pytest.approx(th1, rel=5e-3), load
    with pytest.raises(ParamError, match="gear_load must be one of current, transmitted"):
        MotorParams(gear_load="torque")
