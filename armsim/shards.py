"""Batched runs on every core: N arms split into shards, each a :class:`~armsim.plant.Plant`
of its own (its own MjModel and MjData), their rollouts run side by side in a thread pool.

A rollout with a built-in controller is one compiled call that holds no GIL
(``armsim.plant.rollout``: motor, encoder, controller and ``mj_step``), so the shards step
truly in parallel; the arms never interact, so each shard's rollout is computed exactly as
it would be alone. The layout depends on N only (shards of at most
``shard_arms`` arms, as equal as possible), never on the number of threads: a sharded run
gives the same bits with any ``threads`` (``tests/test_shards.py``), and a run of at most
``shard_arms`` arms is one shard, a plain ``Plant``. Each shard needs its own controller
(a vectorised one built for its arms): :meth:`ShardedPlant.run` takes a factory called with
each shard's slice of the arms.

A controller that is Python (a plug-in) holds the GIL at every control instant, which caps
the threads' speed-up (``python scripts/bench.py`` prints the scaling); for those,
``processes=True`` runs the shards in persistent worker processes instead
(:class:`ShardWorkers`): each builds its shards' plants once and runs their rollouts with no
GIL shared; the controllers travel to them pickled and
the trajectories come back the same way, a few MB per shard and run. The same shard gives
the same bits in a worker as in this process (same code, same model). Starting the workers
costs about a second (they import MuJoCo and numpy); a controller that cannot be pickled
(a class from a file loaded by path) runs in threads instead.
"""

from __future__ import annotations

import atexit
import math
import multiprocessing
import os
import pickle
import signal
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from armsim.errors import DivergenceError
from armsim.faults import Faults
from armsim.io import available_cores
from armsim.model import DEFAULT_XML
from armsim.params import ArmParams, MotorParams, ParamError, SensorParams, SimConfig
from armsim.plant import Plant, _per_arm, arm_count
from armsim.resources import die_with_parent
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
        threads: threads (or processes) to run the shards in (default: the available cores);
            the results do not depend on it.
        shard_arms: the most arms in one shard (one MuJoCo model).
        processes: run the shards in persistent worker processes (:class:`ShardWorkers`)
            instead of threads; the results do not depend on it either.
    """

    def __init__(self, arm: ArmParams | Sequence[ArmParams] | None = None,
                 motor: MotorParams | Sequence[MotorParams] | None = None,
                 sensor: SensorParams | Sequence[SensorParams] | None = None,
                 config: SimConfig | None = None, xml_path: Path | str = DEFAULT_XML, *,
                 n_arms: int | None = None, seeds: Sequence[int] | None = None,
                 threads: int | None = None, shard_arms: int = SHARD_ARMS,
                 processes: bool = False) -> None:
        self.config = config or SimConfig()
        n, seeds = arm_count(arm, motor, sensor, n_arms, self.config, seeds)
        if threads is not None and not (isinstance(threads, int) and threads >= 1):
            raise ParamError(f"threads must be an integer >= 1, got {threads!r}")
        self.n_arms = n
        arms = _per_arm(arm or ArmParams(), n, ArmParams, "ArmParams")
        motors = _per_arm(motor or MotorParams(), n, MotorParams, "MotorParams")
        sensors = _per_arm(sensor or SensorParams(), n, SensorParams, "SensorParams")
        self.slices = shard_slices(n, shard_arms)
        specs = [(arms[s], motors[s], sensors[s], self.config, str(xml_path), s.stop - s.start,
                  seeds[s]) for s in self.slices]
        self.shards = [Plant(a, m, se, c, x, n_arms=k, seeds=sd)
                       for a, m, se, c, x, k, sd in specs]
        self.threads = available_cores() if threads is None else threads
        workers = min(self.threads, len(self.shards))
        self.workers = ShardWorkers(specs, workers) if processes and workers > 1 else None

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
        tasks = None
        if self.workers is not None:
            tasks = [(ctrls[i], _split_reference(reference, sl, n),
                      [(t, _split_per_arm(np.asarray(kg, dtype=float) if np.ndim(kg) else kg,
                                          sl, n)) for t, kg in payload_events],
                      _split_per_arm(faults, sl, n), _split_per_arm(seed, sl, n))
                     for i, sl in enumerate(self.slices)]
            try:
                tasks = [pickle.dumps(t, pickle.HIGHEST_PROTOCOL) for t in tasks]
            except (pickle.PicklingError, AttributeError, TypeError):
                tasks = None  # e.g. a controller class from a file: run it in threads
        self.ran_in = "processes" if tasks is not None else "threads"
        if tasks is not None:
            trajs = self.workers.run(tasks, self.slices)
        elif workers == 1:
            trajs = [one(i) for i in range(len(self.shards))]
        else:
            with ThreadPoolExecutor(workers, thread_name_prefix="armsim-shard") as pool:
                trajs = list(pool.map(one, range(len(self.shards))))
        if len(trajs) == 1:
            return trajs[0]
        return Trajectory(trajs[0].time_s, {c: np.concatenate([t.columns[c] for t in trajs],
                                                              axis=1)
                                            for c in trajs[0].columns})

    def close(self) -> None:
        """Stop the worker processes (if any); the plant still runs, in threads."""
        if self.workers is not None:
            self.workers.close()
            self.workers = None


def _serve(conn, specs: dict, parent_pid: int) -> None:
    """A worker process: build the plants of its shards, then run rollouts until told to
    stop (None) or its parent is gone."""
    die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides what a Ctrl-C means
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    plants = {i: Plant(a, m, se, c, x, n_arms=k, seeds=sd)
              for i, (a, m, se, c, x, k, sd) in specs.items()}
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        if msg is None:
            return
        i, task = msg
        try:
            traj = plants[i].run(*pickle.loads(task))
            conn.send(("ok", traj.time_s, traj.columns))
        except Exception as exc:  # noqa: BLE001 - sent back and raised in the parent
            conn.send(("error", exc))


class ShardWorkers:
    """Persistent worker processes for the shards of a :class:`ShardedPlant`: shard i lives
    in worker i mod ``workers`` (built once), and :meth:`run` sends each its rollouts. The
    workers are started with ``spawn`` (no copy of this process's MuJoCo or thread state),
    die with their parent (PR_SET_PDEATHSIG) and are stopped at exit or by :meth:`close`."""

    def __init__(self, specs: list[tuple], workers: int) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._assign = [i % workers for i in range(len(specs))]
        self._conns, self._procs = [], []
        for w in range(workers):
            parent, child = ctx.Pipe()
            mine = {i: spec for i, spec in enumerate(specs) if self._assign[i] == w}
            proc = ctx.Process(target=_serve, args=(child, mine, os.getpid()), daemon=True,
                               name=f"armsim-shard-{w}")
            proc.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(proc)
        atexit.register(self.close)

    def run(self, tasks: list[bytes], slices: list[slice]) -> list[Trajectory]:
        """Each shard's rollout (a pickled ``Plant.run`` argument tuple), in shard order."""
        by_worker: dict[int, list[int]] = {}
        for i, w in enumerate(self._assign):
            by_worker.setdefault(w, []).append(i)
        trajs: list = [None] * len(tasks)
        error = None
        # one shard per worker at a time: send, then collect, until every shard is done
        while any(by_worker.values()):
            sent = []
            for w, queue in by_worker.items():
                if queue:
                    i = queue.pop(0)
                    self._conns[w].send((i, tasks[i]))
                    sent.append((w, i))
            for w, i in sent:
                reply = self._conns[w].recv()
                if reply[0] == "ok":
                    trajs[i] = Trajectory(reply[1], reply[2])
                elif error is None:
                    sl = slices[i]
                    error = reply[1]
                    if isinstance(error, DivergenceError) and len(slices) > 1:
                        arms = f"arm {sl.start}" if sl.stop - sl.start == 1 else \
                            f"arms {sl.start}..{sl.stop - 1}"
                        error = DivergenceError(f"in the shard of {arms}: {error}")
        if error is not None:
            raise error
        return trajs

    def close(self) -> None:
        """Stop the workers: each told to finish (up to 5 s), at once after a stopping signal
        (a worker in a rollout would finish it first)."""
        from armsim.io import signal_received

        stopping = signal_received() is not None
        for conn in self._conns:
            try:
                conn.send(None)
                conn.close()
            except OSError:
                pass
        for proc in self._procs:
            if stopping:
                proc.terminate()
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()
                proc.join()
        self._conns, self._procs = [], []
