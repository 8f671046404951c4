"""Signals: SIGTERM is handled as SIGINT is (one line, exit 143 or 130), finished files are
kept, no temporary file survives, and no pool worker outlives the sweep that started it.

Each script runs as a subprocess and gets its signal either when a given file appears (a
moment in the middle of its writing) or after a seeded random delay (anywhere in its life:
start-up, simulation, training, writing). Slow: a few seconds per case."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MARKER = ".armsim-run.json"
VIDEO = ["--fps", "10", "--width", "160", "--height", "120"]
TINY_TRAIN = ["--episodes", "2", "--plant-epochs", "3", "--plant-rollout-epochs", "1",
              "--epochs", "3", "--sequences", "4", "--hidden", "2", "--quiet"]
TINY_SWEEP = ["--hidden", "2", "3", "--epochs", "40", "--seeds", "2", "--sequences", "8",
              "--episodes", "4", "--plant-epochs", "2", "--plant-rollout-epochs", "1",
              "--quiet", "--jobs", "2"]
SCRIPTS = {  # argv, and the span of random moments (s after the start)
    "run_arm": (["--duration", "2", *VIDEO], (0.5, 9.0)),
    "eval_step": (["--controllers", "pid", "ann-mrc", "--step-duration", "2", "--random-duration",
                   "2", *VIDEO], (0.5, 11.0)),
    "train_ann": (TINY_TRAIN, (0.5, 25.0)),
    "sweep_network_size": (TINY_SWEEP, (1.0, 40.0)),
}
SIGNALS = {"SIGINT": (signal.SIGINT, 130), "SIGTERM": (signal.SIGTERM, 143)}
COMPLETE = {"run_arm": "manifest.json", "eval_step": "manifest.json",
            "train_ann": "training.json", "sweep_network_size": "manifest.json"}

# (script, signal, when): a file under --out that must exist first, or "random"
CASES = {
    "run_arm: SIGTERM once trajectory.csv is written": ("run_arm", "SIGTERM", "trajectory.csv"),
    "run_arm: SIGINT once trajectory.csv is written": ("run_arm", "SIGINT", "trajectory.csv"),
    "run_arm: SIGTERM at a random moment": ("run_arm", "SIGTERM", "random"),
    "run_arm: SIGINT at a random moment": ("run_arm", "SIGINT", "random"),
    "eval_step: SIGTERM once the table is written": ("eval_step", "SIGTERM",
                                                     "step_metrics.json"),
    "eval_step: SIGTERM at a random moment": ("eval_step", "SIGTERM", "random"),
    "eval_step: SIGINT at a random moment": ("eval_step", "SIGINT", "random"),
    "train_ann: SIGTERM once the data are written": ("train_ann", "SIGTERM", "dataset.json"),
    "train_ann: SIGTERM at a random moment": ("train_ann", "SIGTERM", "random"),
    "train_ann: SIGINT at a random moment": ("train_ann", "SIGINT", "random"),
    "sweep: SIGTERM once a plant is identified": ("sweep_network_size", "SIGTERM",
                                                  "plants/seed0/plant.json"),
    "sweep: SIGTERM at a random moment": ("sweep_network_size", "SIGTERM", "random"),
    "sweep: SIGINT at a random moment": ("sweep_network_size", "SIGINT", "random"),
}


def start(name: str, argv: list[str], out: Path) -> subprocess.Popen:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL") or "egl"}
    return subprocess.Popen([sys.executable, str(ROOT / "scripts" / f"{name}.py"), *argv,
                             "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)


def wait_for(proc: subprocess.Popen, path: Path, timeout: float = 300.0) -> bool:
    """Until ``path`` exists (True) or the process ends (False)."""
    deadline = time.monotonic() + timeout
    while not path.exists():
        if proc.poll() is not None:
            return False
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.02)
    return True


def children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (from /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry.name))
    return out


def alive(pid: int) -> bool:
    """Running (not gone, not a zombie waiting to be reaped)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def temporary_files(out: Path) -> list[Path]:
    """Anything a write leaves behind when it is cut short: hidden files other than the
    folder's marker (``.NAME.XXXXXXXX.tmp``, ``.arm.mp4.XXXXXXXX.mp4``), and *.tmp."""
    if not out.exists():
        return []
    return sorted(p for p in out.rglob("*") if (p.name.startswith(".") and p.name != MARKER)
                  or p.suffix == ".tmp")


def check_complete(out: Path) -> None:
    """Every JSON file parses: nothing kept is half-written."""
    for p in out.rglob("*.json"):
        json.loads(p.read_text())


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_a_signal_stops_a_script_cleanly(case, tmp_path):
    name, sig_name, when = CASES[case]
    sig, code = SIGNALS[sig_name]
    argv, span = SCRIPTS[name]
    out = tmp_path / "out"
    proc = start(name, argv, out)
    if when == "random":
        time.sleep(random.Random(case).uniform(*span))
        running = proc.poll() is None
    else:
        running = wait_for(proc, out / when)
    kids = children(proc.pid)
    if running:
        os.kill(proc.pid, sig)
    _, err = proc.communicate(timeout=120)
    assert "Traceback" not in err, err
    if proc.returncode == 0:  # it finished before the signal: a complete result
        assert (out / COMPLETE[name]).is_file()
    else:
        assert proc.returncode == code, err
        lines = err.strip().splitlines()
        assert len(lines) == 1, err
        assert ("terminated (SIGTERM)" if sig == signal.SIGTERM else "interrupted") in lines[0]
    assert temporary_files(out) == []
    check_complete(out)
    deadline = time.monotonic() + 15
    while any(alive(k) for k in kids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [k for k in kids if alive(k)], "a child process outlived the script"


@pytest.mark.slow
@pytest.mark.parametrize("how", ["SIGTERM", "SIGKILL"])
def test_no_sweep_worker_outlives_its_parent(how, tmp_path):
    """Killed with SIGTERM (it stops its workers) or SIGKILL (the kernel's parent-death
    signal stops them): no worker goes on computing, and no result appears afterwards."""
    out = tmp_path / "sweep"
    argv = [a if a != "40" else "200" for a in TINY_SWEEP]  # points long enough to be cut
    proc = start("sweep_network_size", argv, out)
    assert wait_for(proc, out / "plants" / "seed0" / "plant.json")
    time.sleep(1.0)  # controller points running in both workers
    workers = children(proc.pid)
    assert workers, "the sweep has no worker processes"
    os.kill(proc.pid, getattr(signal, how))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == (143 if how == "SIGTERM" else -signal.SIGKILL), err
    deadline = time.monotonic() + 15
    while any(alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [w for w in workers if alive(w)], "a worker outlived the sweep"
    results = sorted(out.rglob("result.json"))
    time.sleep(3.0)
    assert sorted(out.rglob("result.json")) == results  # nothing written afterwards
    assert temporary_files(out) == []
    check_complete(out)


@pytest.mark.slow
def test_reproduce_paper_passes_sigterm_to_its_child(tmp_path):
    out = tmp_path / "paper"
    proc = start("reproduce_paper", ["--smoke", "--no-video", "--jobs", "1"], out)
    assert wait_for(proc, out / "step" / MARKER)  # its first child has claimed its folder
    time.sleep(0.5)
    kids = children(proc.pid)
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "Traceback" not in err
    assert not [k for k in kids if alive(k)]
    assert temporary_files(out) == []


def test_signals_at_random_moments_of_writing_leave_no_temporary_file(tmp_path, capsys):
    """In-process and fast: a fake script claims its folder and writes files through every
    writer (atomic bytes, JSON, streamed text, a figure), while another thread sends SIGTERM
    or SIGINT at a random moment; 150 times. Each run ends 0, 130 or 143, and no temporary
    file is ever left."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import armsim.experiments.results  # noqa: F401 - imported now: a signal must not cut an import
    from armsim.experiments.cli import output_dir
    from armsim.io import atomic_savefig, atomic_write_bytes, atomic_write_json, atomic_writer

    fig = plt.figure(figsize=(1, 1))
    rng = random.Random(7)

    def fake_main(argv):
        out = output_dir(Path(argv[0]), "x-", overwrite=True)
        for k in range(12):
            atomic_write_bytes(out / f"b{k}.bin", b"x" * 20_000)
            atomic_write_json(out / f"j{k}.json", {"k": k, "data": list(range(500))})
            with atomic_writer(out / f"t{k}.csv", text=True) as fh:
                fh.write("a,b\n" * 2000)
        atomic_savefig(fig, out / "f.png")
        return 0

    codes = set()
    late = []  # a signal sent just after a run has ended lands in this test's own handler
    previous = {s: signal.signal(s, lambda signum, frame: late.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        _random_signals(tmp_path, fake_main, rng, codes)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    plt.close(fig)
    capsys.readouterr()
    assert {130, 143} <= codes  # the signals did land mid-run


def _random_signals(tmp_path, fake_main, rng, codes) -> None:
    import threading

    from armsim.experiments.cli import run_main

    for trial in range(150):
        out = tmp_path / f"r{trial % 5}"
        sig = signal.SIGTERM if trial % 2 else signal.SIGINT
        timer = threading.Timer(rng.uniform(0.0, 0.05), os.kill, (os.getpid(), sig))
        timer.start()
        try:
            with pytest.raises(SystemExit) as exc:
                run_main(fake_main, "fake.py", [str(out)])
        finally:
            timer.cancel()
            timer.join()
        time.sleep(0.001)
        codes.add(exc.value.code)
        assert exc.value.code in (0, 130, 143)
        assert temporary_files(out) == [], (trial, temporary_files(out))
        check_complete(out)


def test_signals_during_video_encoding_leave_no_temporary_file(tmp_path, capsys):
    """The MP4 writer (encode to a temporary file, decode it, rename) interrupted at random
    moments: 16 times, never a temporary file or a partial video left."""
    import numpy as np

    import armsim.experiments.results  # noqa: F401
    from armsim.experiments.cli import output_dir
    from armsim.render import write_mp4

    frames = np.random.default_rng(0).integers(0, 255, (20, 48, 64, 3), dtype=np.uint8)

    def fake_main(argv):
        out = output_dir(Path(argv[0]), "x-", overwrite=True)
        for k in range(3):
            assert write_mp4(iter(frames), out / f"v{k}.mp4", 10.0) == len(frames)
        return 0

    codes: set = set()
    late: list = []
    previous = {s: signal.signal(s, lambda signum, frame: late.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        import threading

        from armsim.experiments.cli import run_main

        rng = random.Random(11)
        for trial in range(16):
            out = tmp_path / f"v{trial % 3}"
            timer = threading.Timer(rng.uniform(0.0, 1.5), os.kill,
                                    (os.getpid(), signal.SIGTERM if trial % 2 else
                                     signal.SIGINT))
            timer.start()
            try:
                with pytest.raises(SystemExit) as exc:
                    run_main(fake_main, "fake.py", [str(out)])
            finally:
                timer.cancel()
                timer.join()
            time.sleep(0.001)
            codes.add(exc.value.code)
            assert exc.value.code in (0, 130, 143)
            assert temporary_files(out) == [], (trial, temporary_files(out))
            for mp4 in out.glob("*.mp4"):  # every video kept is complete
                import imageio.v2 as imageio

                with imageio.get_reader(mp4, format="FFMPEG") as reader:
                    assert sum(1 for _ in reader) == len(frames)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    capsys.readouterr()
    assert {130, 143} & codes
