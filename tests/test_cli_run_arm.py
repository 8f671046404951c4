"""scripts/run_arm.py end to end, and its bad inputs (exit 2, one line, no traceback)."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "scripts" / "run_arm.py"
HEADER = "time_s,reference_rad,angle_rad,velocity_rad_s,voltage_v,current_a,torque_nm,payload_kg"


def run(*args, cwd=None):
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True,
                          text=True, cwd=cwd or ROOT, env=env, timeout=300)


@pytest.mark.slow
def test_pid_run_writes_five_files_and_a_decodable_video(tmp_path):
    import imageio.v2 as imageio

    out = tmp_path / "run"
    p = run("--controller", "pid", "--payload", "0.5", "--duration", "1.5", "--fps", "20",
            "--width", "320", "--height", "240", "--out", out)
    assert p.returncode == 0, p.stderr
    assert "| Overshoot |" in p.stdout and "ReferenceModelMSE" in p.stdout
    names = {"trajectory.csv", "metrics.json", "response.png", "arm.mp4", "manifest.json"}
    assert names <= {f.name for f in out.iterdir()}
    with (out / "trajectory.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert ",".join(rows[0]) == HEADER
    assert len(rows) - 1 == 1500
    reader = imageio.get_reader(out / "arm.mp4")
    frames = [f for f in reader]
    assert len(frames) == 30  # 1.5 s at 20 frames/s
    assert frames[0].shape == (240, 320, 3)
    assert frames[10].mean() > 20  # not a black frame
    metrics = json.loads((out / "metrics.json").read_text())
    assert 0 < metrics["PeakCurrent"] <= 10.0 and metrics["PeakVoltage"] <= 24.0
    man = json.loads((out / "manifest.json").read_text())
    assert man["config"]["motor"]["resistance_ohm"] == 0.299
    assert man["derived"]["gravity_moment_at_payload_nm"] > 0
    assert man["versions"]["mujoco"] and man["git_commit"]


def test_voltage_controller_and_payload_change_without_video(tmp_path, armsim_run):
    code, _, err = armsim_run("run_arm.py", "--controller", "voltage", "--voltage", "3",
                              "--duration", "0.5", "--no-video", "--step-time", "0",
                              "--payload-change", "0.25:1.0", "--out", tmp_path)
    assert code == 0, err
    with (tmp_path / "trajectory.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert float(rows[0]["payload_kg"]) == 0.5 and float(rows[-1]["payload_kg"]) == 1.0
    assert not (tmp_path / "arm.mp4").exists()


def test_config_file_sets_the_motor_and_flags_override_it(tmp_path, armsim_run):
    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps({"motor": {"supply_voltage_v": 12.0}, "options": {"kp": 30.0,
                                                                              "ki": 5.0},
                               "sim": {"duration_s": 0.3}, "reference": {"kind": "step",
                                                                         "time_s": 0.1}}))
    code, _, err = armsim_run("run_arm.py", "--config", cfg, "--kp", "20", "--no-video",
                              "--out", tmp_path / "o")
    assert code == 0, err
    man = json.loads((tmp_path / "o" / "manifest.json").read_text())
    assert man["config"]["motor"]["supply_voltage_v"] == 12.0
    assert man["controller"]["kp_v_per_rad"] == 20.0  # the flag wins
    assert man["controller"]["ki_v_per_rad_s"] == 5.0  # the file's, where no flag is given
    assert man["controller"]["voltage_limit_v"] == 12.0  # the configured supply
    assert man["config"]["sim"]["duration_s"] == 0.3


def _bad_cases(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    badcsv = tmp_path / "bad.csv"
    badcsv.write_text("time_s,angle\n0,1\n")
    return {
        "negative payload": (["--payload", "-1"], "--payload"),
        "nan payload": (["--payload", "nan"], "--payload"),
        "control period not a multiple": (["--control-dt", "0.0015"], "whole multiple"),
        "unknown controller": (["--controller", "lqr"], "--controller"),
        "unwritable output folder": (["--out", afile / "sub"], "not writable"),
        "csv without the column": (["--reference", badcsv], "reference_rad"),
        "bad payload change": (["--payload-change", "abc"], "T:KG"),
        "zero duration": (["--duration", "0"], "--duration"),
        "missing config": (["--config", tmp_path / "nope.json"], "not found"),
    }


@pytest.mark.parametrize("case", list(_bad_cases(Path("/tmp"))))
def test_bad_input_exits_2_with_one_line(tmp_path, case, armsim_run):
    args, needle = _bad_cases(tmp_path)[case]
    defaults = {"--duration": "1", "--out": tmp_path / "out"}
    for flag, value in defaults.items():
        if flag not in args:
            args = [*args, flag, value]
    code, out, err = armsim_run("run_arm.py", *args, "--no-video")
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and needle in lines[0]


def test_compare_runs_overlays_runs_and_recomputes_their_metric(tmp_path, armsim_run):
    """compare_runs.py on two runs: the figure and table, and each run's ReferenceModelMSE
    recomputed from its files equals the metrics.json of the run (to the CSV's 9 digits)."""
    import json

    runs = []
    for name in ("pid", "pid2dof-ff-tuned"):
        runs.append(tmp_path / name)
        code, _, err = armsim_run("run_arm.py", "--controller", name, "--duration", "2",
                                  "--no-video", "--out", runs[-1])
        assert code == 0, err
    code, out, err = armsim_run("compare_runs.py", *runs, "--out", tmp_path / "cmp")
    assert code == 0, err
    assert {p.name for p in (tmp_path / "cmp").iterdir()} == {"compare.png", "compare.md",
                                                              "manifest.json"}
    for line, run in zip(out.splitlines()[2:4], runs, strict=True):
        mse = float(line.split("|")[2])
        own = json.loads((run / "metrics.json").read_text())["ReferenceModelMSE"]
        assert mse == pytest.approx(own, rel=1e-3)
    code, _, err = armsim_run("compare_runs.py", runs[0], tmp_path, "--out", tmp_path / "x")
    assert code == 2 and "not a run folder" in err and not (tmp_path / "x").exists()
