"""The DC motor's circuit alone, at a held speed, against closed forms (tier 1: physics).

``DCMotor`` is the circuit's exact zero-order-hold step with the joint speed held over the step
(``armsim.motor.held_speed_step``, which the plant's coupled step also uses where the drive
clamps); its torque is the ideal gear's N Kt mean(i): the gear's loss is the plant's friction
row (``tests/test_physics.py`` tests the gear and the coupled step).
"""

import math

import pytest

from armsim.motor import DCMotor
from armsim.params import MotorParams, ParamError

P = MotorParams(current_limit_a=1e6)  # no drive limit: the bare motor
TAU = P.electrical_time_constant_s


def test_stall_current_is_v_over_r():
    m = DCMotor(P, 1e-4)
    for _ in range(2000):
        m.step(12.0, 0.0)
    assert m.current_a == pytest.approx(12.0 / P.resistance_ohm, rel=1e-12)


@pytest.mark.parametrize("dt", [TAU / 10, TAU, 100 * TAU])
def test_current_step_response_is_exact(dt):
    """i(t) = V/R (1 - exp(-t R/L)) at every step end, for steps short and 100x longer than L/R."""
    m = DCMotor(P, dt)
    v = 5.0
    for k in range(1, 30):
        m.step(v, 0.0)
        expected = v / P.resistance_ohm * (1 - math.exp(-k * dt / TAU))
        assert m.current_a == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_mean_current_torque_gives_the_exact_impulse():
    """Torque over a step 100x longer than L/R is N*Kt (the ideal gear) times the analytic
    mean current."""
    dt = 100 * TAU
    m = DCMotor(P, dt)
    v = 3.0
    torque = m.step(v, 0.0)
    i_ss = v / P.resistance_ohm
    mean = i_ss * (1 - TAU / dt * (1 - math.exp(-dt / TAU)))  # (1/h) * integral of i(t)
    assert torque == pytest.approx(P.ideal_joint_torque_per_amp_nm_per_a * mean, rel=1e-12)


def test_explicit_euler_would_diverge_but_zoh_does_not():
    """At a step 100x L/R, explicit Euler on L di/dt = v - R i - Ke N w multiplies the error
    by (1 - h R/L) = -99 per step; the exact ZOH update settles on the steady current."""
    dt = 100 * TAU
    m = DCMotor(P, dt)
    ke_n = P.back_emf_constant_v_s_per_rad * P.gear_ratio
    steady = (24.0 - ke_n * 1.0) / P.resistance_ohm
    euler = 0.0
    for _ in range(20):
        m.step(24.0, 1.0)
        euler += dt / P.inductance_h * (24.0 - P.resistance_ohm * euler - ke_n * 1.0)
    assert m.current_a == pytest.approx(steady, rel=1e-12)
    assert abs(euler - steady) > 1e30 * steady


def test_no_load_speed():
    """A rotor-only load spins up to V/(Ke*N) at the joint."""
    dt = 1e-4
    m = DCMotor(P, dt)
    inertia = P.reflected_inertia_kg_m2
    w = 0.0
    for _ in range(40000):  # 4 s, about 70 mechanical time constants
        w += m.step(12.0, w) / inertia * dt
    assert w == pytest.approx(12.0 / (P.back_emf_constant_v_s_per_rad * P.gear_ratio), rel=1e-6)


def test_voltage_saturates_and_current_limit_holds():
    p = MotorParams(current_limit_a=5.0)
    m = DCMotor(p, 1e-3)
    for _ in range(10):
        m.step(100.0, 0.0)
        assert abs(m.current_a) <= 5.0 + 1e-12
        assert abs(m.voltage_v) <= p.supply_voltage_v
        assert abs(m.torque_nm) <= p.ideal_joint_torque_per_amp_nm_per_a * 5.0 + 1e-12
    m2 = DCMotor(MotorParams(current_limit_a=1e6), 1e-3)
    m2.step(100.0, 0.0)
    assert m2.voltage_v == p.supply_voltage_v


def test_default_motor_holds_one_kg_horizontally_with_margin():
    from armsim.params import ArmParams

    needed = ArmParams().gravity_moment_nm(1.0)
    continuous = P.joint_torque_per_amp_nm_per_a * 5.77  # RE 40 max continuous current
    assert continuous > 1.5 * needed


@pytest.mark.parametrize("field,value", [("resistance_ohm", 0.0), ("inductance_h", -1.0),
                                         ("gear_ratio", 0.5), ("gear_efficiency", 1.5),
                                         ("supply_voltage_v", math.nan)])
def test_bad_motor_parameters_are_refused(field, value):
    with pytest.raises(ParamError, match=field):
        MotorParams(**{field: value})
