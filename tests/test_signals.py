"""Signals: SIGTERM is handled as SIGINT is (one line, exit 143 or 130); a results folder is
complete or absent; no temporary file survives, and no child process outlives its command.

Each command runs as a subprocess with ``ARMSIM_HOLD_AT=STAGE``: at that stage of its work it
says so on stderr and waits, provably still running, for the signal (a command that finished
first would fail the test). Stages: ``simulated`` (the runs done, nothing written),
``written`` (the CSV, JSON and plot written, the video not), ``commit`` (every file written,
the folder not yet renamed), and the sweep's ``plant identified`` and ``points running``."""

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
VIDEO = ["--fps", "10", "--width", "160", "--height", "120"]
TINY_TRAIN = ["--episodes", "2", "--plant-epochs", "3", "--plant-rollout-epochs", "1",
              "--epochs", "3", "--sequences", "4", "--hidden", "2", "--quiet"]
TINY_SWEEP = ["--hidden", "2", "3", "--epochs", "40", "--seeds", "2", "--sequences", "8",
              "--episodes", "4", "--plant-epochs", "2", "--plant-rollout-epochs", "1",
              "--quiet", "--jobs", "2"]
ARGV = {"run_arm": ["--duration", "2", *VIDEO],
        "eval_load": ["--controllers", "pid", "--payloads", "0", "1", "--grid-duration", "1",
                      "--change-duration", "3", "--pick-up", "1", "1", "--drop-at", "2",
                      *VIDEO],
        "eval_step": ["--controllers", "pid", "--step-duration", "1", "--random-duration", "1",
                      "--no-video"],
        "train_ann_mrc": TINY_TRAIN, "sweep_network_size": TINY_SWEEP}
SIGNALS = {"SIGINT": (signal.SIGINT, 130), "SIGTERM": (signal.SIGTERM, 143)}
CASES = {  # (command, signal, stage)
    "run_arm: SIGTERM once simulated": ("run_arm", "SIGTERM", "simulated"),
    "run_arm: SIGINT once simulated": ("run_arm", "SIGINT", "simulated"),
    "run_arm: SIGTERM with the CSV and plot written, the video not": ("run_arm", "SIGTERM",
                                                                      "written"),
    "run_arm: SIGINT with the CSV and plot written": ("run_arm", "SIGINT", "written"),
    "run_arm: SIGTERM with every file written, before the rename": ("run_arm", "SIGTERM",
                                                                    "commit"),
    "eval_load: SIGTERM once simulated": ("eval_load", "SIGTERM", "simulated"),
    "eval_load: SIGTERM with every file written": ("eval_load", "SIGTERM", "commit"),
    "eval_step: SIGINT once simulated": ("eval_step", "SIGINT", "simulated"),
    "train_ann_mrc: SIGTERM once the data are identified": ("train_ann_mrc", "SIGTERM",
                                                            "identified"),
    "sweep: SIGTERM once a plant is identified": ("sweep_network_size", "SIGTERM",
                                                  "plant identified"),
    "sweep: SIGINT while points run": ("sweep_network_size", "SIGINT", "points running"),
    "sweep: SIGTERM with every point written, before the rename": ("sweep_network_size",
                                                                   "SIGTERM", "commit"),
}


def start(name: str, argv: list[str], out: Path, hold: str | None = None) -> subprocess.Popen:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL") or "egl"}
    if hold:
        env["ARMSIM_HOLD_AT"] = hold
    return subprocess.Popen([sys.executable, str(ROOT / "scripts" / f"{name}.py"), *argv,
                             "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)


def wait_for_hold(proc: subprocess.Popen, stage: str) -> None:
    """Until the command says it holds at ``stage`` (it must not end first)."""
    for line in proc.stderr:
        if f"holding at {stage}" in line:
            return
    raise AssertionError(f"the command ended ({proc.wait()}) before {stage}")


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


def temporary_files(folder: Path) -> list[Path]:
    """Anything a write leaves behind when it is cut short: hidden files and folders
    (``.NAME.XXXXXXXX.tmp``, ``.out.partial-...``) and *.tmp."""
    if not folder.exists():
        return []
    return sorted(p for p in folder.rglob("*") if p.name.startswith(".") or p.suffix == ".tmp")


def check_complete(out: Path) -> None:
    """Every JSON file parses: nothing kept is half-written."""
    for p in out.rglob("*.json"):
        json.loads(p.read_text())


@pytest.mark.parametrize("case", list(CASES))
def test_a_signal_leaves_no_results_folder_or_a_complete_one(case, tmp_path, monkeypatch,
                                                             capsys):
    """In this process: the command holds at the stage, and the signal comes to it there
    (sent to this process while it waits, as a ``kill`` from outside would)."""
    from armsim.experiments import cli
    from armsim.results import HOLD_S

    name, sig_name, stage = CASES[case]
    sig, code = SIGNALS[sig_name]
    monkeypatch.setenv("ARMSIM_HOLD_AT", stage)
    real_sleep, held = time.sleep, []

    def sleep(seconds):
        if seconds == HOLD_S:
            held.append(stage)
            os.kill(os.getpid(), sig)
        real_sleep(min(seconds, 0.5))

    monkeypatch.setattr(time, "sleep", sleep)
    out = tmp_path / "out"
    argv = [a if a != "2" or name != "sweep_network_size" else "1" for a in ARGV[name]]
    assert cli.run([*argv, "--out", str(out)], f"{name}.py") == code
    assert held == [stage]  # stopped where it was still working
    lines = capsys.readouterr().err.strip().splitlines()
    lines = [x for x in lines if "holding at" not in x]
    assert len(lines) == 1 and "Traceback" not in lines[0], lines
    assert ("terminated (SIGTERM)" if sig == signal.SIGTERM else "interrupted") in lines[0]
    assert not out.exists()  # a results folder appears complete or not at all
    left = temporary_files(tmp_path)
    if name == "sweep_network_size":  # its finished points wait for the rerun
        assert [p.name for p in left if p.parent == tmp_path] == [".out.partial"]
        check_complete(tmp_path / ".out.partial")
    else:
        assert left == []


@pytest.mark.slow
@pytest.mark.parametrize("how", ["SIGTERM", "SIGKILL"])
def test_no_sweep_worker_outlives_its_parent(how, tmp_path):
    """Killed with SIGTERM (it stops its workers) or SIGKILL (the kernel's parent-death
    signal stops them) while its workers compute: none goes on, nothing is written after."""
    out = tmp_path / "sweep"
    argv = [a if a != "40" else "2000" for a in TINY_SWEEP]  # points long enough to be cut
    proc = start("sweep_network_size", argv, out, "plant identified")
    wait_for_hold(proc, "plant identified")
    time.sleep(0.5)
    workers = children(proc.pid)
    assert workers, "the sweep has no worker processes"
    os.kill(proc.pid, getattr(signal, how))
    proc.communicate(timeout=120)
    assert proc.returncode == (143 if how == "SIGTERM" else -signal.SIGKILL)
    deadline = time.monotonic() + 15
    while any(alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [w for w in workers if alive(w)], "a worker outlived the sweep"
    results = sorted(tmp_path.rglob("result.json"))
    time.sleep(2.0)
    assert sorted(tmp_path.rglob("result.json")) == results  # nothing written afterwards


@pytest.mark.slow
def test_reproduce_paper_passes_sigterm_to_its_children(tmp_path):
    out = tmp_path / "paper"
    proc = start("reproduce_paper", ["--smoke", "--no-video", "--jobs", "1"], out,
                 "children started")
    wait_for_hold(proc, "children started")
    kids = children(proc.pid)
    assert len(kids) == 4
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "Traceback" not in err
    deadline = time.monotonic() + 30
    while any(alive(k) for k in kids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [k for k in kids if alive(k)]
    assert not out.exists()


def _interrupt_at_random(tmp_path, work, n_trials: int, window_s: float, seed: int,
                         name: str) -> list[int]:
    """Run ``work(folder)`` (it writes files into ``folder``) inside a results folder under
    the command runner ``n_trials`` times, each time sending SIGINT or SIGTERM at a random
    moment of the work: a thread waits for the marker (``started``, set once the results
    folder exists), sleeps uniform(0, window_s) and sends the signal; the folder is never
    committed before the signal has been sent, so every trial must end with the signal's
    code (an exit 0 fails the test). After each: no temporary file, no results folder.
    Returns the codes."""
    import threading

    from armsim.experiments.cli import Runner
    from armsim.results import ResultsFolder

    rng, codes = random.Random(seed), []
    previous = {s: signal.signal(s, lambda signum, frame: None)
                for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        for trial in range(n_trials):
            out = tmp_path / f"{name}{trial}"
            sig = signal.SIGTERM if trial % 2 else signal.SIGINT
            started, sent = threading.Event(), threading.Event()
            delay = rng.uniform(0.0, window_s)

            def fire(sig=sig, started=started, sent=sent, delay=delay):
                started.wait(30)
                time.sleep(delay)
                os.kill(os.getpid(), sig)
                sent.set()

            def main(out=out, started=started, sent=sent):
                with ResultsFolder(out, "x-") as folder:
                    started.set()
                    work(folder.path)
                    sent.wait(30)  # the commit waits for the signal
                    time.sleep(1.0)  # it is delivered here at the latest
                return 0

            thread = threading.Thread(target=fire)
            thread.start()
            try:
                code = Runner("fake.py")(main)
            finally:
                thread.join()
            codes.append(code)
            assert code == 128 + sig, (trial, code)
            assert temporary_files(tmp_path) == [], (trial, temporary_files(tmp_path))
            assert not out.exists(), trial
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    return codes


def test_signals_at_random_moments_of_writing_leave_no_temporary_file(tmp_path, capsys):
    """In-process and fast: a fake command writes files through every writer (atomic bytes,
    JSON, streamed text, a figure) into its results folder while SIGTERM or SIGINT arrives
    at a random moment of the writing, 30 times: never a temporary file or a results folder
    left (``_interrupt_at_random``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from armsim.io import atomic_savefig, atomic_write_bytes, atomic_write_json, atomic_writer

    fig = plt.figure(figsize=(1, 1))

    def work(p):
        for k in range(12):
            atomic_write_bytes(p / f"b{k}.bin", b"x" * 20_000)
            atomic_write_json(p / f"j{k}.json", {"k": k, "data": list(range(500))})
            with atomic_writer(p / f"t{k}.csv", text=True) as fh:
                fh.write("a,b\n" * 2000)
        atomic_savefig(fig, p / "f.png")
        atomic_write_json(p / "manifest.json", {"git_commit": "x"})

    (tmp_path / "timed").mkdir()
    t0 = time.perf_counter()
    work(tmp_path / "timed")  # how long the writing takes
    window = time.perf_counter() - t0
    codes = _interrupt_at_random(tmp_path, work, 30, window, seed=7, name="r")
    plt.close(fig)
    capsys.readouterr()
    assert set(codes) == {130, 143}


def test_signals_during_video_encoding_leave_no_temporary_file(tmp_path, capsys):
    """The MP4 writer (encode to a temporary file, decode it, rename) interrupted at random
    moments of its encoding, 8 times: never a temporary file or a partial video left."""
    import numpy as np

    from armsim.render import write_mp4

    frames = np.random.default_rng(0).integers(0, 255, (20, 48, 64, 3), dtype=np.uint8)

    def work(p):
        for k in range(2):
            assert write_mp4(iter(frames), p / f"v{k}.mp4", 10.0) == len(frames)

    (tmp_path / "timed").mkdir()
    t0 = time.perf_counter()
    work(tmp_path / "timed")
    window = time.perf_counter() - t0
    codes = _interrupt_at_random(tmp_path, work, 8, window, seed=11, name="v")
    capsys.readouterr()
    assert set(codes) == {130, 143}


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_signal_whose_exception_is_lost_still_stops_the_commit(tmp_path):
    """A handler can run inside a finalizer (``__del__``), where Python prints and drops the
    exception it raises: the command then runs on, and its results folder must still not be
    committed (it exits with the signal's code, nothing left)."""
    import gc
    import warnings

    from armsim.experiments.cli import Runner
    from armsim.results import ResultsFolder

    class SignalsWhenCollected:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(1000):  # the handler runs here, inside the finalizer
                pass

    out = tmp_path / "out"

    def main():
        with ResultsFolder(out, "x-") as folder:
            (folder.path / "a.txt").write_text("a")
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                SignalsWhenCollected()
                gc.collect()
            (folder.path / "b.txt").write_text("b")  # the work went on
        return 0

    assert Runner("fake.py")(main) == 128 + signal.SIGTERM
    assert not out.exists() and list(tmp_path.iterdir()) == []
