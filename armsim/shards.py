"""Batched runs on every core: N arms split into shards, each a :class:`~armsim.plant.Plant`
of its own (its own MjModel and MjData), their rollouts run side by side in a thread pool.

MuJoCo releases the GIL inside ``mj_step``, so while one shard steps its model another runs
its controller and motor law in Python; the arms never interact, so each shard's rollout is
computed exactly as it would be alone. The layout depends on N only (shards of at most
``shard_arms`` arms, as equal as possible), never on the number of threads: a sharded run
gives the same bits with any ``threads`` (``tests/test_shards.py``), and a run of at most
``shard_arms`` arms is one shard, a plain ``Plant``. Each shard needs its own controller
(a vectorised one built for its arms): :meth:`ShardedPlant.run` takes a factory called with
each shard's slice of the arms.

Shards need enough arms to pay for their threads: a ``mj_step`` of a few dozen hinges is
too short to hide another thread's Python (``python scripts/bench.py`` prints the scaling).
In a shard of 128 arms the Python part of a step (motor law, controller, loop; it holds the
GIL) costs about what its ``mj_step`` does, which caps two threads at 2x and, on a machine
whose cores other jobs share, at 1.1-1.5x measured. Two persistent worker processes running
the same rollouts reached 2.06x where threads reached 1.46x (timed in turn); forking them per
run did not pay (the copy-on-write of the parent's heap cost more than the rollouts).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from armsim.errors import DivergenceError
from armsim.faults import Faults
from armsim.io import available_cores
from armsim.model import DEFAULT_XML
from armsim.params import ArmParams, MotorParams, ParamError, SensorParams, SimConfig
from armsim.plant import Plant, _per_arm
from armsim.trajectory import Trajectory

SHARD_ARMS = 128  # at most this many arms per shard (per MjModel)


def shard_slices(n_arms: int, shard_arms: int = SHARD_ARMS) -> list[slice]:
    """Contiguous slices of ``range(n_arms)``, ceil(N / shard_arms) of them, sizes within one."""
    if not (isinstance(shard_arms, int) and shard_arms >= 1):
        raise ParamError(f"shard_arms must be an integer >= 1, got {shard_arms!r}")
    k = max(1, math.ceil(n_arms / shard_arms))
    bounds = [round(i * n_arms / k) for i in range(k + 1)]
    return [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


def _split_reference(reference, sl: slice, n: int):
    """A shard's reference: one Reference for all, a sequence of one per arm, or an array
    (n_steps,) for all or (n_steps, N) of one column per arm."""
    if isinstance(reference, np.ndarray):
        return reference[:, sl] if reference.ndim == 2 and reference.shape[1] == n else \
            reference
    if hasattr(reference, "sample"):
        return reference
    refs = list(reference)
    return refs if len(refs) == 1 else refs[sl]


def _split_per_arm(value, sl: slice, n: int):
    """A shard's part of a value given for every arm or as one entry per arm."""
    if isinstance(value, np.ndarray) and value.ndim == 1 and value.shape[0] == n:
        return value[sl]
    if isinstance(value, list | tuple) and len(value) == n and n > 1:
        return list(value[sl])
    return value


class ShardedPlant:
    """N arms as shards of at most ``shard_arms`` arms, run in ``threads`` threads.

    Args:
        arm, motor, sensor, config, xml_path, n_arms, seeds: as for :class:`Plant`.
        threads: threads to run the shards in (default: the available cores); the results
            do not depend on it.
        shard_arms: the most arms in one shard (one MuJoCo model).
    """

    def __init__(self, arm: ArmParams | Sequence[ArmParams] | None = None,
                 motor: MotorParams | Sequence[MotorParams] | None = None,
                 sensor: SensorParams | Sequence[SensorParams] | None = None,
                 config: SimConfig | None = None, xml_path: Path | str = DEFAULT_XML, *,
                 n_arms: int | None = None, seeds: Sequence[int] | None = None,
                 threads: int | None = None, shard_arms: int = SHARD_ARMS) -> None:
        if n_arms is None:
            lengths = {len(v) for v in (arm, motor, sensor)
                       if v is not None and not isinstance(v, ArmParams | MotorParams |
                                                           SensorParams)}
            if len(lengths) > 1:
                raise ParamError(f"per-arm parameters of different lengths: {sorted(lengths)}")
            n_arms = lengths.pop() if lengths else 1
        if not (isinstance(n_arms, int) and n_arms >= 1):
            raise ParamError(f"a plant needs at least one arm, got n_arms={n_arms!r}")
        if threads is not None and not (isinstance(threads, int) and threads >= 1):
            raise ParamError(f"threads must be an integer >= 1, got {threads!r}")
        n = self.n_arms = n_arms
        self.config = config or SimConfig()
        arms = _per_arm(arm or ArmParams(), n, ArmParams, "ArmParams")
        motors = _per_arm(motor or MotorParams(), n, MotorParams, "MotorParams")
        sensors = _per_arm(sensor or SensorParams(), n, SensorParams, "SensorParams")
        seeds = [self.config.seed] * n if seeds is None else list(seeds)
        if len(seeds) != n:
            raise ParamError(f"need one seed per arm: {len(seeds)} seeds, {n} arms")
        self.slices = shard_slices(n, shard_arms)
        self.shards = [Plant(arms[s], motors[s], sensors[s], self.config, xml_path,
                             n_arms=s.stop - s.start, seeds=seeds[s]) for s in self.slices]
        self.threads = available_cores() if threads is None else threads

    def run(self, controller: Callable[[slice], object] | Sequence, reference,
            payload_events: Sequence[tuple[float, object]] = (),
            faults: Faults | Sequence[Faults] | None = None,
            seed: int | Sequence[int] | None = None) -> Trajectory:
        """:meth:`Plant.run` on every shard at once; the arms' trajectory, in arm order.

        Args:
            controller: a factory called with each shard's ``slice`` of the arms, returning
                a controller for those arms, or a sequence of one controller per shard.
            reference, payload_events, faults, seed: as for :meth:`Plant.run`; per-arm
                entries (one per arm) are split between the shards.

        Raises:
            DivergenceError: as :meth:`Plant.run`, naming the shard's first arm.
        """
        n = self.n_arms
        ctrls = list(controller) if not callable(controller) else \
            [controller(s) for s in self.slices]
        if len(ctrls) != len(self.shards):
            raise ValueError(f"need one controller per shard ({len(self.shards)}), got "
                             f"{len(ctrls)}")
        if not (isinstance(reference, np.ndarray) or hasattr(reference, "sample")):
            reference = list(reference)

        def one(i: int) -> Trajectory:
            sl, plant = self.slices[i], self.shards[i]
            events = [(t, _split_per_arm(np.asarray(kg, dtype=float) if np.ndim(kg) else kg,
                                         sl, n)) for t, kg in payload_events]
            try:
                return plant.run(ctrls[i], _split_reference(reference, sl, n), events,
                                 _split_per_arm(faults, sl, n), _split_per_arm(seed, sl, n))
            except DivergenceError as exc:
                if len(self.shards) == 1:
                    raise
                arms = f"arm {sl.start}" if sl.stop - sl.start == 1 else \
                    f"arms {sl.start}..{sl.stop - 1}"
                raise DivergenceError(f"in the shard of {arms}: {exc}") from None

        workers = min(self.threads, len(self.shards))
        if workers == 1:
            trajs = [one(i) for i in range(len(self.shards))]
        else:
            with ThreadPoolExecutor(workers, thread_name_prefix="armsim-shard") as pool:
                trajs = list(pool.map(one, range(len(self.shards))))
        if len(trajs) == 1:
            return trajs[0]
        return Trajectory(trajs[0].time_s, {c: np.concatenate([t.columns[c] for t in trajs],
                                                              axis=1)
                                            for c in trajs[0].columns})
