"""No input or failure silently corrupts, loses or falsifies a result.

* Failures while writing (a full disk, a file-size limit, a quota, a video the encoder did
  not finish): exit status 1, one line naming the file, and nothing partial left: the run's
  own files are removed, a folder it created goes.
* Results folders: --overwrite leaves no stale file of the run before; two runs into one
  folder cannot both succeed; a folder is emptied only if an armsim run wrote it.
* Inputs that are fine after all: a byte-order mark, an extra actuator declared first, an
  empty MUJOCO_GL, a reader that closes the pipe early; and what must stay safe: pickles in
  a checkpoint never run, MuJoCo's bad-control warning is a failure.

Bad inputs with exit status 2 are in tests/test_bad_inputs.py, signals in
tests/test_signals.py."""

from __future__ import annotations

import csv
import errno
import importlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from armsim.experiments.cli import MARKER, output_dir, run_main
from armsim.model import MODEL_DIR

ROOT = Path(__file__).resolve().parent.parent
SHORT = ["--duration", "0.6", "--step-time", "0.1", "--no-video"]


def call(name: str, argv: list) -> tuple[int, list[str]]:
    mod = importlib.import_module(f"armsim.experiments.commands.{name}")
    with pytest.raises(SystemExit) as exc:
        run_main(mod.main, mod.PROG, [str(a) for a in argv])
    return exc.value.code


def err_lines(capsys) -> list[str]:
    return capsys.readouterr().err.strip().splitlines()


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*")) if folder.exists() else []


def subprocess_env() -> dict:
    return {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL") or "egl",
            "PYTHONPATH": str(ROOT)}


# -- 1. a write that fails: exit 1, one line, nothing partial ---------------------------------
# (errno, which fsync fails: 1 = the first file written, where the results go)
FAILURES = {
    "disk full writing trajectory.csv": (errno.ENOSPC, 1, "new", "trajectory.csv"),
    "disk full writing metrics.json": (errno.ENOSPC, 2, "new", "metrics.json"),
    "disk full writing response.png": (errno.ENOSPC, 3, "new", "response.png"),
    "disk full writing manifest.json": (errno.ENOSPC, 4, "new", "manifest.json"),
    "file-size limit writing trajectory.csv": (errno.EFBIG, 1, "new", "trajectory.csv"),
    "file-size limit writing the plot": (errno.EFBIG, 3, "new", "response.png"),
    "quota exceeded writing metrics.json": (errno.EDQUOT, 2, "new", "metrics.json"),
    "disk full into an empty folder": (errno.ENOSPC, 2, "empty", "metrics.json"),
    "disk full replacing an earlier run": (errno.ENOSPC, 3, "earlier run", "response.png"),
    "disk full into a default runs/ folder": (errno.ENOSPC, 2, "default", "metrics.json"),
}


@pytest.mark.parametrize("case", list(FAILURES))
def test_a_failed_write_exits_1_and_leaves_nothing_partial(case, tmp_path, capsys,
                                                           monkeypatch):
    err_no, nth, where, name = FAILURES[case]
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    argv = [*SHORT, "--out", out]
    if where == "empty":
        out.mkdir()
    elif where == "earlier run":
        assert call("run_arm", argv) == 0
        argv.append("--overwrite")
    elif where == "default":
        argv = SHORT
    capsys.readouterr()
    real_fsync, calls = os.fsync, []

    def fsync(fd):
        calls.append(fd)
        if len(calls) == nth:
            raise OSError(err_no, os.strerror(err_no))
        return real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    assert call("run_arm", argv) == 1
    lines = err_lines(capsys)
    assert len(lines) == 1 and "Traceback" not in lines[0], lines
    assert f"cannot write {out if where != 'default' else 'runs'}" in lines[0] or \
        where == "default"
    assert f"{name}: {os.strerror(err_no)}" in lines[0]
    assert ("the files this run had written were removed" in lines[0]) == (nth > 1)
    if where in ("empty", "earlier run"):
        assert leftovers(out) == []  # the folder is as empty as before (or as --overwrite made it)
    elif where == "new":
        assert not out.exists()
    else:
        assert leftovers(tmp_path / "runs") == []


def test_a_full_disk_while_claiming_the_folder_exits_1(tmp_path, capsys, monkeypatch):
    real = os.pwrite

    def pwrite(fd, data, offset):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "pwrite", pwrite)
    assert call("run_arm", [*SHORT, "--out", tmp_path / "o"]) == 1
    monkeypatch.setattr(os, "pwrite", real)
    lines = err_lines(capsys)
    assert len(lines) == 1 and "No space left on device" in lines[0]
    assert not (tmp_path / "o").exists()


def test_too_little_free_space_is_refused_before_the_run(tmp_path, capsys, monkeypatch):
    from collections import namedtuple

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(10**6, 10**6 - 1000, 1000))
    assert call("run_arm", [*SHORT, "--out", tmp_path / "o"]) == 1
    lines = err_lines(capsys)
    assert len(lines) == 1 and "the results need about" in lines[0]
    assert "but only 1 kB is free; nothing was written" in lines[0]
    assert not (tmp_path / "o").exists()


def test_out_of_memory_during_a_run_exits_1(tmp_path, capsys, monkeypatch):
    import armsim.plant

    def run(self, *a, **k):
        raise MemoryError

    monkeypatch.setattr(armsim.plant.Plant, "run", run)
    assert call("run_arm", [*SHORT, "--out", tmp_path / "o"]) == 1
    lines = err_lines(capsys)
    assert lines == ["run_arm.py: error: out of memory; shorten the run (--duration) or use "
                     "fewer arms"]
    assert not (tmp_path / "o").exists()


def test_a_broken_video_is_never_renamed_into_place(tmp_path):
    """Under a file-size limit the encoder stops (SIGXFSZ kills ffmpeg, or its write fails):
    the file has no moov atom. It is decoded before it takes its name, so nothing is left."""
    code = (
        "import resource, sys\n"
        "import numpy as np\n"
        "from armsim.render import write_mp4\n"
        "from armsim.errors import OutputError\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (20000, resource.RLIM_INFINITY))\n"
        "frames = np.random.default_rng(0).integers(0, 255, (30, 120, 160, 3), np.uint8)\n"
        "try:\n"
        "    write_mp4(iter(frames), sys.argv[1], 30.0)\n"
        "except OutputError as exc:\n"
        "    print(exc)\n"
        "    sys.exit(1)\n")
    p = subprocess.run([sys.executable, "-c", code, str(tmp_path / "arm.mp4")],
                       capture_output=True, text=True, env=subprocess_env(), timeout=120)
    assert p.returncode == 1, p.stderr
    assert "cannot write" in p.stdout and "arm.mp4" in p.stdout
    assert "no video was kept" in p.stdout
    assert leftovers(tmp_path) == []  # neither arm.mp4 nor its temporary file


def test_a_video_missing_frames_is_refused(tmp_path, monkeypatch):
    """The frame count is checked too: a decoder that finds fewer frames than were encoded
    means an incomplete file."""
    import imageio.v2 as imageio

    from armsim.errors import OutputError
    from armsim.render import write_mp4

    real = imageio.get_reader

    class Short:
        def __init__(self, reader):
            self.reader = reader

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.reader.close()

        def __iter__(self):
            return iter([f for f in self.reader][:-1])

    monkeypatch.setattr(imageio, "get_reader", lambda *a, **k: Short(real(*a, **k)))
    frames = np.zeros((5, 32, 32, 3), np.uint8)
    with pytest.raises(OutputError, match="holds 4 of 5 frames"):
        write_mp4(iter(frames), tmp_path / "v.mp4", 5.0)
    assert leftovers(tmp_path) == []


@pytest.mark.slow
def test_run_arm_under_a_file_size_limit_exits_1_without_a_video(tmp_path):
    """End to end: ``ulimit -f`` below the video's size (the CSV and the plot fit)."""
    import resource

    out = tmp_path / "run"
    limit = 90_000  # the plot (about 65 kB) fits; 2 s of 1280x960 at 60 frames/s do not

    def preexec():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.RLIM_INFINITY))

    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "run_arm.py"), "--controller",
                        "voltage", "--voltage", "3", "--duration", "2", "--physics-dt", "0.01",
                        "--width", "1280", "--height", "960", "--fps", "60", "--out", str(out)],
                       capture_output=True, text=True, env=subprocess_env(), timeout=600,
                       preexec_fn=preexec)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 1, p.stderr
    assert len(lines) == 1 and "cannot write" in lines[0] and "arm.mp4" in lines[0], lines
    assert "wrote" not in p.stdout
    assert not out.exists()


def test_a_huge_control_is_a_divergence_not_a_still_arm():
    """MuJoCo zeroes a control beyond 1e10 (or NaN) with only a warning: the arm would stay
    put and the run look fine. The plant treats the warning as a divergence."""
    from armsim.errors import DivergenceError
    from armsim.params import SimConfig
    from armsim.plant import Plant

    plant = Plant(config=SimConfig(duration_s=0.05))
    # a motor model gone wrong: a huge actuator control (with a valid friction, no armature)
    plant.motor.start = lambda v, w: (1e30, 0.18, None)
    plant.motor.advance = lambda v, w: (0.0, v, 0.0, 1e30, 0.18, None)
    plant.reset()
    with pytest.raises(DivergenceError, match="huge .* control of actuator 'motor'"):
        for _ in range(50):
            plant.step(1.0)


def test_a_torque_beyond_mujocos_limit_is_refused_at_construction():
    from armsim.params import MotorParams, ParamError
    from armsim.plant import Plant

    with pytest.raises(ParamError, match="peak joint torque .* must be below 1e\\+10"):
        Plant(motor=MotorParams(torque_constant_nm_per_a=1e30))


def test_a_run_larger_than_the_memory_is_refused_before_it_allocates(monkeypatch):
    import armsim.resources
    from armsim.params import SimConfig
    from armsim.plant import Plant
    from armsim.resources import ResourceError

    plant = Plant(config=SimConfig(duration_s=100.0), n_arms=4)
    monkeypatch.setattr(armsim.resources, "available_memory_bytes", lambda: 10_000_000)
    with pytest.raises(ResourceError, match="100,000 physics steps x 4 arm.* needs about"):
        plant.reset()
    plant.reset(record=False)  # nothing recorded: nothing to refuse


# -- 3. results folders -----------------------------------------------------------------------
def test_overwrite_leaves_no_stale_file_of_the_run_before(tmp_path):
    out = tmp_path / "o"
    assert call("run_arm", ["--duration", "0.6", "--step-time", "0.1", "--fps", "5", "--width",
                            "64", "--height", "48", "--out", out]) == 0
    assert (out / "arm.mp4").is_file()
    (out / "notes.txt").write_text("from the earlier run's time")
    assert call("run_arm", [*SHORT, "--out", out, "--overwrite"]) == 0
    assert leftovers(out) == [MARKER, "manifest.json", "metrics.json", "response.png",
                              "trajectory.csv"]  # no arm.mp4 beside a --no-video run


def test_overwrite_empties_an_interrupted_run_and_its_subfolders(tmp_path):
    out = tmp_path / "o"
    (out / "points" / "h5-s0").mkdir(parents=True)
    (out / MARKER).write_text(json.dumps({"script": "sweep_network_size.py"}))
    (out / "points" / "h5-s0" / "result.json").write_text("{}")
    assert call("run_arm", [*SHORT, "--out", out, "--overwrite"]) == 0
    assert not (out / "points").exists()
    assert json.loads((out / MARKER).read_text())["script"] == "run_arm.py"


def test_a_second_claim_of_a_folder_is_refused_while_the_first_holds_it(tmp_path):
    """The lock is the marker's flock: another open file (another run, or this one) cannot
    take it while the first holds it; it is free again once released."""
    from armsim.errors import UserError
    from armsim.experiments import cli

    out = tmp_path / "o"
    try:
        assert output_dir(out, "x-") == out
        with pytest.raises(UserError, match="is being written by another run"):
            output_dir(out, "x-")
    finally:
        cli._release_claims()
    assert output_dir(out, "x-") == out  # released: free again
    cli._release_claims()


@pytest.mark.slow
def test_two_runs_into_one_folder_cannot_both_succeed(tmp_path):
    out = tmp_path / "o"
    cmd = [sys.executable, str(ROOT / "scripts" / "run_arm.py"), "--duration", "3",
           "--no-video", "--out", str(out)]
    procs = [subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              text=True, env=subprocess_env()) for _ in range(2)]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    codes = sorted(c for c, _ in results)
    assert codes == [0, 2], results
    refused = next(e for c, e in results if c == 2)
    assert "is being written by another run" in refused or "already holds files" in refused
    assert (out / "manifest.json").is_file()


def test_a_folder_the_sweep_wrote_resumes_and_another_scripts_is_refused(tmp_path):
    from armsim.errors import UserError
    from armsim.experiments import cli

    cli._state.prog = "sweep_network_size.py"
    try:
        mine, other = tmp_path / "mine", tmp_path / "other"
        for folder, script in ((mine, "sweep_network_size.py"), (other, "eval_step.py")):
            folder.mkdir()
            (folder / MARKER).write_text(json.dumps({"script": script}))
            (folder / "manifest.json").write_text("{}")
        assert output_dir(mine, "s-", resume=cli.own_folder("sweep_config.json")) == mine
        cli._release_claims()
        with pytest.raises(UserError, match="holds the results of eval_step.py"):
            output_dir(other, "s-", resume=cli.own_folder("sweep_config.json"))
        assert (other / "manifest.json").is_file()
    finally:
        cli._release_claims()
        cli._state.prog = "armsim"


# -- inputs that are fine after all, and what must stay safe ----------------------------------
def test_a_reference_csv_with_a_byte_order_mark_is_read(tmp_path):
    ref = tmp_path / "ref.csv"
    ref.write_bytes("\ufefftime_s,reference_rad\n0,0\n0.2,0.3\n".encode())
    out = tmp_path / "o"
    assert call("run_arm", ["--reference", ref, "--duration", "0.5", "--no-video", "--out",
                            out]) == 0
    with (out / "trajectory.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert float(rows[100]["reference_rad"]) == pytest.approx(0.15)
    assert float(rows[-1]["reference_rad"]) == pytest.approx(0.3)


def test_a_config_with_a_byte_order_mark_is_read(tmp_path):
    cfg = tmp_path / "c.json"
    cfg.write_bytes('\ufeff{"arm": {"payload_kg": 0.8}}'.encode())
    out = tmp_path / "o"
    assert call("run_arm", ["--config", cfg, *SHORT, "--out", out]) == 0
    assert json.loads((out / "manifest.json").read_text())["config"]["arm"]["payload_kg"] == 0.8


def test_an_extra_actuator_declared_first_does_not_move_the_motor(tmp_path):
    """The motor is found by name: an actuator on another joint, declared before it, leaves
    the arm's physics exactly as they were."""
    mj = tmp_path / "mj"
    mj.mkdir()
    shutil.copy(MODEL_DIR / "scene.xml", mj / "scene.xml")
    arm = (MODEL_DIR / "arm.xml").read_text()
    arm = arm.replace('    <body name="ghost"', '<body name="spinner" pos="1 0 0.5"><joint '
                      'name="elbow" axis="0 1 0"/><inertial pos="0 0 0" mass="0.1" '
                      'diaginertia="1e-4 1e-4 1e-4"/></body>\n    <body name="ghost"')
    arm = arm.replace("<actuator>", '<actuator>\n    <motor name="other" joint="elbow"/>')
    (mj / "arm.xml").write_text(arm)
    assert call("run_arm", [*SHORT, "--out", tmp_path / "plain"]) == 0
    assert call("run_arm", [*SHORT, "--model", mj / "scene.xml", "--out", tmp_path / "x"]) == 0

    def angles(folder):
        with (folder / "trajectory.csv").open() as fh:
            return [r["angle_rad"] for r in csv.DictReader(fh)]

    assert angles(tmp_path / "x") == angles(tmp_path / "plain")
    assert max(abs(float(a)) for a in angles(tmp_path / "x")) > 0.1  # it did move


def test_an_empty_mujoco_gl_counts_as_unset():
    p = subprocess.run([sys.executable, "-c", "import os, armsim; print(os.environ['MUJOCO_GL'])"],
                       capture_output=True, text=True, timeout=60,
                       env={**subprocess_env(), "MUJOCO_GL": ""})
    assert p.stdout.strip() == "egl", p.stderr


def test_a_reader_that_closes_the_pipe_early_loses_no_result(tmp_path):
    """``run_arm.py | head -1``: stdout goes quiet, the run still writes every file."""
    out = tmp_path / "o"
    p = subprocess.Popen([sys.executable, str(ROOT / "scripts" / "run_arm.py"), *SHORT,
                          "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         env=subprocess_env())
    p.stdout.close()  # the reader has gone before the first line
    _, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    assert b"Traceback" not in err and b"BrokenPipe" not in err
    assert (out / "manifest.json").is_file()


def test_a_pickle_in_a_checkpoint_never_runs(tmp_path):
    """An object array in the weights (a pickle that would run code) is refused, unrun,
    even with the right SHA-256 in the metadata."""
    import hashlib
    import io

    from controllers.ann import DEFAULT_CHECKPOINT
    from controllers.ann.checkpoint import CheckpointError, read_checkpoint

    flag = tmp_path / "pwned"

    class Payload:
        def __reduce__(self):
            return (open, (str(flag), "w"))

    buf = io.BytesIO()
    np.savez(buf, **{"controller.w1": np.array([Payload()], dtype=object)})
    blob = buf.getvalue()
    (tmp_path / "evil.npz").write_bytes(blob)
    meta = json.loads(DEFAULT_CHECKPOINT.read_text())
    (tmp_path / "evil.json").write_text(json.dumps(
        {**meta, "weights_file": "evil.npz", "weights_sha256": hashlib.sha256(blob).hexdigest()}))
    with pytest.raises(CheckpointError, match="not a readable npz"):
        read_checkpoint(tmp_path / "evil.json")
    assert not flag.exists()
