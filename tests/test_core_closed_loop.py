"""Closed loop against python-control's linear model; the study's PID; determinism (the one
test of it: same seed, same bits, faults included)."""

import control as ct
import numpy as np
import pytest

from armsim.errors import DivergenceError
from armsim.faults import EncoderDropout, Faults, SensorNoise, SupplySag, TorqueImpulse
from armsim.linear import pid_closed_loop, plant_ss
from armsim.metrics import tracking_metrics
from armsim.params import ArmParams, MotorParams, SensorParams, SimConfig
from armsim.plant import Plant
from armsim.references import RandomStepsReference, StepReference
from controllers import PID

AMP = 0.05  # rad: 25 V/rad * 0.05 = 1.25 V, 4 A peak: no voltage or current saturation


@pytest.fixture(scope="module")
def small_step():
    # Coulomb friction has no linear model, and the gearbox's loss is one (a friction
    # proportional to the transmitted torque, armsim.motor): an ideal gear and no Coulomb
    # friction leave the plant linear up to sin(theta) and the current limit.
    arm = ArmParams(coulomb_friction_nm=0.0)
    sim = Plant(arm, MotorParams(gear_efficiency=1.0), sensor=SensorParams(counts_per_rev=0),
                config=SimConfig(duration_s=8.0))
    traj = sim.run(PID(1e-3, 24.0), StepReference(0.0, AMP, 0.0))
    return arm, sim, traj


def test_small_step_stays_linear(small_step):
    _, sim, traj = small_step
    assert np.max(np.abs(traj.voltage_v)) < sim.motors[0].supply_voltage_v
    assert np.max(np.abs(traj.current_a)) < sim.motors[0].current_limit_a


@pytest.mark.parametrize("dt_s,tol", [(1e-3, 0.01), (None, 0.01)])
def test_pid_step_matches_python_control(small_step, dt_s, tol):
    """MuJoCo + motor + PID against the linear model from the same parameters.

    Tolerance 1 % of the step: what differs is sin(theta) vs theta (0.04 % at 0.05 rad),
    the position update q1 = q0 + h w1 (the coupled motor step is exact for the speed and the
    current, not for the angle), and, for the continuous model, the 1 ms sampling delay of the
    controller. Measured: 0.16 % (discrete) and 0.24 % (continuous).

    With the default gear (efficiency 0.72) the same run differs by 0.87 %: the linear model
    has one torque gain, N eta Kt, the driving quadrant's, while the PID brakes the rising arm
    from the 7th millisecond on and the gear then passes N Kt / eta (77 % of the steps are
    back-driven), and holds in its static band at rest. So the comparison runs an ideal gear.
    """
    arm, sim, traj = small_step
    pid = PID(1e-3, 24.0)  # the study's gains
    loop = pid_closed_loop(plant_ss(arm, sim.motors[0]), pid.kp, pid.ki, pid.kd, pid.tau_d, dt_s)
    y = AMP * np.squeeze(ct.step_response(loop, T=traj.time_s).outputs)
    assert np.max(np.abs(y - traj.angle_rad)) < tol * AMP


def test_study_gains_at_half_kg_settle_and_overshoot_is_bounded():
    sim = Plant(ArmParams(payload_kg=0.5), config=SimConfig(duration_s=8.0))
    traj = sim.run(PID(1e-3, 24.0), StepReference(0.0, 0.5, 0.5))
    m = tracking_metrics(traj.time_s, traj.reference_rad, traj.angle_rad)
    assert m["Overshoot"] < 20.0
    assert m["SettlingTime"] < 7.0  # settles inside the 2 % band before the run ends
    assert np.all(np.abs(traj.angle_rad[traj.time_s > 0.5 + m["SettlingTime"]] - 0.5) < 0.01)


@pytest.mark.parametrize("faulty", [False, True])
def test_same_seed_same_trajectory_and_other_seed_differs(faulty):
    """Determinism, the one test of it: the same seed gives the same bits, on a plant reused
    and on a new one, with sensor noise and with every kind of run-time fault; another seed
    gives another run."""
    faults = Faults((SensorNoise(0.05, 0.1, 0.02), EncoderDropout(0.2, 0.03),
                     SupplySag(0.1, 0.1, 3.0), TorqueImpulse(0.3, 0.02, 1.0))) if faulty \
        else Faults()

    def plant(seed):
        return Plant(sensor=SensorParams(noise_std_rad=1e-3),
                     config=SimConfig(duration_s=1.0, seed=seed))

    def run(sim, seed):
        ref = RandomStepsReference(seed=seed, min_hold_s=0.05, max_hold_s=0.2)
        return sim.run(PID(1e-3, 24.0), ref, faults=faults).data

    sim = plant(7)
    a, b, c, d = run(sim, 7), run(sim, 7), run(plant(7), 7), run(plant(8), 8)
    assert np.array_equal(a, b) and np.array_equal(a, c)
    assert not np.array_equal(a, d)


def test_control_period_holds_voltage():
    sim = Plant(config=SimConfig(control_dt_s=5e-3, duration_s=1.0))
    traj = sim.run(PID(5e-3, 24.0, kd=0.0), StepReference(0.0, 0.02, 0.0))
    v = traj.voltage_v.reshape(-1, 5)
    assert np.all(v == v[:, :1])  # constant within each control period (no current limit hit)


def test_divergence_names_the_time():
    class Runaway:
        def reset(self):
            pass

        def compute(self, t, r, y):
            return 1e9  # saturates at the supply: never diverges by itself

    sim = Plant(config=SimConfig(duration_s=1.0))
    sim.max_speed_rad_s = 1.0  # a tight bound makes the run "diverge" at a known time
    with pytest.raises(DivergenceError, match=r"t = 0\.\d+ s"):
        sim.run(Runaway(), StepReference())
