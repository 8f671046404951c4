"""Executors: local pool and Ray give the same records; a killed worker is retried once; a
point that keeps failing is reported with its config and loses no other point."""

import os
import sys
from pathlib import Path

import pytest

from armsim.executors import LocalExecutor, PointFailed, make_executor


def square(spec: dict) -> dict:
    return {"x": spec["x"], "y": spec["x"] ** 2}


def crash_once(spec: dict) -> dict:
    """Kills its worker process the first time it sees a point (a marker file remembers)."""
    marker = Path(spec["dir"]) / f"seen-{spec['x']}"
    if spec["x"] == 2 and not marker.exists():
        marker.write_text("")
        os._exit(1)  # the worker dies, as on OOM or kill -9
    return square(spec)


def always_fails(spec: dict) -> dict:
    if spec["x"] == 1:
        raise ValueError("bad point")
    return square(spec)


def pid_of(spec: dict) -> dict:
    return {"x": spec["x"], "pid": os.getpid()}


def _results(executor, fn, specs):
    return {s["x"]: r for s, r in executor.run(fn, specs)}


def test_local_pool_retries_a_killed_worker(tmp_path):
    specs = [{"x": x, "dir": str(tmp_path)} for x in range(4)]
    out = _results(LocalExecutor(2), crash_once, specs)
    assert {x: r["y"] for x, r in out.items()} == {0: 0, 1: 1, 2: 4, 3: 9}
    assert (tmp_path / "seen-2").exists()  # it did die once


@pytest.mark.parametrize("jobs", [1, 2])
def test_failing_point_is_reported_and_others_finish(jobs):
    out = _results(LocalExecutor(jobs), always_fails, [{"x": x} for x in range(3)])
    assert isinstance(out[1], PointFailed) and "{'x': 1}" in str(out[1])
    assert out[0]["y"] == 0 and out[2]["y"] == 4


@pytest.mark.slow
def test_a_persistent_pool_keeps_its_workers_between_runs():
    ex = LocalExecutor(2, persistent=True)
    try:
        first = {r["pid"] for r in _results(ex, pid_of, [{"x": x} for x in range(4)]).values()}
        again = {r["pid"] for r in _results(ex, pid_of, [{"x": x} for x in range(4)]).values()}
        # the same two workers serve both runs (either may take all of a run's points)
        assert len(first | again) <= 2 and os.getpid() not in first | again
    finally:
        ex.shutdown()
    other = LocalExecutor(2)  # not persistent: a pool per run
    one = {r["pid"] for r in _results(other, pid_of, [{"x": x} for x in range(2)]).values()}
    two = {r["pid"] for r in _results(other, pid_of, [{"x": x} for x in range(2)]).values()}
    assert not one & two


def test_unknown_executor():
    with pytest.raises(ValueError, match="allowed: local, ray"):
        make_executor("slurm")


ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install -e '.[ray]')")


@pytest.fixture(scope="module")
def ray_executor(ray_session):
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    ex = make_executor("ray", jobs=2)
    yield ex
    ex.shutdown()  # leaves the shared session running


@pytest.mark.slow  # a local Ray instance: its processes start in seconds
@pytest.mark.xdist_group("sweep")
def test_an_executor_leaves_a_session_it_did_not_start(ray_session):
    ex = make_executor("ray", jobs=2)
    ex.start()
    ex.shutdown()
    assert ray_session.is_initialized()


@pytest.mark.slow  # a local Ray instance: its processes start in seconds
@pytest.mark.xdist_group("sweep")
def test_ray_gives_the_local_records(ray_executor):
    specs = [{"x": x} for x in range(5)]
    assert _results(ray_executor, square, specs) == _results(LocalExecutor(2), square, specs)


@pytest.mark.slow  # a local Ray instance: its processes start in seconds
@pytest.mark.xdist_group("sweep")
def test_ray_retries_a_killed_worker(ray_executor, tmp_path):
    specs = [{"x": x, "dir": str(tmp_path)} for x in range(4)]
    out = _results(ray_executor, crash_once, specs)
    assert {x: r["y"] for x, r in out.items()} == {0: 0, 1: 1, 2: 4, 3: 9}
    assert (tmp_path / "seen-2").exists()


@pytest.mark.slow  # a local Ray instance: its processes start in seconds
@pytest.mark.xdist_group("sweep")
def test_ray_reports_a_failing_point(ray_executor):
    out = _results(ray_executor, always_fails, [{"x": x} for x in range(3)])
    assert isinstance(out[1], PointFailed) and out[0]["y"] == 0 and out[2]["y"] == 4
