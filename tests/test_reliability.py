"""No input or failure silently corrupts, loses or falsifies a result.

* Failures while writing (a full disk, a file-size limit, a quota, a video the encoder did
  not finish): exit status 1, one line naming the file, and no results folder: the run writes
  into a temporary folder that takes its name only when complete.
* Results folders: --overwrite leaves no stale file of the run before and replaces it only
  at the end; two runs into one folder never mix their files; only an armsim results folder
  is ever replaced.
* Inputs that are fine after all: a byte-order mark, an extra actuator declared first, an
  empty MUJOCO_GL, a reader that closes the pipe early; and what must stay safe: pickles in
  a checkpoint never run, MuJoCo's bad-control warning is a failure.

Bad inputs with exit status 2 are in tests/test_bad_inputs.py, signals in
tests/test_signals.py."""

from __future__ import annotations

import csv
import errno
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from armsim.experiments import cli
from armsim.model import MODEL_DIR
from armsim.results import MARKER, ResultsFolder

ROOT = Path(__file__).resolve().parent.parent
SHORT = ["--duration", "0.6", "--step-time", "0.1", "--no-video"]


def call(name: str, argv: list) -> int:
    return cli.run([str(a) for a in argv], f"{name}.py")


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
    before = leftovers(out)
    assert call("run_arm", argv) == 1
    lines = err_lines(capsys)
    assert len(lines) == 1 and "Traceback" not in lines[0], lines
    assert f"cannot write {out if where != 'default' else 'runs'}" in lines[0]
    assert f"{name}: {os.strerror(err_no)}" in lines[0]
    assert "no results folder was written" in lines[0] and ".partial" not in lines[0]
    assert leftovers(out) == before  # absent, empty, or the earlier run untouched
    assert not [p for p in tmp_path.rglob("*") if ".partial" in p.name]
    if where == "default":
        assert leftovers(tmp_path / "runs") == []


def test_a_full_disk_while_making_the_folder_exits_1(tmp_path, capsys, monkeypatch):
    real = Path.mkdir

    def mkdir(self, *a, **k):
        if ".partial" in self.name:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, *a, **k)

    monkeypatch.setattr(Path, "mkdir", mkdir)
    assert call("run_arm", [*SHORT, "--out", tmp_path / "o"]) == 1
    monkeypatch.setattr(Path, "mkdir", real)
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
    from armsim.motor import U_V
    from armsim.params import SimConfig
    from armsim.plant import Plant

    plant = Plant(config=SimConfig(duration_s=0.05))
    plant.reset()
    # a motor model gone wrong: a huge actuator control per volt (the compiled step's input)
    plant.motor.consts[U_V] = 1e30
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
    assert leftovers(out) == ["manifest.json", "metrics.json", "response.png",
                              "trajectory.csv"]  # no arm.mp4 beside a --no-video run
    assert leftovers(tmp_path) == ["manifest.json", "metrics.json", "o", "response.png",
                                   "trajectory.csv"]  # no temporary or old folder either


def test_an_interrupted_run_leaves_no_folder_and_a_killed_ones_is_cleared(tmp_path):
    out = tmp_path / "o"
    stale = tmp_path / ".o.partial-999999999-abcdef"  # a run killed with SIGKILL
    (stale / "sub").mkdir(parents=True)
    (stale / MARKER).write_text("999999999\n")  # written first by every run
    with pytest.raises(KeyboardInterrupt), ResultsFolder(out, "x-") as folder:
        (folder.path / "trajectory.csv").write_text("half")
        raise KeyboardInterrupt
    assert not out.exists() and not stale.exists()
    assert leftovers(tmp_path) == []


def test_two_runs_into_one_folder_never_mix_their_files(tmp_path):
    """Each run writes its own temporary folder; the first to finish takes the name, the
    second is refused at its end and keeps its results where it says."""
    from armsim.errors import OutputError

    out = tmp_path / "o"
    first, second = ResultsFolder(out, "x-"), ResultsFolder(out, "x-")
    assert first.path != second.path
    (first.path / "manifest.json").write_text(json.dumps({"git_commit": "a"}))
    (second.path / "manifest.json").write_text(json.dumps({"git_commit": "b"}))
    first.commit()
    with pytest.raises(OutputError, match="filled by another run meanwhile"):
        second.commit()
    assert json.loads((out / "manifest.json").read_text())["git_commit"] == "a"
    assert (second.path / "manifest.json").is_file()  # nothing lost


def test_only_an_armsim_results_folder_is_replaced(tmp_path):
    from armsim.errors import UserError

    mine, other = tmp_path / "mine", tmp_path / "other"
    for folder, manifest in ((mine, {"git_commit": "x"}), (other, {"hello": 1})):
        folder.mkdir()
        (folder / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(UserError, match="already holds files"):
        ResultsFolder(mine, "x-")
    with ResultsFolder(mine, "x-", overwrite=True) as folder:
        (folder.path / "new.txt").write_text("new")
    assert leftovers(mine) == ["new.txt"]
    with pytest.raises(UserError, match="no armsim run wrote"):
        ResultsFolder(other, "x-", overwrite=True)
    assert json.loads((other / "manifest.json").read_text()) == {"hello": 1}


def test_a_resumable_folder_keeps_its_work_when_stopped_and_continues(tmp_path):
    out = tmp_path / "sweep"
    with pytest.raises(KeyboardInterrupt), ResultsFolder(out, "s-", resume=True) as folder:
        (folder.path / "point.json").write_text("done")
        raise KeyboardInterrupt
    assert not out.exists() and (folder.path / "point.json").is_file()
    with ResultsFolder(out, "s-", resume=True) as again:
        assert again.path == folder.path and (again.path / "point.json").is_file()
    assert leftovers(out) == ["point.json"]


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

    from controllers.ann_mrc import DEFAULT_CHECKPOINT
    from controllers.ann_mrc.checkpoint import CheckpointError, read_checkpoint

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
