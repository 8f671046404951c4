"""Sharded batched runs (armsim.shards): any number of threads gives the same bits as one,
for every fault kind, per-arm settings and shards of unequal sizes; a shard is the plain
Plant of its arms; the whole agrees with one unsharded model to the batched tolerance."""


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
from armsim.params import ArmParams, ParamError, SensorParams, SimConfig
from armsim.plant import Plant
from armsim.references import RandomStepsReference, StepReference
from armsim.shards import ShardedPlant, shard_slices
from controllers import registry
from controllers.pid import PID

N = 7  # three shards of 2, 3, 2 arms (shard_arms=3): N divisible by neither shards nor threads
CFG = SimConfig(duration_s=0.6)
FAULTS = [Faults((SensorNoise(0.1, 0.2, 0.01),)), Faults((EncoderDropout(0.1, 0.1),)),
          Faults((EncoderDropout(0.2, 0.1, stuck_at_rad=0.3),)),
          Faults((SupplySag(0.05, 0.2, 3.0),)), Faults((TorqueImpulse(0.1, 0.05, 1.5),)),
          Faults((PayloadChange(0.3, 0.8),)), Faults()]


def pid_factory(gains):
    """Per-shard PIDs with per-arm gains (a vectorised PID for the shard's arms)."""
    return lambda sl: PID(1e-3, 24.0, kp=gains[sl], n_arms=sl.stop - sl.start)


def test_slices_cover_the_arms_in_near_equal_shards():
    assert shard_slices(7, 3) == [slice(0, 2), slice(2, 5), slice(5, 7)]
    assert shard_slices(256) == [slice(0, 128), slice(128, 256)]
    assert shard_slices(5, 128) == [slice(0, 5)]
    with pytest.raises(ParamError):
        shard_slices(5, 0)
    with pytest.raises(ParamError, match="threads"):
        ShardedPlant(n_arms=2, threads=0)


def test_threads_give_the_bits_of_one_thread_with_every_fault_kind():
    arms = [ArmParams(payload_kg=0.1 * k) for k in range(N)]
    sensors = [SensorParams(noise_std_rad=1e-3 * (k % 2)) for k in range(N)]
    refs = [RandomStepsReference(seed=k) for k in range(N)]
    gains = np.linspace(15.0, 40.0, N)
    events = [(0.2, np.linspace(0.0, 1.2, N)), (0.4, 0.5)]
    runs = {}
    for threads in (1, 2, 3):
        plant = ShardedPlant(arms, sensor=sensors, config=CFG, seeds=list(range(N)),
                             threads=threads, shard_arms=3)
        assert [s.n_arms for s in plant.shards] == [2, 3, 2]
        runs[threads] = plant.run(pid_factory(gains), refs, payload_events=events,
                                  faults=FAULTS)
    for threads in (2, 3):
        for c, col in runs[1].columns.items():
            assert np.array_equal(col, runs[threads].columns[c], equal_nan=True), c
    # each shard is the plain Plant of its arms
    sl = slice(2, 5)
    alone = Plant(arms[sl], sensor=sensors[sl], config=CFG, seeds=list(range(N))[sl]).run(
        PID(1e-3, 24.0, kp=gains[sl], n_arms=3), refs[sl],
        [(0.2, np.linspace(0.0, 1.2, N)[sl]), (0.4, 0.5)], FAULTS[sl])
    for c, col in alone.columns.items():
        assert np.array_equal(col, runs[3].columns[c][:, sl], equal_nan=True), c
    # and the sharded whole agrees with one model of all arms to the batched tolerance
    whole = Plant(arms, sensor=sensors, config=CFG, seeds=list(range(N))).run(
        PID(1e-3, 24.0, kp=gains, n_arms=N), refs, events,
        FAULTS)
    np.testing.assert_allclose(runs[2].angle_rad, whole.angle_rad, atol=1e-9)
    np.testing.assert_allclose(runs[2].current_a, whole.current_a, atol=1e-7)


def test_shared_settings_reference_arrays_and_a_divergence_naming_the_shard():
    plant = ShardedPlant(config=CFG, n_arms=5, threads=2, shard_arms=2)
    ref = np.full(CFG.n_steps, 0.4)
    ctrls = [registry.make_controller("pid", 1e-3, 24.0, s.stop - s.start)
             for s in plant.slices]
    tr = plant.run(ctrls, ref, faults=Faults((SupplySag(0.1, 0.1, 5.0),)), seed=3)
    assert tr.n_arms == 5 and np.ptp(tr.angle_rad[-1]) < 1e-9  # identical arms, any shard
    per_arm = plant.run(ctrls, np.tile(ref[:, None], (1, 5)))
    assert np.array_equal(per_arm.angle_rad[:, 4], plant.run(ctrls, StepReference(
        0.0, 0.4, 0.0)).angle_rad[:, 4])
    with pytest.raises(ValueError, match="one controller per shard"):
        plant.run(ctrls[:1], ref)

    class Bad:
        def reset(self):
            pass

        def compute(self, t, r, y):
            return np.full(np.shape(y), np.nan) if np.ndim(y) else float("nan")

    from armsim.errors import DivergenceError

    with pytest.raises(DivergenceError, match="in the shard of arm 2: controller Bad"):
        plant.run(lambda sl: Bad() if sl.start == 2 else registry.make_controller(
            "pid", 1e-3, 24.0, sl.stop - sl.start), ref)


def test_payload_grid_in_shards_cutting_a_controllers_payloads():
    """Shards of 2 arms cut a controller's 3 payloads: the same rows with 1 and 2 threads, and
    the rows of one unsharded model to its tolerance."""
    from armsim.config import ExperimentConfig
    from armsim.experiments.experiment import payload_grid

    base = ExperimentConfig(reference=StepReference(0.0, 0.5, 0.1),
                            sim=SimConfig(duration_s=0.5))
    args = (base, ["pid", "voltage"], [0.0, 0.5, 1.0])
    one = payload_grid(*args, threads=1, shard_arms=2)
    assert one == payload_grid(*args, threads=2, shard_arms=2)
    whole = payload_grid(*args, threads=1)
    for a, b in zip(one, whole, strict=True):
        assert a["controller"] == b["controller"] and a["payload_kg"] == b["payload_kg"]
        assert a["ISE"] == pytest.approx(b["ISE"], rel=1e-6)


def test_worker_processes_give_the_bits_of_threads():
    """The same shards run in worker processes (their own plants, the controllers pickled to
    them) give the bits of the same shards run in this process, faults and all; a divergence
    in a worker comes back as a DivergenceError naming the shard."""
    import numpy as np
    import pytest

    from armsim.errors import DivergenceError
    from armsim.faults import Faults, SupplySag, TorqueImpulse
    from armsim.params import ArmParams, SimConfig
    from armsim.references import RandomStepsReference
    from armsim.shards import ShardedPlant
    from controllers import PID

    cfg = SimConfig(duration_s=0.6)
    arms = [ArmParams(payload_kg=p) for p in (0.0, 0.4, 0.8, 1.2, 1.6)]
    refs = [RandomStepsReference(seed=s, min_hold_s=0.1, max_hold_s=0.3) for s in range(5)]
    faults = [Faults((SupplySag(0.2, 0.1, 1.0),))] + [Faults()] * 4

    def run(**kw):
        plant = ShardedPlant(arms, config=cfg, shard_arms=2, **kw)
        try:
            ctrls = [PID(1e-3, 24.0, n_arms=s.stop - s.start) for s in plant.slices]
            traj = plant.run(ctrls, refs, faults=faults)
            assert plant.ran_in == ("processes" if kw.get("processes") else "threads")
            return traj
        finally:
            plant.close()

    here = run(threads=1)
    there = run(threads=2, processes=True)
    for c in here.columns:
        np.testing.assert_array_equal(here.columns[c], there.columns[c], err_msg=c)
    plant = ShardedPlant(arms, config=cfg, shard_arms=2, threads=2, processes=True)
    try:  # a torque impulse far beyond the drive: the speed bound trips in a worker
        with pytest.raises(DivergenceError, match="in the shard of arms 0..1"):
            plant.run([PID(1e-3, 24.0, n_arms=s.stop - s.start) for s in plant.slices], refs,
                      faults=[Faults((TorqueImpulse(0.1, 0.2, 900.0),))] + [Faults()] * 4)
        assert plant.ran_in == "processes"
    finally:
        plant.close()
