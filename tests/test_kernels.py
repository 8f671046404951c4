"""The compiled laws (``armsim.jit``): one implementation each, run from the plant's compiled
loop and from Python alike.

* The compiled loop with a built-in controller sampled inside it gives the bits of the same
  plant calling the controller's ``compute`` from Python at every control instant, for every
  built-in law, one arm and N, with every fault kind and a payload change.
* The PID's compiled law is its documented difference equation (the motor's circuit step
  against its closed forms: tests/test_core_motor.py).
* The drive's clamped step is computed only for the arms that clamp: in a batch where some
  arms clamp, every arm follows a motor of its own to the bit.
* The study's network compiled equals its formula written in numpy.
"""

from __future__ import annotations

import numpy as np
import pytest

from armsim.faults import (
    EncoderDropout,
    Faults,
    PayloadChange,
    SensorNoise,
    SupplySag,
    TorqueImpulse,
)
from armsim.motor import ARMATURE0, D_U, CoupledMotor
from armsim.params import ArmParams, MotorParams, SensorParams, SimConfig
from armsim.plant import Plant, compiled_law
from armsim.references import RandomStepsReference
from controllers import registry
from controllers.ann_mrc import load_controller

FAULTS = Faults((SensorNoise(0.2, 0.3, 0.01), EncoderDropout(0.4, 0.1),
                 EncoderDropout(0.6, 0.1, 0.3), SupplySag(0.3, 0.2, 3.0),
                 TorqueImpulse(0.5, 0.1, 4.0), PayloadChange(0.7, 1.5)))
CONTROLLERS = [("pid", {}), ("pid2dof", {"kff_vel": 2.0, "kff_acc": 0.05}), ("ann", {}),
               ("ann-mrc", {}), ("ann-adaptive", {}), ("ctff", {}),
               ("ctff-adaptive", {"ring0_rad": 2e-3}),
               ("ctff-adaptive", {"ring0_rad": 3e-4, "ring_rate_per_s": 250.0,
                                  "ring_floor": 0.1, "ring_noise_factor": 5.0}), ("rl", {})]


def _as_python(controller):
    """The same controller, its compute called from Python (an instance attribute)."""
    controller.compute = controller.compute
    return controller


@pytest.mark.parametrize("name,options", CONTROLLERS)
@pytest.mark.parametrize("n", [1, 3])
def test_compiled_loop_is_the_python_loop_to_the_bit(name, options, n):
    cfg = SimConfig(duration_s=1.0)
    refs = [RandomStepsReference(seed=s, min_hold_s=0.2, max_hold_s=0.4) for s in range(n)]
    arms = [ArmParams(payload_kg=p) for p in (0.3, 1.1, 0.0)[:n]]
    faults = [FAULTS, None, FAULTS][:n]
    runs = []
    for python in (False, True):
        ctrl = registry.make_controller(name, 1e-3, 24.0, n, options)
        assert (compiled_law(ctrl) is None) is False
        if python:
            ctrl = _as_python(ctrl)
            assert compiled_law(ctrl) is None
        plant = Plant(arms, sensor=SensorParams(noise_std_rad=1e-4), config=cfg, n_arms=n,
                      seeds=list(range(n)))
        runs.append(plant.run(ctrl, refs, payload_events=[(0.5, 0.9)],
                              faults=faults if n > 1 else FAULTS))
    for c in runs[0].columns:
        assert np.array_equal(runs[0].columns[c], runs[1].columns[c], equal_nan=True), c


@pytest.mark.parametrize("n", [1, 3])
def test_the_open_loop_voltage_compiled_is_its_python_form_to_the_bit(n):
    """A profile (a change at a control instant exactly, one beyond the supply: clipped) and
    a constant, one voltage for every arm, under faults (a supply sag clamps it further)."""
    from controllers.voltage import OpenLoopVoltage

    cfg = SimConfig(duration_s=1.0, control_dt_s=2e-3)
    arms = [ArmParams(payload_kg=p) for p in (0.3, 1.1, 0.0)[:n]]
    for law in (OpenLoopVoltage(2e-3, 24.0, profile=[[0.0, 5.0], [0.3, -30.0], [0.6, 12.0]]),
                OpenLoopVoltage(2e-3, 9.0, volts=-11.0)):
        runs = []
        for python in (False, True):
            assert (compiled_law(law) is None) is python
            plant = Plant(arms, config=cfg, n_arms=n)
            runs.append(plant.run(law, np.zeros(cfg.n_steps), faults=[FAULTS] * n))
            law = _as_python(law)
        assert law.compute(0.4, 0.0, 0.0) == (-24.0 if law.profile is not None else -9.0)
        for c in runs[0].columns:
            assert np.array_equal(runs[0].columns[c], runs[1].columns[c], equal_nan=True), c


def test_the_pid_law_is_its_documented_difference_equation():
    """The compiled PID (``PID.compute``) against controllers/pid.py's difference equation
    written out here from its docstring (filtered derivative on y, forward-rectangle
    integral, conditional integration), through saturation both ways."""
    dt, vmax, kp, ki, kd, tau = 1e-3, 24.0, 40.0, 300.0, 2.0, 5e-3
    ctrl = registry.make_controller("pid", dt, vmax, 1, {"kp": kp, "ki": ki, "kd": kd})
    rng = np.random.default_rng(0)
    integral = d = 0.0
    y_prev = None
    saturated = 0
    for k, (r, y) in enumerate(rng.normal(0.0, 0.3, (600, 2))):
        e = r - y
        d = tau / (tau + dt) * d - kd / (tau + dt) * (y - (y if y_prev is None else y_prev))
        y_prev = y
        inc = ki * e * dt
        u = kp * e + integral + inc + d
        if not (abs(u) > vmax and inc * u > 0):
            integral += inc
        saturated += abs(u) > vmax
        assert ctrl.compute(k * dt, float(r), float(y)) == \
            pytest.approx(max(-vmax, min(vmax, u)), rel=1e-12, abs=1e-12), k
    assert 50 < saturated < 550  # both branches of the law ran


def test_only_the_arms_that_clamp_take_the_clamped_step():
    """Arm 1 is driven past the current limit, arms 0 and 2 are not: each arm of the batch
    equals a motor of its own, and only arm 1's armature changes."""
    motor, arm, h = MotorParams(), ArmParams(), 1e-3
    inertia = arm.link_inertia_about_joint_kg_m2(0.5) + motor.reflected_inertia_kg_m2
    batch = CoupledMotor(motor, arm, h, np.full(3, inertia), 3)
    alone = [CoupledMotor(motor, arm, h, inertia) for _ in range(3)]
    volts = np.array([2.0, 24.0, -3.0])
    w = np.array([0.1, 0.0, -0.2])
    batch.start(volts, w)
    batch.finish(w)
    for k, m in enumerate(alone):
        m.start(volts[k], w[k])
        m.finish(w[k])
    ctrl, _, armature = batch.start(volts, w)
    assert armature is not None
    unclamped = batch.consts[ARMATURE0] + h * batch.consts[D_U]
    assert list(armature != unclamped) == [False, True, False]
    for k, m in enumerate(alone):
        c1, _, a1 = m.start(volts[k], w[k])
        assert c1 == ctrl[k]
        assert (a1 is not None) == (k == 1) and (a1 is None or a1 == armature[k])
    end = batch.finish(w + 0.01)
    for k, m in enumerate(alone):
        assert m.finish(w[k] + 0.01) == tuple(float(x[k]) for x in end)
    assert abs(batch.current_a[1]) == motor.current_limit_a
    assert np.all(np.abs(batch.current_a[[0, 2]]) < motor.current_limit_a)


def test_study_network_compiled_equals_its_formula_in_numpy():
    ctrl = load_controller()
    rng = np.random.default_rng(1)
    x = rng.normal(0.0, 1.0, (200, ctrl.w1.shape[1]))
    z = x @ ctrl.w1.T + ctrl.b1
    act = 1.0 / (1.0 + np.exp(-z)) if ctrl.activation == "sigmoid" else np.tanh(z)
    want = ctrl.supply_voltage_v * np.tanh(act @ ctrl.w2 + ctrl.b2)
    np.testing.assert_allclose(ctrl.network(x), want, rtol=1e-12, atol=1e-12)
