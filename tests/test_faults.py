"""Plant faults (armsim.faults) in the simulation loop, and numerical faults: NaN/inf from a
controller, NaN/inf in the state, runaway speed, in single and batched runs."""

import math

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
    fault_from_dict,
    parse_fault_flag,
)
from armsim.motor import DCMotor
from armsim.params import ArmParams, MotorParams, ParamError, SensorParams, SimConfig
from armsim.plant import Plant
from armsim.references import StepReference
from controllers import PID
from controllers.voltage import OpenLoopVoltage

HOLD = StepReference(0.0, 0.0, 0.0)


class Recorder:
    """Wraps a controller and records what it was given."""

    name = "recorder"

    def __init__(self, inner):
        self.inner, self.seen = inner, []

    def reset(self):
        self.inner.reset()
        self.seen = []

    def compute(self, t, r, y):
        self.seen.append((t, y))
        return self.inner.compute(t, r, y)


class Returns:
    """A controller that returns ``value`` from ``t_s`` on (0 V before)."""

    name = "returns"

    def __init__(self, value, t_s=0.25):
        self.value, self.t_s = value, t_s

    def reset(self):
        pass

    def compute(self, t, r, y):
        return self.value if t >= self.t_s else 0.0


@pytest.fixture(scope="module")
def sim():
    return Plant(config=SimConfig(duration_s=1.0))


# -- the fault objects ---------------------------------------------------------------------
@pytest.mark.parametrize("make, word", [
    (lambda: SupplySag(-1.0, 1.0, 5.0), "start_s"),
    (lambda: SupplySag(0.0, 0.0, 5.0), "duration_s"),
    (lambda: SupplySag(0.0, 1.0, -5.0), "voltage_v"),
    (lambda: SupplySag(0.0, math.inf, 5.0), "duration_s"),
    (lambda: TorqueImpulse(0.0, 1.0, math.nan), "torque_nm"),
    (lambda: SensorNoise(0.0, 1.0, 2.0), "std_rad"),
    (lambda: EncoderDropout(0.0, 1.0, stuck_at_rad=4.0), "stuck_at_rad"),
    (lambda: PayloadChange(1.0, 101.0), "payload_kg"),
    (lambda: Faults(("supply_sag",)), "not a fault"),
    (lambda: fault_from_dict({"kind": "earthquake"}), "unknown fault kind"),
    (lambda: fault_from_dict({"kind": "supply_sag", "start_s": 1.0}), "missing"),
    (lambda: fault_from_dict({"kind": "supply_sag", "start_s": 1, "duration_s": 1,
                              "voltage_v": 3, "volts": 3}), "unknown field"),
    (lambda: Faults.from_list({"kind": "supply_sag"}), "list"),
    (lambda: parse_fault_flag("supply_sag", "1:2"), "T:DUR:V"),
    (lambda: parse_fault_flag("torque_impulse", "1:a:2"), "numbers"),
])
def test_bad_faults_are_refused(make, word):
    with pytest.raises(ParamError, match=word):
        make()


def test_faults_round_trip_and_window():
    f = Faults((SupplySag(1.0, 0.5, 6.0), EncoderDropout(2.0, 0.1),
                EncoderDropout(2.5, 0.1, 0.3), PayloadChange(3.0, 1.0)))
    assert Faults.from_list(f.to_list()) == f
    assert f.window() == (1.0, 3.0)
    assert not Faults() and f
    assert parse_fault_flag("encoder_dropout", "2:0.1") == EncoderDropout(2.0, 0.1)
    assert parse_fault_flag("encoder_dropout", "2:0.1:0.3") == EncoderDropout(2.0, 0.1, 0.3)


def test_schedule_arrays():
    f = Faults((SupplySag(0.1, 0.2, 6.0), SupplySag(0.2, 0.2, 12.0), TorqueImpulse(0.1, 0.1, 1.0),
                TorqueImpulse(0.15, 0.1, 2.0), EncoderDropout(0.5, 0.01)))
    s = f.schedule(1000, 1e-3, 5, 24.0)
    assert s.supply_v[99] == 24.0 and s.supply_v[100] == 6.0 and s.supply_v[299] == 6.0
    assert s.supply_v[300] == 12.0 and s.supply_v[400] == 24.0  # the lowest sag wins
    assert s.torque_nm[120] == 1.0 and s.torque_nm[170] == 3.0 and s.torque_nm[220] == 2.0
    assert np.count_nonzero(~s.fresh) == 2 and not s.fresh[100] and not s.fresh[101]
    with pytest.raises(ParamError, match="above the supply"):
        Faults((SupplySag(0.1, 0.2, 30.0),)).schedule(1000, 1e-3, 1, 24.0)
    with pytest.raises(ParamError, match="after the run ends"):
        Faults((TorqueImpulse(1.0, 0.1, 1.0),)).schedule(1000, 1e-3, 1, 24.0)


# -- faults in the loop --------------------------------------------------------------------
def test_no_faults_is_the_plain_run(sim):
    a = sim.run(PID(1e-3, 24.0), StepReference(0, 0.5, 0.1))
    b = sim.run(PID(1e-3, 24.0), StepReference(0, 0.5, 0.1), faults=Faults())
    assert np.array_equal(a.data, b.data)


def test_supply_sag_clips_the_voltage(sim):
    f = Faults((SupplySag(0.2, 0.3, 5.0),))
    tr = sim.run(OpenLoopVoltage(1e-3, 24.0, volts=20.0), HOLD, faults=f)
    v, t = tr.voltage_v, tr.time_s
    inside = (t >= 0.2) & (t < 0.5)
    assert np.all(np.abs(v[inside]) <= 5.0 + 1e-12)
    assert np.max(v[~inside]) > 10.0  # 20 V outside (minus the current limit's own clip)
    assert sim.motor.supply_voltage_v == 24.0  # restored after the run
    with pytest.raises(ParamError, match="above the supply"):
        sim.run(PID(1e-3, 24.0), HOLD, faults=Faults((SupplySag(0.2, 0.3, 30.0),)))


def test_torque_impulse_gives_the_angular_impulse(sim):
    """A 5 ms, 5 N*m push from rest: the speed after it is about tau*dt / J (less the
    friction and the shorted motor's back-EMF braking over those 5 ms)."""
    f = Faults((TorqueImpulse(0.1, 0.005, 5.0),))
    tr = sim.run(OpenLoopVoltage(1e-3, 24.0, volts=0.0), HOLD, faults=f)
    k = int(round(0.105 / 1e-3))
    expect = 5.0 * 0.005 / sim.total_inertia_kg_m2
    assert 0.6 * expect < tr.velocity_rad_s[k] < expect
    assert np.all(tr.velocity_rad_s[:100] == 0.0)
    assert sim.data.qfrc_applied[0] == 0.0  # cleared after the run


def test_encoder_dropout_holds_the_last_reading_or_a_stuck_value(sim):
    rec = Recorder(OpenLoopVoltage(1e-3, 24.0, volts=3.0))
    sim.run(rec, HOLD, faults=Faults((EncoderDropout(0.3, 0.2),)))
    t, y = np.array(rec.seen).T
    inside = (t >= 0.3 - 1e-9) & (t < 0.5 - 1e-9)
    assert np.all(y[inside] == y[np.argmax(inside) - 1])  # the reading before the window
    assert np.unique(y[~inside]).size > 100  # the arm moves: fresh readings outside
    rec2 = Recorder(OpenLoopVoltage(1e-3, 24.0, volts=3.0))
    sim.run(rec2, HOLD, faults=Faults((EncoderDropout(0.3, 0.2, stuck_at_rad=0.25),)))
    _, y2 = np.array(rec2.seen).T
    assert np.all(y2[inside] == 0.25)


def test_sensor_noise_burst_only_in_its_window_and_keeps_the_baseline_noise():
    sim = Plant(sensor=SensorParams(noise_std_rad=1e-3, counts_per_rev=0),
                 config=SimConfig(duration_s=0.5, seed=4))
    quiet, noisy = Recorder(PID(1e-3, 24.0)), Recorder(PID(1e-3, 24.0))
    sim.run(quiet, HOLD)
    sim.run(noisy, HOLD, faults=Faults((SensorNoise(0.2, 0.1, 0.05),)))
    (t, yq), (_, yn) = np.array(quiet.seen).T, np.array(noisy.seen).T
    before = t < 0.2 - 1e-9
    burst = (t >= 0.2 - 1e-9) & (t < 0.3 - 1e-9)
    assert np.array_equal(yq[before], yn[before])  # same seed, same baseline noise
    assert 0.03 < np.std(yn[burst] - yq[burst]) < 0.07


def test_payload_change_fault_equals_a_payload_event(sim):
    a = sim.run(PID(1e-3, 24.0), StepReference(0, 0.5, 0.1), payload_events=[(0.4, 1.5)])
    b = sim.run(PID(1e-3, 24.0), StepReference(0, 0.5, 0.1),
                faults=Faults((PayloadChange(0.4, 1.5),)))
    assert np.array_equal(a.data, b.data)
    assert sim.payload_kg == 0.5


# -- numerical faults ----------------------------------------------------------------------
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, np.float64("nan")])
def test_non_finite_controller_voltage_is_caught_naming_the_time(sim, value):
    with pytest.raises(DivergenceError, match=r"non-finite voltage .* at t = 0\.2500 s"):
        sim.run(Returns(value), HOLD)
    assert sim.payload_kg == 0.5


def test_motor_refuses_a_non_finite_voltage():
    motor = DCMotor(MotorParams(), 1e-3)
    for v in (math.nan, math.inf):
        with pytest.raises(ValueError, match="finite"):
            motor.step(v, 0.0)


def test_runaway_speed_is_caught_naming_the_time(sim):
    with pytest.raises(DivergenceError, match=r"diverged at t = 0\.1\d+ s: angle .* speed"):
        sim.run(PID(1e-3, 24.0), HOLD, faults=Faults((TorqueImpulse(0.1, 0.2, 500.0),)))


def test_nan_state_reset_by_mujoco_is_caught(sim, tmp_path, monkeypatch):
    """mj_step resets the data when it meets NaN/inf (and only warns): caught, with the time."""
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT into the working folder

    class Poison:
        def reset(self):
            pass

        def compute(self, t, r, y):
            if t >= 0.3:
                sim.data.qvel[sim._dadr] = math.nan
            return 0.0

    with pytest.raises(DivergenceError, match=r"t = 0\.3000 s: MuJoCo found NaN"):
        sim.run(Poison(), HOLD)


def test_batch_runaway_speed_names_the_arm_and_time():
    batch = Plant([ArmParams(payload_kg=0.5), ArmParams(payload_kg=0.0)],
                  config=SimConfig(duration_s=0.5))
    batch.max_speed_rad_s = np.array([3.0, 3.0])
    refs = np.zeros((500, 2))
    refs[100:, 1] = 1.5
    with pytest.raises(DivergenceError, match=r"t = 0\.1\d+ s in arm\(s\) 1"):
        batch.run(PID(1e-3, 24.0, n_arms=2), refs)


class _BatchReturns(PID):
    def __init__(self, value):
        super().__init__(1e-3, 24.0, n_arms=2)
        self.value = value

    def compute(self, t, r, y):
        u = super().compute(t, r, y)
        if t >= 0.25:
            u = u.copy()
            u[1] = self.value
        return u


def test_batch_nan_voltage_is_caught(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT into the working folder
    batch = Plant(config=SimConfig(duration_s=0.5), n_arms=2)
    with pytest.raises(DivergenceError, match=r"arm\(s\) 1"):
        batch.run(_BatchReturns(math.nan), np.full((500, 2), 0.3))


def test_batch_inf_voltage_is_refused_like_a_single_run():
    batch = Plant(config=SimConfig(duration_s=0.5), n_arms=2)
    with pytest.raises(DivergenceError, match=r"non-finite voltage .* arm\(s\) 1"):
        batch.run(_BatchReturns(math.inf), np.full((500, 2), 0.3))
