"""Each evaluation script on a fast scenario: the real code path, then its outputs checked."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FINITE_KEYS = ("IAE", "ISE", "MSE", "ReferenceModelMSE", "PeakVoltage", "PeakCurrent")


def script(name, *args, timeout=600):
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / name), *map(str, args)],
                       capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    assert p.returncode == 0, p.stderr[-3000:]
    return p


def in_process(armsim_run, prog, *args):
    code, out, err = armsim_run(prog, *args)
    assert code == 0, err[-3000:]
    return out


def check_metric_rows(rows):
    for r in rows:
        for k in FINITE_KEYS:
            assert math.isfinite(r[k]) and r[k] >= 0, (k, r)
        assert r["PeakVoltage"] <= 24.0 + 1e-9  # the supply
        assert r["PeakCurrent"] <= 10.0 + 1e-9  # the drive's current limit


@pytest.mark.slow
def test_eval_step_scenario(tmp_path, armsim_run):
    import imageio.v2 as imageio

    out = tmp_path / "step"
    in_process(armsim_run, "eval_step.py", "--out", out, "--step-duration", "2",
               "--random-duration", "3", "--fps", "10", "--width", "320", "--height", "240")
    rows = json.loads((out / "step_metrics.json").read_text())
    assert {(r["reference"], r["controller"]) for r in rows} == {
        ("step", "pid"), ("step", "ann-mrc"), ("random", "pid"), ("random", "ann-mrc")}
    check_metric_rows(rows)
    assert (out / "step_metrics.md").read_text().startswith("### step tracking")
    assert (out / "step_metrics.csv").read_text().splitlines()[0].startswith("reference,")
    for name in ("overlay_step.png", "overlay_random.png", "manifest.json"):
        assert (out / name).stat().st_size > 0
    frames = [f for f in imageio.get_reader(out / "random_side_by_side.mp4")]  # len() is inf
    assert len(frames) == 30 and frames[0].shape == (240, 320, 3)  # two 160-wide panels


def test_eval_load_scenario(tmp_path, armsim_run):
    out = tmp_path / "load"
    in_process(armsim_run, "eval_load.py", "--out", out, "--payloads", "0", "1", "2.5",
               "--grid-duration", "2", "--change-duration", "4", "--pick-up", "1", "1.5",
               "--drop-at", "2.5", "--no-video")
    grid = json.loads((out / "payload_grid.json").read_text())
    assert [(r["controller"], r["payload_kg"]) for r in grid] == [
        ("pid", 0.0), ("pid", 1.0), ("pid", 2.5), ("ann-mrc", 0.0), ("ann-mrc", 1.0),
        ("ann-mrc", 2.5)]
    check_metric_rows(grid)
    change = json.loads((out / "payload_change.json").read_text())
    assert [(r["controller"], r["payload_to_kg"]) for r in change] == [
        ("pid", 1.5), ("pid", 0.0), ("ann-mrc", 1.5), ("ann-mrc", 0.0)]
    for r in change:
        assert 0 < r["peak_deviation_rad"] < 1.0
        assert r["recovery_time_s"] is None or 0 <= r["recovery_time_s"] <= 1.5
    assert (out / "payload_grid.png").stat().st_size > 0
    assert (out / "payload_change.png").stat().st_size > 0


def test_eval_refuses_a_folder_with_results(tmp_path, armsim_run):
    (tmp_path / "old.txt").write_text("keep me")
    code, _, err = armsim_run("eval_load.py", "--out", tmp_path, "--no-video")
    assert code == 2 and "--overwrite" in err
    assert (tmp_path / "old.txt").read_text() == "keep me"


@pytest.mark.slow
def test_reproduce_paper_smoke(tmp_path):
    out = tmp_path / "paper"
    script("reproduce_paper.py", "--smoke", "--out", out, "--jobs", "2")
    report = (out / "REPORT.md").read_text()
    for needle in ("Figure 4", "Figure 9", "Table 2", "## Load robustness", "## Commands",
                   "fig4_pid_step.png", "step/overlay_random.png", "sweep/table2.png",
                   "load/payload_grid.png", "4.34", "python scripts/eval_step.py",
                   "## The scoreboard", "## Claims", "| claim | metric | cases |",
                   "python scripts/scoreboard.py", "pid2dof-tuned"):
        assert needle in report, needle
    assert str(out) + "/step" in report  # the commands name the folder, not its temporary one
    assert ".partial" not in report
    for rel in ("fig4_pid_step.png", "step/overlay_random.png", "sweep/table2.png",
                "load/payload_grid.png", "load/payload_change.png",
                "scoreboard/scoreboard.png", "scoreboard/step_detail.png"):
        assert (out / rel).is_file(), rel
    # where the time went: every step's wall time and the arm-seconds its plants simulated
    times = {r["step"]: r for r in json.loads((out / "manifest.json").read_text())["step_times"]}
    assert set(times) == {"PID figure", "scoreboard", "step", "sweep", "load",
                          "total (steps side by side)"}
    assert times["PID figure"]["arm_seconds"] == pytest.approx(8.0)  # one arm, 8 s
    assert all(r["arm_seconds"] > 0 and r["wall_s"] > 0 for r in times.values())
    total = times.pop("total (steps side by side)")
    assert total["arm_seconds"] == pytest.approx(sum(r["arm_seconds"] for r in times.values()))
    assert "| scoreboard |" in (out / "step_times.md").read_text()
    assert not (out / "arm-steps").exists()
