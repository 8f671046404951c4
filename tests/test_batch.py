"""Batched arms in one MuJoCo model reproduce single-arm runs."""

import numpy as np
import pytest

from armsim.batch import BatchSim
from armsim.params import ArmParams, ParamError, SensorParams, SimConfig
from armsim.references import RandomStepsReference
from armsim.sim import ArmSim, DivergenceError
from controllers import PID
from controllers.batch import BatchPID, Stacked


def test_arm_k_of_a_batch_matches_a_single_arm_run():
    cfg = SimConfig(duration_s=3.0)
    sensor = SensorParams(noise_std_rad=1e-4)
    payloads = [0.0, 0.5, 1.3, 2.0]
    after = [1.0, 0.0, 0.5, 2.0]
    refs = [RandomStepsReference(seed=s, min_hold_s=0.3, max_hold_s=1.0) for s in range(4)]
    batch = BatchSim(payloads, sensor=sensor, config=cfg, seeds=[10, 11, 12, 13])
    bt = batch.run(BatchPID(4, 1e-3, 24.0, kp=[25, 25, 30, 20]), refs,
                   payload_events=[(1.5, after)])
    for k in range(4):
        single = ArmSim(ArmParams(payload_kg=payloads[k]), sensor=sensor,
                        config=SimConfig(duration_s=3.0, seed=10 + k))
        tr = single.run(PID(1e-3, 24.0, kp=[25, 25, 30, 20][k]), refs[k],
                        payload_events=[(1.5, after[k])])
        np.testing.assert_allclose(bt.arm(k), tr.data, rtol=0, atol=1e-9)


def test_stacked_controllers_drive_their_own_blocks():
    cfg = SimConfig(duration_s=1.0)
    batch = BatchSim([0.5] * 3, config=cfg)
    ctrl = Stacked([BatchPID(1, 1e-3, 24.0), BatchPID(2, 1e-3, 24.0, kp=0.0, ki=0.0, kd=0.0)])
    bt = batch.run(ctrl, np.full((cfg.n_steps, 3), 0.3))
    assert bt.angle_rad[-1, 0] > 0.1  # driven by a PID
    assert np.all(bt.voltage_v[:, 1:] == 0.0)  # zero gains: zero volts


def test_batch_divergence_names_the_arm():
    batch = BatchSim([0.5, 0.5], config=SimConfig(duration_s=1.0))
    batch.max_speed_rad_s = 0.5
    refs = np.zeros((1000, 2))
    refs[:, 1] = 1.0
    with pytest.raises(DivergenceError, match=r"arm\(s\) 1"):
        batch.run(BatchPID(2, 1e-3, 24.0), refs)


def test_bad_batch_settings():
    with pytest.raises(ParamError, match="seed"):
        BatchSim([0.5, 0.5], seeds=[1])
    with pytest.raises(ParamError, match="payloads"):
        BatchSim([0.5, -1.0])


def test_batched_ann_matches_single_arm_runs():
    from controllers.ann import load_controller
    from controllers.batch import BatchANN

    cfg = SimConfig(duration_s=2.0)
    payloads = [0.0, 0.7, 1.5]
    refs = [RandomStepsReference(seed=s, min_hold_s=0.3, max_hold_s=0.8) for s in (3, 4, 5)]
    bt = BatchSim(payloads, config=cfg).run(BatchANN(3, load_controller()), refs)
    for k in range(3):
        tr = ArmSim(ArmParams(payload_kg=payloads[k]), config=cfg).run(load_controller(),
                                                                       refs[k])
        np.testing.assert_allclose(bt.arm(k), tr.data, rtol=0, atol=1e-9)
