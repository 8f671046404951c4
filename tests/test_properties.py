"""Property tests (hypothesis, derandomized: the same examples on every run).

* The motor never exceeds its current limit nor the supply voltage.
* The electrical power balance holds over every unclamped step. With v and omega held over
  one exact ZOH step of length h, i(t) = a + b exp(-t/tau), a = (v - Ke N w)/R, b = i0 - a,
  tau = L/R. Multiplying L di/dt = v - R i - Ke N w by i and integrating over the step:

      v * i_mean * h = R * integral(i^2) + L/2 (i1^2 - i0^2) + Ke N w * i_mean * h,
      integral(i^2) = a^2 h + 2 a b tau (1 - e^{-h/tau}) + b^2 tau/2 (1 - e^{-2h/tau}).

  When the drive's current limit clamps, the model is an ideal current loop: the current is
  held at +-I_max and the voltage reported is R I_max + Ke N w (clipped to the supply). The
  balance that then holds is the steady one, v I = R I^2 + Ke N w I, once the current sits
  at the limit (the jump onto the limit is instantaneous, so its L/2 dI^2 has no voltage
  behind it); tested separately.
* The PID does not wind up: after any finite input sequence, a large enough error drives
  it to that side's limit at once (determinism: tests/test_core_closed_loop.py).
"""

from __future__ import annotations

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from armsim.motor import DCMotor
from armsim.params import MotorParams
from controllers import PID

FAST = settings(max_examples=60, derandomize=True, deadline=None,
                suppress_health_check=[HealthCheck.too_slow])

motors = st.builds(
    MotorParams,
    resistance_ohm=st.floats(0.05, 20.0),
    inductance_h=st.floats(1e-5, 1e-2),
    torque_constant_nm_per_a=st.floats(0.005, 0.5),
    back_emf_constant_v_s_per_rad=st.floats(0.005, 0.5),
    gear_ratio=st.floats(1.0, 200.0),
    supply_voltage_v=st.floats(1.0, 100.0),
    current_limit_a=st.floats(0.1, 50.0),
)
steps_s = st.sampled_from([1e-5, 1e-4, 1e-3, 5e-3])
commands = st.lists(st.tuples(st.floats(-1e4, 1e4), st.floats(-200.0, 200.0)),
                    min_size=1, max_size=40)


def square_integral(i0: float, a: float, h: float, tau: float) -> float:
    """integral over [0, h] of (a + (i0 - a) exp(-t/tau))^2 dt."""
    b = i0 - a
    e1, e2 = -math.expm1(-h / tau), -math.expm1(-2 * h / tau)
    return a * a * h + 2 * a * b * tau * e1 + b * b * tau / 2 * e2


@FAST
@given(motors, steps_s, commands)
def test_motor_never_exceeds_the_current_limit_nor_the_supply(p, h, seq):
    motor = DCMotor(p, h)
    for v, w in seq:
        torque = motor.step(v, w)
        assert abs(motor.current_a) <= p.current_limit_a * (1 + 1e-12)
        assert abs(motor.voltage_v) <= p.supply_voltage_v * (1 + 1e-12)
        limit = p.ideal_joint_torque_per_amp_nm_per_a * p.current_limit_a
        assert abs(torque) <= limit * (1 + 1e-12)


@FAST
@given(motors, steps_s, commands, st.floats(0.0, 1.0))
def test_motor_respects_a_sagged_supply(p, h, seq, fraction):
    motor = DCMotor(p, h)
    motor.supply_voltage_v = fraction * p.supply_voltage_v
    for v, w in seq:
        motor.step(v, w)
        assert abs(motor.voltage_v) <= motor.supply_voltage_v * (1 + 1e-12) + 1e-15


@FAST
@given(motors, steps_s, commands)
def test_power_balance_over_every_unclamped_step(p, h, seq):
    motor = DCMotor(p, h)
    r, ell, ke_n = p.resistance_ohm, p.inductance_h, p.back_emf_constant_v_s_per_rad * p.gear_ratio
    tau, vmax, ilim = ell / r, p.supply_voltage_v, p.current_limit_a
    for v_cmd, w in seq:
        i0 = motor.current_a
        torque = motor.step(v_cmd, w)
        v_sat = max(-vmax, min(vmax, v_cmd))
        a = (v_sat - ke_n * w) / r
        i1_exact = a + (i0 - a) * math.exp(-h / tau)
        i_mean_exact = a + (i0 - a) * tau / h * -math.expm1(-h / tau)
        if abs(i1_exact) > ilim or abs(i_mean_exact) > ilim:
            continue  # the drive clamps: the next test
        v, i1 = motor.voltage_v, motor.current_a
        i_mean = torque / p.ideal_joint_torque_per_amp_nm_per_a
        assert v == v_sat
        assert math.isclose(i1, i1_exact, rel_tol=1e-9, abs_tol=1e-12)
        supplied = v * i_mean * h
        resistive = r * square_integral(i0, a, h, tau)
        magnetic = ell / 2 * (i1 * i1 - i0 * i0)
        mechanical = ke_n * w * i_mean * h
        scale = max(abs(supplied), resistive, abs(magnetic), abs(mechanical), 1e-300)
        assert abs(supplied - resistive - magnetic - mechanical) <= 1e-7 * scale


@FAST
@given(motors, steps_s, st.floats(-200.0, 200.0), st.sampled_from([1.0, -1.0]))
def test_at_the_current_limit_the_steady_balance_holds(p, h, w, sign):
    """From the limit, a command far beyond it keeps the current there if the supply can:
    the voltage reported is the one that holds it, so v I = R I^2 + Ke N w I. Where holding
    it needs more than the supply, the clipped supply cannot, and the current leaves the
    limit toward (V - Ke N w)/R by the exact update."""
    motor = DCMotor(p, h)
    ilim, vmax = p.current_limit_a, p.supply_voltage_v
    ke_n = p.back_emf_constant_v_s_per_rad * p.gear_ratio
    motor.reset(sign * ilim)
    motor.step(sign * 1e6, w)
    i, v = motor.current_a, motor.voltage_v
    v_hold = p.resistance_ohm * sign * ilim + ke_n * w
    assert abs(i) <= ilim and abs(v) <= vmax
    if abs(v_hold) < vmax * (1 - 1e-9):
        assert i == sign * ilim
        assert math.isclose(v * i, p.resistance_ohm * i * i + ke_n * w * i, rel_tol=1e-9,
                            abs_tol=1e-12)
    elif sign * v_hold > 0:  # the supply is too low to hold the limit
        assert v == sign * vmax and sign * i <= ilim


finite = st.floats(-1e6, 1e6)


@FAST
@given(st.floats(1e-4, 0.1), st.floats(0.1, 1000.0), st.floats(1e-3, 1e4), st.floats(0, 1e4),
       st.floats(0.0, 1.0), st.lists(st.tuples(finite, finite), min_size=1, max_size=60),
       st.booleans())
def test_pid_does_not_wind_up(dt, vmax, kp, ki, tau_d, seq, up):
    """Conditional integration keeps the integrator within the saturation (kd = 0: |I| <=
    vmax after any history), so an error whose proportional part alone exceeds twice the
    limit drives the output to that side's limit at once, however long the PID sat at the
    other (a PID that winds up stays at the old side; the clip alone does not give this)."""
    pid = PID(dt, vmax, kp, ki, 0.0, tau_d)
    for k, (r, y) in enumerate(seq):
        pid.compute(k * dt, r, y)
    e = math.copysign(2.5 * vmax / kp, 1.0 if up else -1.0)
    assert pid.compute(len(seq) * dt, e, 0.0) == math.copysign(vmax, e)
