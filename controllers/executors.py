"""Where sweep points run: a local process pool (default) or a Ray cluster.

A sweep point is a pure function of its small, JSON-able spec (config and seed); it writes
its large artefacts (checkpoints, trajectories) into the results folder itself and returns a
small record. Records stream back as points finish, in completion order.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait


def _init_worker() -> None:
    # tiny networks train fastest on one thread; one process per core
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


class PointFailed(RuntimeError):
    """A point raised in its worker (after its retry)."""

    def __init__(self, spec: dict, error: BaseException) -> None:
        super().__init__(f"point {spec} failed: {type(error).__name__}: {error}")
        self.spec, self.error = spec, error


class LocalExecutor:
    """``jobs`` worker processes (1 runs in this process, which keeps tracebacks simple)."""

    name = "local"

    def __init__(self, jobs: int = 1) -> None:
        self.jobs = max(1, int(jobs))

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
        with ProcessPoolExecutor(self.jobs, initializer=_init_worker) as pool:
            pending: dict[Future, tuple[dict, int]] = {
                pool.submit(fn, s): (s, 0) for s in specs}
            try:
                while pending:
                    done, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        spec, tries = pending.pop(fut)
                        try:
                            yield spec, fut.result()
                        except KeyboardInterrupt:
                            raise
                        except Exception as exc:  # noqa: BLE001 - reported, then retried
                            if tries < retries:
                                pending[pool.submit(fn, spec)] = (spec, tries + 1)
                            else:
                                yield spec, PointFailed(spec, exc)
            except BaseException:
                for fut in pending:
                    fut.cancel()
                pool.shutdown(wait=False, cancel_futures=True)
                raise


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


def make_executor(name: str = "local", jobs: int = 1, **kwargs):
    if name == "local":
        return LocalExecutor(jobs)
    raise ValueError(f"unknown executor {name!r}; allowed: local")
