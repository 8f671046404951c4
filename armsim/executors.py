"""Where points run: a local process pool (default) or a Ray cluster.

A point is a pure function of its spec: a sweep point (config and seed: it writes its large
artefacts into the results folder itself and returns a small record), a scoreboard
controller (``armsim.experiments.scoreboard.board_point``) or a group of a population's
candidates (``armsim.training.population``). Records stream back as points finish, in
completion order; the callers put them back in their order, so the numbers never depend on
where or how many at a time the points ran.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from armsim.resources import die_with_parent


def _init_worker(parent_pid: int | None = None) -> None:
    # tiny networks train fastest on one thread; one process per core
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if parent_pid is not None:  # a pool worker: it must never outlive its parent
        die_with_parent(parent_pid)
        # The parent decides what a Ctrl-C means (it stops its workers with SIGTERM); a
        # SIGTERM unwinds the point (its temporary files are removed), then the worker exits.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, _stop_worker)
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass




class _WorkerStopped(BaseException):
    """SIGTERM in a pool worker: unwinds the point it runs (finally blocks, temp files)."""


_in_point = False


def _stop_worker(signum, frame) -> None:
    from armsim.io import defer_signal

    if defer_signal(signum):  # a temporary file is being made: stop once it is known
        return
    if _in_point:
        raise _WorkerStopped()
    os._exit(128 + signum)  # idle: nothing to clean up


def _run_point(fn: Callable[[dict], dict], spec: dict) -> dict:
    """``fn(spec)`` in a pool worker; a SIGTERM ends the worker once the point has unwound."""
    global _in_point
    _in_point = True
    try:
        return fn(spec)
    except _WorkerStopped:
        os._exit(128 + signal.SIGTERM)
    finally:
        _in_point = False


def _stop_pool(pool: ProcessPoolExecutor, grace_s: float = 10.0) -> None:
    """Stop a pool now: SIGTERM every worker (each removes its temporary files and exits),
    wait for them (SIGKILL after ``grace_s``), so that no worker outlives this call and no
    point writes anything afterwards. (Futures are not cancelled here: the pool's manager
    thread fails them itself once it sees its workers gone, and cancelling them first makes
    it raise InvalidStateError.)"""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for p in procs:
        if p.is_alive():
            p.terminate()
    deadline = time.monotonic() + grace_s
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
        if p.is_alive():
            p.kill()
            p.join(5.0)
    pool.shutdown(wait=True)


class PointFailed(RuntimeError):
    """A point raised in its worker (after its retry)."""

    def __init__(self, spec: dict, error: BaseException) -> None:
        super().__init__(f"point {spec} failed: {type(error).__name__}: {error}")
        self.spec, self.error = spec, error


class LocalExecutor:
    """``jobs`` worker processes (1 runs in this process, which keeps tracebacks simple).
    ``persistent``: the workers live from the first :meth:`run` to :meth:`shutdown` (what a
    worker caches between points, such as a population's plants, is kept); otherwise each
    :meth:`run` has a pool of its own."""

    name = "local"

    def __init__(self, jobs: int = 1, persistent: bool = False) -> None:
        self.jobs = max(1, int(jobs))
        self.persistent = persistent
        self._pool: ProcessPoolExecutor | None = None

    def shutdown(self) -> None:
        """Stop the persistent workers (if any)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def run(self, fn: Callable[[dict], dict], specs: Iterable[dict], retries: int = 1
            ) -> Iterator[tuple[dict, dict | PointFailed]]:
        """Yield (spec, record) as points finish; a point that fails ``retries + 1`` times
        yields (spec, PointFailed) and the others go on."""
        specs = list(specs)
        if self.jobs == 1:
            _init_worker()  # the same thread count as a worker: the same numbers
            for spec in specs:
                yield spec, _attempt_serial(fn, spec, retries)
            return
        pending = [(s, 0) for s in specs]
        while pending:
            # A worker that dies (killed, out of memory) breaks the whole pool: every point
            # still in it is charged one try and resubmitted to a fresh pool.
            pending = yield from self._pool_round(fn, pending, retries)

    def _pool_round(self, fn, queue, retries):
        retry, broke = [], False
        pool = self._pool or ProcessPoolExecutor(self.jobs, initializer=_init_worker,
                                                 initargs=(os.getpid(),))
        self._pool = pool if self.persistent else None
        futures: dict[Future, tuple[dict, int]] = {}
        try:
            for s, t in queue:
                futures[pool.submit(_run_point, fn, s)] = (s, t)
            while futures:
                done, _ = wait(futures, return_when=FIRST_COMPLETED)
                for fut in done:
                    spec, tries = futures.pop(fut)
                    try:
                        yield spec, fut.result()
                        continue
                    except BrokenProcessPool as exc:
                        error: Exception = exc
                        broken = broke = True
                    except Exception as exc:  # noqa: BLE001 - reported, then retried
                        error, broken = exc, False
                    if tries >= retries:
                        yield spec, PointFailed(spec, error)
                    elif broken:
                        retry.append((spec, tries + 1))
                    else:
                        futures[pool.submit(_run_point, fn, spec)] = (spec, tries + 1)
        except BaseException:  # Ctrl-C, SIGTERM, or the caller stopped the generator
            self._pool = None
            _stop_pool(pool)
            raise
        if broke or not self.persistent:  # a broken pool is never used again
            self._pool = None
            pool.shutdown(wait=True)
        return retry


def _attempt_serial(fn, spec: dict, retries: int):
    for tries in range(retries + 1):
        try:
            return fn(spec)
        except KeyboardInterrupt:
            raise
        except Exception as exc:  # noqa: BLE001
            if tries == retries:
                return PointFailed(spec, exc)
    raise AssertionError("unreachable")


class RayExecutor:
    """Points as Ray tasks, on a running cluster (``address``: "auto" or "HOST:PORT") or, with
    no address, on a local Ray instance started here with ``jobs`` CPUs. Only the specs and
    the small records travel through Ray; the points write their files into the results
    folder, which must be a path every node sees (a shared file system)."""

    name = "ray"

    def __init__(self, jobs: int = 1, address: str | None = None) -> None:
        try:
            import ray
        except ImportError:
            from armsim.errors import UserError

            raise UserError("--executor ray needs Ray: pip install -e '.[ray]'") from None
        self.ray, self.jobs, self.address = ray, max(1, int(jobs)), address
        self.started = False  # whether this executor started Ray (and so shuts it down)

    def start(self) -> None:
        """Connect to the cluster (or start the local instance) now, so that an address that
        does not answer is reported before any file is touched.

        Raises:
            UserError: the cluster cannot be reached (one line).
        """
        ray = self.ray
        if ray.is_initialized():  # a session of the caller's: used, and left running
            return
        self.started = True
        try:
            if self.address:  # the cluster's workers: one thread each (_init_worker: torch)
                ray.init(address=self.address, log_to_driver=False,
                         runtime_env={"env_vars": {"OMP_NUM_THREADS": "1"}})
            else:  # a local instance's workers inherit this process's environment; no
                # runtime_env (it costs a few seconds of setup before the first task)
                ray.init(num_cpus=self.jobs, include_dashboard=False, log_to_driver=False)
        except (ConnectionError, RuntimeError, ValueError, TimeoutError) as exc:
            from armsim.errors import UserError, cut

            where = f"the Ray cluster at {cut(self.address, 80)}" if self.address else \
                "a local Ray instance"
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise UserError(f"--executor ray: cannot start or reach {where}: "
                            f"{cut(first, 200)}") from None

    _start = start

    def run(self, fn: Callable[[dict], dict], specs: Iterable[dict], retries: int = 1
            ) -> Iterator[tuple[dict, dict | PointFailed]]:
        ray = self.ray
        self._start()
        task = ray.remote(num_cpus=1, max_retries=0)(_ray_call)
        pending = {task.remote(fn, s): (s, 0) for s in specs}
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                ref = done[0]
                spec, tries = pending.pop(ref)
                try:
                    yield spec, ray.get(ref)
                except (ray.exceptions.RayTaskError, ray.exceptions.RayError) as exc:
                    if tries < retries:  # a raised error or a dead worker: one more try
                        pending[task.remote(fn, spec)] = (spec, tries + 1)
                    else:
                        yield spec, PointFailed(spec, exc)
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise

    def shutdown(self) -> None:
        if self.started and self.ray.is_initialized():
            self.ray.shutdown()
            self.started = False


def _ray_call(fn, spec):
    _init_worker()
    return fn(spec)


EXECUTORS = ("local", "ray")


def make_executor(name: str = "local", jobs: int = 1, address: str | None = None,
                  persistent: bool = False):
    """``local`` (a process pool of ``jobs``; ``persistent``: kept until ``shutdown``) or
    ``ray`` (see :class:`RayExecutor`)."""
    if name == "local":
        return LocalExecutor(jobs, persistent)
    if name == "ray":
        return RayExecutor(jobs, address)
    raise ValueError(f"unknown executor {name!r}; allowed: {', '.join(EXECUTORS)}")
