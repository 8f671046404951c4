"""Every figure and table of the study on our plant into one folder, with a REPORT.md of
tables that puts the study's numbers beside ours and judges its claims.

    python scripts/reproduce_paper.py            # full
    python scripts/reproduce_paper.py --quick    # a first look in about a minute

Runs side by side, and lists in the report: the scoreboard (every controller on held-out
references; the claims are judged from it), eval step (the PID step, cf. Figure 4; random
steps, cf. Figure 9), the network-size sweep at the study's sizes (Table 2) and eval load
(load robustness). The
sweep is resumable: rerunning after a stop continues it.
"""

from __future__ import annotations

import argparse
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

from armsim.errors import OutputError
from armsim.experiments.cli import SCRIPTS, integer, path_arg
from armsim.results import stage


def arguments(p: argparse.ArgumentParser) -> None:
    from armsim.io import available_cores

    p.add_argument("--quick", action="store_true",
                   help="short training (50 epochs, 1 seed, fewer sequences), coarse grids")
    p.add_argument("--out", type=path_arg, default=None,
                   help="results folder (default runs/paper, or runs/paper-quick)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace a finished reproduction at --out")
    p.add_argument("--jobs", type=integer(1, 256), default=available_cores(),
                   help=f"processes for the sweep (default: the available cores, "
                        f"{available_cores()})")
    p.add_argument("--threads", type=integer(1, 256), default=available_cores(),
                   help=f"threads for the batched runs (default {available_cores()})")
    p.add_argument("--no-video", action="store_true", help="skip the MP4s")
    p.add_argument("--smoke", action="store_true", help=argparse.SUPPRESS)  # tests: tiny runs


def pid_figure(out: Path) -> None:
    """The study's PID on our plant, with python-control's linear prediction (Figure 4)."""
    import control as ct
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from armsim import plots
    from armsim.config import ExperimentConfig
    from armsim.experiments.experiment import run_experiment
    from armsim.io import atomic_savefig, atomic_write_json
    from armsim.linear import pid_closed_loop, plant_ss
    from armsim.metrics import tracking_metrics
    from armsim.references import StepReference

    cfg = ExperimentConfig().with_(arm={"payload_kg": 0.5}, sim={"duration_s": 8.0},
                                   reference=StepReference(0.0, 0.5, 0.5))
    res = run_experiment(cfg)
    tr, pid = res.trajectory, res.controller
    loop = pid_closed_loop(plant_ss(cfg.arm, cfg.motor), pid.kp, pid.ki, pid.kd, pid.tau_d)
    after = tr.time_s >= 0.5
    y_lin = np.zeros_like(tr.time_s)
    y_lin[after] = 0.5 * np.squeeze(ct.step_response(loop, T=tr.time_s[after] - 0.5).outputs)
    fig, ax = plt.subplots(figsize=(7.5, 4))
    ax.plot(tr.time_s, tr.reference_rad, "k--", lw=1, label="reference")
    ax.plot(tr.time_s, tr.angle_rad, lw=1.8,
            label=f"MuJoCo + motor model, PID {pid.kp:g}/{pid.ki:g}/{pid.kd:g}")
    ax.plot(tr.time_s, y_lin, lw=1.2, ls="-.", label="python-control linear model")
    ax.set(xlabel="time (s)", ylabel="angle (rad)",
           title="PID step response at 0.5 kg (cf. the study's Figure 4)")
    ax.grid(alpha=0.3)
    plots.legend_outside(ax)
    fig.tight_layout()
    atomic_savefig(fig, out / "fig4_pid_step.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    keep = ("RiseTime", "SettlingTime", "Overshoot", "SteadyStateError")
    lin = tracking_metrics(tr.time_s, tr.reference_rad, y_lin)
    atomic_write_json(out / "fig4_pid_step.json", {"sim": {k: res.metrics[k] for k in keep},
                                                   "linear": {k: lin[k] for k in keep}})


def run_side_by_side(out: Path, steps, commands: list[str], timings: dict,
                     grace_s: float = 30.0, counts: Path | None = None) -> None:
    """Run the commands at once, each its own process, its output in ``out/NAME.log`` and
    printed when it ends; the first failure stops the others. A signal here goes on to every
    child (it cleans up as any command does) and is waited for, so none outlives this one.
    ``counts``: a folder where each command's plants note what they simulate
    (``counts/NAME.arm-steps``, ``armsim.resources.note_arm_steps``)."""
    import os

    from armsim.io import signals_deferred
    from armsim.resources import ARM_STEPS_LOG

    script_of = {tuple(v): k for k, v in SCRIPTS.items()}
    running = {}
    try:
        for name, line, flags in steps:
            shown = f"python scripts/{script_of[tuple(line)]} " + shlex.join(flags)
            commands.append(shown)
            log = (out / f"{name}.log").open("w")
            env = None if counts is None else {
                **os.environ, ARM_STEPS_LOG: str(counts / f"{name}.arm-steps")}
            with signals_deferred():  # known to the cleanup below before a signal can cut in
                proc = subprocess.Popen([sys.executable, "-m", "armsim.experiments.cli",
                                         *line, *flags], stdout=log, stderr=subprocess.STDOUT,
                                        env=env)
                running[name] = (proc, time.perf_counter(), log, shown)
        stage("children started")
        while running:
            for name, (proc, t, log, shown) in list(running.items()):
                rc = proc.poll()
                if rc is None:
                    continue
                timings[name] = time.perf_counter() - t
                log.close()
                del running[name]
                print(f"\n== {shown}   ({timings[name]:.0f} s)\n"
                      f"{(out / f'{name}.log').read_text()}", flush=True)
                if rc != 0:
                    raise OutputError(f"{shown.split()[1]} exited {rc} (its output: "
                                      f"{out / f'{name}.log'}); the report is not written")
            time.sleep(0.1)
    except BaseException as exc:
        for proc, _, _, _ in running.values():
            if proc.poll() is None:
                proc.send_signal(getattr(exc, "signum", signal.SIGTERM))
        raise
    finally:
        for proc, _, log, _ in running.values():
            try:
                proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            log.close()


def step_times(timings: dict, counts: Path) -> list[dict]:
    """Per step of the reproduction (and in all): its wall time, the arm-seconds its plants
    simulated and the arm-steps per second of wall time (``counts/NAME.arm-steps``)."""
    from armsim.resources import read_arm_steps

    rows, steps_all, seconds_all = [], 0, 0.0
    for name, wall in timings.items():
        if name == "total":
            continue
        steps, seconds = read_arm_steps(counts / f"{name}.arm-steps")
        steps_all, seconds_all = steps_all + steps, seconds_all + seconds
        rows.append({"step": name, "wall_s": wall, "arm_seconds": seconds,
                     "arm_steps_per_s": steps / wall if wall > 0 else 0.0})
    wall = timings.get("total", sum(r["wall_s"] for r in rows))
    rows.append({"step": "total (steps side by side)", "wall_s": wall,
                 "arm_seconds": seconds_all,
                 "arm_steps_per_s": steps_all / wall if wall > 0 else 0.0})
    return rows


def step_times_markdown(rows: list[dict]) -> str:
    """The per-step time table."""
    lines = ["| step | wall (s) | arm-seconds simulated | arm-steps per second |",
             "|---|---:|---:|---:|"]
    lines += [f"| {r['step']} | {r['wall_s']:.1f} | {r['arm_seconds']:,.0f} | "
              f"{r['arm_steps_per_s']:,.0f} |" for r in rows]
    return "\n".join(lines) + "\n"


def main(args) -> int:
    import os
    import shutil

    from armsim.experiments.report import write_report
    from armsim.experiments.sweep import STUDY_TABLE2
    from armsim.io import atomic_write_json, atomic_write_text
    from armsim.resources import ARM_STEPS_LOG
    from armsim.results import ResultsFolder, manifest

    folder = ResultsFolder(args.out or Path("runs") / ("paper-quick" if args.quick else "paper"),
                           "paper-", args.overwrite, resume=True)
    with folder:
        out = folder.path
        video = ["--no-video"] if args.no_video else []
        step = ["--out", f"{out}/step", "--overwrite", *video]
        load = ["--out", f"{out}/load", "--overwrite", "--threads", str(args.threads), *video]
        # the study's sizes (its Table 2 and the claim judged from it; `sweep` alone runs 1-20)
        sweep = ["--out", f"{out}/sweep", "--jobs", str(args.jobs), "--quiet",
                 "--hidden", *map(str, STUDY_TABLE2)]
        board = ["--out", f"{out}/scoreboard", "--overwrite"]
        if args.quick:
            step += ["--random-duration", "20"]
            load += ["--payloads", "0", "0.5", "1", "1.5", "2"]
            sweep += ["--epochs", "50", "--seeds", "1", "--sequences", "64", "--episodes", "12",
                      "--plant-epochs", "15", "--plant-rollout-epochs", "5"]
            board += ["--payloads", "0", "0.5", "1", "1.5"]
        if args.smoke:
            small = ["--fps", "5", "--width", "160", "--height", "120"]
            step += ["--random-duration", "3", "--step-duration", "2", *small]
            load += ["--payloads", "0", "1.5", "--grid-duration", "2", "--change-duration", "3",
                     "--pick-up", "1", "1.0", "--drop-at", "2", *small]
            sweep += ["--hidden", "2", "3", "--epochs", "2", "--seeds", "1", "--sequences", "4",
                      "--episodes", "3", "--plant-epochs", "1", "--plant-rollout-epochs", "1"]
            board += ["--seeds", "900", "--payloads", "0", "1.5", "--duration", "3",
                      "--variants", "nominal", "friction-x2", "long-link"]
        commands, timings = [], {}
        counts = out / "arm-steps"  # each step's plants note what they simulate here
        shutil.rmtree(counts, ignore_errors=True)  # a resumed run counts afresh
        counts.mkdir()
        t0 = time.perf_counter()
        before = os.environ.get(ARM_STEPS_LOG)
        os.environ[ARM_STEPS_LOG] = str(counts / "PID figure.arm-steps")
        try:
            pid_figure(out)
        finally:
            if before is None:
                os.environ.pop(ARM_STEPS_LOG, None)
            else:
                os.environ[ARM_STEPS_LOG] = before
        timings["PID figure"] = time.perf_counter() - t0
        run_side_by_side(out, (("scoreboard", ["scoreboard"], board),
                               ("step", ["eval", "step"], step), ("sweep", ["sweep"], sweep),
                               ("load", ["eval", "load"], load)), commands, timings,
                         counts=counts)
        timings["total"] = time.perf_counter() - t0
        times = step_times(timings, counts)
        shutil.rmtree(counts)
        table = step_times_markdown(times)
        atomic_write_text(out / "step_times.md", "# Where the time goes\n\n" + table)
        print("\n" + table, flush=True)
        commands = [c.replace(str(out), str(folder.final)) for c in commands]
        commands.insert(0, f"python scripts/reproduce_paper.py{' --quick' if args.quick else ''}"
                           f"   # runs all of the following")
        report = write_report(out, commands, args.quick, timings)
        atomic_write_json(out / "manifest.json", manifest(
            {k: str(v) for k, v in vars(args).items() if not callable(v)}, commands=commands,
            timings_s=timings, step_times=times))
    print(f"\nwrote {folder.final / report.name} ({timings['total']:.0f} s)")
    return 0
