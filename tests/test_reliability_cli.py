"""Scripts end to end under faults: the fault-scenario evaluation, Ctrl-C during training,
results folders that are never silently overwritten, an MJCF given on the command line."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

from armsim.experiments import cli
from armsim.model import MODEL_DIR

ROOT = Path(__file__).resolve().parent.parent


def trajectory(folder: Path) -> dict[str, list[float]]:
    with (folder / "trajectory.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    return {k: [float(r[k]) for r in rows] for k in rows[0]}


def call(name: str, argv: list) -> int:
    return cli.run([str(a) for a in argv], f"{name}.py")


def test_eval_faults_default_scenarios_short_run(tmp_path, capsys):
    out = tmp_path / "faults"
    assert call("eval_faults", ["--duration", "2.5", "--step-time", "0.2", "--out", out]) == 0
    rows = json.loads((out / "fault_response.json").read_text())
    scenarios = {r["scenario"] for r in rows}
    assert scenarios == {"none", "sensor_noise", "encoder_dropout", "supply_sag",
                         "torque_impulse", "payload_change"}
    assert {r["controller"] for r in rows} == {"pid", "ann-mrc"}
    for r in rows:
        assert set(r) >= {"peak_deviation_rad", "recovery_time_s", "steady_state_error_rad",
                          "rides_through", "fault_start_s"}
        if r["scenario"] == "none":
            assert r["peak_deviation_rad"] == 0.0 and r["recovery_time_s"] == 0.0
        else:
            assert r["peak_deviation_rad"] > 0.0
    for name in ("fault_response.md", "fault_response.csv", "fault_response.png",
                 "manifest.json"):
        assert (out / name).is_file(), name
    man = json.loads((out / "manifest.json").read_text())
    assert man["config"]["scenarios"]["supply_sag"][0]["kind"] == "supply_sag"
    assert "| encoder_dropout | pid |" in capsys.readouterr().out


def test_eval_faults_one_scenario_per_flag(tmp_path):
    out = tmp_path / "f"
    assert call("eval_faults", ["--controllers", "pid", "--duration", "1.5", "--step-time",
                                "0.2", "--torque-impulse", "0.8:0.05:3", "--torque-impulse",
                                "1.0:0.05:-3", "--supply-sag", "0.2:0.5:1", "--out", out]) == 0
    rows = json.loads((out / "fault_response.json").read_text())
    assert [r["scenario"] for r in rows] == ["none", "supply_sag_1", "torque_impulse_2",
                                             "torque_impulse_3"]  # in the flags' group order


def test_eval_step_with_a_fault_and_existing_output_rules(tmp_path):
    out = tmp_path / "s"
    argv = ["--controllers", "pid", "--step-duration", "1", "--random-duration", "1",
            "--no-video", "--torque-impulse", "0.6:0.05:2", "--out", out]
    assert call("eval_step", argv) == 0
    man = json.loads((out / "manifest.json").read_text())
    assert man["config"]["base"]["faults"][0]["kind"] == "torque_impulse"
    assert call("eval_step", argv) == 2  # holds files now
    assert call("eval_step", [*argv, "--overwrite"]) == 0


def test_run_arm_refuses_a_full_folder_but_allows_an_empty_one(tmp_path):
    base = ["--controller", "voltage", "--voltage", "2", "--duration", "0.2", "--step-time", "0",
            "--no-video"]
    assert call("run_arm", [*base, "--out", tmp_path]) == 0  # exists, empty: allowed
    before = (tmp_path / "trajectory.csv").read_bytes()
    assert call("run_arm", [*base, "--voltage", "4", "--out", tmp_path]) == 2
    assert (tmp_path / "trajectory.csv").read_bytes() == before
    assert call("run_arm", [*base, "--voltage", "4", "--out", tmp_path, "--overwrite"]) == 0
    assert (tmp_path / "trajectory.csv").read_bytes() != before
    assert not list(tmp_path.glob(".*.tmp"))


def test_run_arm_with_faults_and_an_mjcf_of_its_own(tmp_path):
    """The MJCF given is the one simulated (its gravity differs), and every fault and the
    payload change reach the run."""
    mj = tmp_path / "model"
    mj.mkdir()
    shutil.copy(MODEL_DIR / "arm.xml", mj / "arm.xml")
    scene = (MODEL_DIR / "scene.xml").read_text().replace('gravity="0 0 -9.81"',
                                                           'gravity="0 0 -3.0"')
    (mj / "scene.xml").write_text(scene)
    faults = ["--supply-sag", "0.5:0.2:1", "--encoder-dropout", "0.6:0.1", "--noise-burst",
              "0.1:0.2:0.01", "--torque-impulse", "0.8:0.02:1"]
    common = ["--duration", "1", "--no-video", "--step-time", "0.1"]
    assert call("run_arm", [*common, "--out", tmp_path / "plain"]) == 0
    assert call("run_arm", [*common, "--model", mj / "scene.xml", "--out",
                            tmp_path / "mj"]) == 0
    out = tmp_path / "o"
    assert call("run_arm", [*common, "--model", mj / "scene.xml", *faults,
                            "--payload-change", "0.9:1", "--out", out]) == 0
    man = json.loads((out / "manifest.json").read_text())
    assert man["config"]["model_xml"] == str(mj / "scene.xml")
    assert [f["kind"] for f in man["config"]["faults"]] == [
        "sensor_noise", "encoder_dropout", "supply_sag", "torque_impulse"]
    plain, own, faulty = (trajectory(tmp_path / n) for n in ("plain", "mj", "o"))
    # lower gravity: the same PID holds the step with less current, on average over the
    # run's last 0.3 s (one sample is not enough: the arm still moves at 1 s, and the
    # gearbox's static band lets the current sit anywhere in [eta, 1/eta] of the load's)
    def late_mean(tr):
        late = [i for ti, i in zip(tr["time_s"], tr["current_a"], strict=True) if ti >= 0.7]
        return sum(late) / len(late)

    assert abs(late_mean(own)) < 0.5 * abs(late_mean(plain))
    t = faulty["time_s"]
    assert all(p == 0.5 for ti, p in zip(t, faulty["payload_kg"], strict=True) if ti < 0.9)
    assert all(p == 1.0 for ti, p in zip(t, faulty["payload_kg"], strict=True) if ti >= 0.9)
    sag = [abs(v) for ti, v in zip(t, faulty["voltage_v"], strict=True) if 0.5 <= ti < 0.7]
    assert max(sag) <= 1.0 + 1e-9  # the sag to 1 V
    assert faulty["angle_rad"] != own["angle_rad"]


def test_run_arm_divergence_exits_1_with_one_line(tmp_path, capsys):
    code = call("run_arm", ["--duration", "1", "--no-video", "--torque-impulse", "0.5:0.2:900",
                            "--out", tmp_path / "d"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1
    assert "simulation diverged at t = 0.5" in err[0] and "Traceback" not in err[0]


def test_train_ann_mrc_sigint_exits_130_and_writes_no_checkpoint(tmp_path):
    """Stopped once the identification data are written (it holds there, provably still
    running): exit 130, one line, no results folder, no checkpoint."""
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, str(ROOT / "scripts" / "train_ann_mrc.py"), "--episodes", "2",
         "--plant-epochs", "1", "--plant-rollout-epochs", "0", "--quiet", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
             "ARMSIM_HOLD_AT": "identified"})
    assert "holding at identified" in proc.stderr.readline()
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert "interrupted" in lines[0] and "no results folder was written" in lines[0]
    assert not out.exists() and not list(tmp_path.iterdir())


def test_every_command_explains_itself(armsim_run):
    """``--help`` of every script and subcommand prints its usage and exits 0 (a help text
    argparse cannot format, e.g. a bare ``%``, fails here, not in a user's hands)."""
    from armsim.experiments.cli import COMMANDS, SCRIPTS

    lines = [(script, []) for script in SCRIPTS] + [("armsim", [c]) for c in COMMANDS]
    lines += [("armsim", ["eval", w]) for w in ("step", "load", "faults", "adaptation")]
    lines += [("armsim", ["train", w]) for w in ("ann", "ann-adaptive", "ann-mrc", "rl")]
    for prog, argv in lines:
        code, out, err = armsim_run(prog, *argv, "--help")
        assert code == 0 and out.startswith("usage:") and not err, (prog, argv, err)


def test_a_spawned_worker_importing_a_script_runs_no_command(capsys, monkeypatch):
    """multiprocessing's spawn start method imports the main script again in each worker (as
    ``__mp_main__``): every script shim must then only define, not run its command (without
    the guard, the bench's worker processes each ran the bench again)."""
    import runpy

    from armsim.experiments.cli import SCRIPTS

    monkeypatch.setattr(sys, "argv", ["x.py", "--help"])
    for script in SCRIPTS:
        runpy.run_path(str(ROOT / "scripts" / script), run_name="__mp_main__")
        assert capsys.readouterr() == ("", ""), script
