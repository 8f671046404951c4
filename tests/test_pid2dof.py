"""The 2-DOF PID: its prefilter is the reference model, its feedback is the PID on the model's
output, its batched form is its scalar form, and the registry and metrics see its model."""

import numpy as np
import pytest

from armsim.config import ExperimentConfig
from armsim.evaluate import reference_model_of
from armsim.experiments.experiment import run_experiment
from armsim.params import ArmParams, SensorParams, SimConfig
from armsim.plant import Plant
from armsim.reference_model import ReferenceModel
from armsim.references import RandomStepsReference
from controllers import registry
from controllers.pid import PID
from controllers.pid2dof import PID2DOF

DT = 1e-3


def _reference(n: int, seed: int = 3) -> np.ndarray:
    return RandomStepsReference(seed=seed, min_hold_s=0.3, max_hold_s=0.8).sample(
        np.arange(n) * DT)


@pytest.mark.parametrize("wn, zeta, dt", [(3.0, 1.0, 1e-3), (5.0, 0.7, 0.02)])
def test_prefilter_is_the_reference_models_simulation(wn, zeta, dt):
    r = RandomStepsReference(seed=1, min_hold_s=0.3, max_hold_s=0.8).sample(
        np.arange(3000) * dt)
    c = PID2DOF(dt, 24.0, model_wn_rad_s=wn, model_zeta=zeta)
    y0 = 0.2
    setpoints = [c.setpoint(rk, y0)[0] for rk in r]
    want = ReferenceModel(wn, zeta).simulate(r, dt, y0=y0)
    np.testing.assert_array_equal(setpoints, want)  # the same recursion, to the bit


def test_feedforward_is_the_models_velocity_and_acceleration():
    """y_m' and y_m'' from the state agree with finite differences of the model output."""
    n, dt = 4000, 1e-3
    r = _reference(n)
    c = PID2DOF(dt, 24.0, kff_vel=1.0)
    vel = np.array([c.setpoint(rk, 0.0)[1] for rk in r])
    c = PID2DOF(dt, 24.0, kff_acc=1.0)
    acc = np.array([c.setpoint(rk, 0.0)[1] for rk in r])
    y = ReferenceModel().simulate(r, dt, y0=0.0)
    np.testing.assert_allclose(vel[1:-1], (y[2:] - y[:-2]) / (2 * dt), atol=2e-3)
    # the acceleration jumps with r: compare away from the steps
    smooth = np.ones(n, bool)
    for k in np.nonzero(np.diff(r))[0]:
        smooth[max(0, k - 2):k + 4] = False
    fd = np.full(n, np.nan)
    fd[1:-1] = (vel[2:] - vel[:-2]) / (2 * dt)
    np.testing.assert_allclose(acc[smooth][1:-1], fd[smooth][1:-1], atol=2e-2)


def test_equals_a_pid_fed_the_model_output():
    """pid2dof in the closed loop = the same PID whose reference is the model's output."""
    n = 6000
    cfg = SimConfig(duration_s=n * DT)
    sensor = SensorParams(counts_per_rev=0)  # no quantisation: no boundary to flip on 1e-16
    plant = Plant(ArmParams(payload_kg=0.7), sensor=sensor, config=cfg)
    r = _reference(n)
    gains = {"kp": 80.0, "ki": 150.0, "kd": 2.0}
    tr2 = plant.run(PID2DOF(DT, 24.0, **gains), r)
    y_model = ReferenceModel().simulate(r, DT, y0=0.0)
    tr1 = plant.run(PID(DT, 24.0, **gains), y_model)
    np.testing.assert_allclose(tr2.voltage_v, tr1.voltage_v, rtol=0, atol=1e-9)
    np.testing.assert_allclose(tr2.angle_rad, tr1.angle_rad, rtol=0, atol=1e-12)
    assert np.ptp(tr2.voltage_v) > 1.0  # it did move


def test_batched_equals_scalar_with_per_arm_gains_and_feedforward():
    n, k = 2500, 3
    plant1 = Plant(ArmParams(payload_kg=0.3), config=SimConfig(duration_s=n * DT))
    plantk = Plant([ArmParams(payload_kg=0.3)] * k, config=SimConfig(duration_s=n * DT))
    r = _reference(n)
    kp, ki, kd = np.array([20.0, 60.0, 120.0]), np.array([10.0, 80.0, 300.0]), np.array(
        [0.0, 3.0, 11.0])
    kv = np.array([0.0, 1.0, 2.0])
    batch = plantk.run(PID2DOF(DT, 24.0, kp, ki, kd, kff_vel=kv, kff_acc=0.05, n_arms=k), r)
    for j in range(k):
        one = plant1.run(PID2DOF(DT, 24.0, float(kp[j]), float(ki[j]), float(kd[j]),
                                 kff_vel=float(kv[j]), kff_acc=0.05), r)
        np.testing.assert_allclose(batch.arm(j).angle_rad, one.angle_rad, atol=1e-9)
        np.testing.assert_allclose(batch.arm(j).voltage_v, one.voltage_v, atol=1e-6)


def test_anti_windup_sees_the_feedforward():
    """With a feedforward that alone saturates the output, the integrator does not wind up."""
    c = PID2DOF(DT, 24.0, kp=1.0, ki=100.0, kd=0.0, kff_vel=1e4)
    for _ in range(200):
        u = c.compute(0.0, 0.5, 0.0)
        assert abs(u) <= 24.0
    assert c.pid._integral < 2.0  # far below what 200 unblocked samples would add (10 V)


def test_registered_with_its_model_for_the_metrics():
    assert "pid2dof" in registry.names()
    assert {"kp", "ki", "kd", "kff_vel", "kff_acc", "model_wn_rad_s"} <= set(
        registry.options_of("pid2dof"))
    c = registry.make_controller("pid2dof", DT, 24.0, options={"model_wn_rad_s": 4.0})
    assert c.reference_model == ReferenceModel(4.0, 1.0)
    d = c.describe()
    assert d["name"] == "pid2dof" and d["reference_model"]["natural_frequency_rad_s"] == 4.0
    cfg = ExperimentConfig(controller="pid2dof", options={"model_wn_rad_s": 4.0},
                           sim=SimConfig(duration_s=1.0))
    assert cfg.reference_model is None  # measured against the controller's own
    assert run_experiment(cfg).metrics["ReferenceModelMSE"] >= 0
    assert reference_model_of(c) == ReferenceModel(4.0, 1.0)


def test_2dof_follows_the_model_far_closer_than_the_study_pid():
    """The point of it: same plant, same reference, PI gains behind the prefilter."""
    base = ExperimentConfig(reference=RandomStepsReference(seed=100),
                            sim=SimConfig(duration_s=6.0))
    pid = run_experiment(base.with_(controller="pid")).metrics
    two = run_experiment(base.with_(controller="pid2dof",
                                    options={"kp": 100.0, "ki": 200.0, "kd": 0.0})).metrics
    assert two["ReferenceModelMSE"] < pid["ReferenceModelMSE"] / 100
    assert two["PeakCurrent"] < 5.0 < pid["PeakCurrent"]


def test_bad_options():
    with pytest.raises(ValueError, match="kff_vel"):
        PID2DOF(DT, 24.0, kff_vel=-1.0)
    with pytest.raises(ValueError, match="natural_frequency"):
        PID2DOF(DT, 24.0, model_wn_rad_s=0.0)
