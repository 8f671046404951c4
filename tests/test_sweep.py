"""The network-size sweep on a tiny scenario: files, resume, and SIGINT losing nothing."""

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.xdist_group("sweep")

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "scripts" / "sweep_network_size.py"
TINY = ["--hidden", "2", "4", "--epochs", "4", "--seeds", "2", "--sequences", "8",
        "--episodes", "4", "--plant-epochs", "2", "--plant-rollout-epochs", "1", "--quiet"]


def sweep(out, *extra, jobs=1):
    """The sweep command in this process (its pool workers, with jobs > 1, are processes)."""
    import contextlib
    import io
    from types import SimpleNamespace

    from armsim.experiments import cli

    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = cli.run([*TINY, "--jobs", str(jobs), "--out", str(out), *map(str, extra)],
                       "sweep_network_size.py")
    return SimpleNamespace(returncode=code, stdout=stdout.getvalue(), stderr=stderr.getvalue())


def mses(out: Path) -> dict:
    rows = json.loads((out / "points.json").read_text())
    return {(r["hidden"], r["seed"]): (r["plant_model_mse"], r["mujoco_reference_model_mse"])
            for r in rows}


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "ref"
    p = sweep(out, jobs=2)
    assert p.returncode == 0, p.stderr
    return out, p


def test_sweep_writes_table_points_and_plot(reference_run):
    out, p = reference_run
    for name in ("table2.md", "table2.csv", "table2.json", "table2.png", "points.csv",
                 "manifest.json", "sweep_config.json"):
        assert (out / name).is_file(), name
    table = json.loads((out / "table2.json").read_text())
    assert [r["network size"] for r in table] == [2, 4]
    assert all(r["seeds"] == 2 for r in table)
    for pm, mj in mses(out).values():
        assert pm > 0 and mj > 0
    assert "| network size | epochs |" in p.stdout
    for h in (2, 4):
        for s in (0, 1):
            assert (out / "points" / f"h{h}-s{s}" / "controller.json").is_file()


def test_rerun_skips_finished_points(reference_run):
    out, _ = reference_run
    before = {p: p.stat().st_mtime_ns for p in out.glob("points/*/result.json")}
    p = sweep(out)
    assert p.returncode == 0, p.stderr
    assert "4 already finished" in p.stdout
    assert before == {p: p.stat().st_mtime_ns for p in out.glob("points/*/result.json")}


def test_other_settings_in_the_same_folder_are_refused(reference_run):
    out, _ = reference_run
    p = sweep(out, "--epochs", "5")
    assert p.returncode == 2
    assert "other settings (epochs)" in p.stderr and "Traceback" not in p.stderr
    assert (out / "table2.md").is_file()  # the finished sweep is untouched


@pytest.mark.slow
def test_sigint_keeps_finished_points_and_resume_gives_the_same_results(tmp_path,
                                                                        reference_run):
    """Stopped once the first plant model is identified (it holds there, every controller
    point still to come): exit 130, no results folder, the finished work kept for the rerun,
    which skips it, trains the rest and gets the numbers of the uninterrupted run."""
    ref_out, _ = reference_run
    out = tmp_path / "interrupted"
    proc = subprocess.Popen([sys.executable, str(SCRIPT), *TINY, "--jobs", "2", "--out",
                             str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "ARMSIM_HOLD_AT": "plant identified"})
    assert "holding at plant identified" in proc.stderr.readline()
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    partial = tmp_path / ".interrupted.partial"
    plants = list(partial.glob("plants/*/plant.json"))
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert not out.exists() and plants and not list(partial.glob("points/*/result.json"))
    assert not list(partial.rglob("*.tmp"))  # no half-written files
    p = sweep(out)
    assert p.returncode == 0, p.stderr
    assert f"{2 - len(plants)} plant model(s) to identify" in p.stdout
    assert mses(out) == mses(ref_out)


@pytest.mark.slow
def test_ray_executor_gives_the_same_table(tmp_path, reference_run, ray_session):
    ref_out, _ = reference_run
    out = tmp_path / "ray"
    p = sweep(out, "--executor", "ray", jobs=2)
    assert p.returncode == 0, p.stderr
    assert mses(out) == mses(ref_out)
    assert (out / "table2.md").read_text() == (ref_out / "table2.md").read_text()


@pytest.mark.slow
def test_a_damaged_result_is_run_again_on_resume(tmp_path, reference_run):
    """A truncated result.json (a disk that filled, a hand edit) is not a finished point: the
    rerun computes it again, to the same numbers, and the table is whole."""
    ref_out, _ = reference_run
    out = tmp_path / "copy"
    shutil.copytree(ref_out, out)
    damaged = out / "points" / "h4-s1" / "result.json"
    damaged.write_text(damaged.read_text()[:40])
    p = sweep(out)
    assert p.returncode == 0, p.stderr
    assert "3 already finished" in p.stdout
    json.loads(damaged.read_text())
    assert mses(out) == mses(ref_out)


def test_a_lost_point_is_retrained_alone_with_the_numbers_of_its_group(reference_run, tmp_path):
    """Resume point by point: a point whose result is gone trains again, alone now (in the
    reference run it trained in a group of two), and gets its numbers back to the bit."""
    import shutil

    ref_out, _ = reference_run
    out = tmp_path / "resumed"
    shutil.copytree(ref_out, out)
    (out / "points" / "h4-s1" / "result.json").unlink()
    kept = {p: p.stat().st_mtime_ns for p in out.glob("points/*/result.json")}
    p = sweep(out)
    assert p.returncode == 0, p.stderr
    assert "3 already finished" in p.stdout and "1 batched training group" in p.stdout
    assert kept == {p: p.stat().st_mtime_ns for p in kept}
    assert mses(out) == mses(ref_out)
    trained_with = json.loads((out / "points" / "h4-s1" / "result.json").read_text())
    assert trained_with["trained_with"] == [[4, 1]]
