"""Regenerate every figure and table of the study on our plant into one folder, with a
REPORT.md that embeds them, puts the study's numbers beside ours and says where they differ.

    python scripts/reproduce_paper.py            # full: 390 s of CPU time, 2 cores or more
    python scripts/reproduce_paper.py --quick    # a first look in a minute

It runs side by side, and lists in the report: scoreboard.py (every controller, the study
PID, the tuned PID and 2-DOF PID and the ANNs, on held-out references; the study's claims are
judged from it), eval_step.py (PID step, cf. Figure 4; ANN on random steps, cf. Figure 9),
sweep_network_size.py (Table 2) and eval_load.py (load robustness). The sweep is resumable:
rerunning with the same --out skips what is finished.
"""

from __future__ import annotations

import argparse
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

from armsim.experiments.cli import (
    ArgumentParser,
    available_cores,
    number,
    output_dir,
    own_folder,
    path_arg,
    run_main,
)

PROG = "reproduce_paper.py"


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true",
                   help="short training (50 epochs, 1 seed, fewer sequences), coarse grids")
    p.add_argument("--out", type=path_arg, default=None,
                   help="results folder (default runs/paper, or runs/paper-quick)")
    p.add_argument("--jobs", type=number(1, 256, integer=True), default=available_cores(),
                   help=f"parallel processes for the sweep and for the evaluations (default: "
                        f"the available cores, {available_cores()})")
    p.add_argument("--threads", type=number(1, 256, integer=True), default=available_cores(),
                   help=f"threads for the batched runs (default: the available cores, "
                        f"{available_cores()})")
    p.add_argument("--no-video", action="store_true", help="skip the MP4s")
    p.add_argument("--smoke", action="store_true", help=argparse.SUPPRESS)  # tests: tiny runs
    return p


def pid_figure(out: Path) -> None:
    """The study's PID on our plant, with python-control's linear prediction."""
    import control as ct
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from armsim.experiments import registry
    from armsim.io import atomic_savefig, atomic_write_json
    from armsim.linear import pid_closed_loop, plant_ss
    from armsim.metrics import tracking_metrics
    from armsim.params import ArmParams, SimConfig
    from armsim.plant import Plant
    from armsim.references import StepReference

    arm = ArmParams(payload_kg=0.5)
    plant = Plant(arm, config=SimConfig(duration_s=8.0))
    t_step = 0.5
    pid = registry.make_controller("pid", 1e-3, plant.motors[0].supply_voltage_v)  # study gains
    tr = plant.run(pid, StepReference(0.0, 0.5, t_step))
    loop = pid_closed_loop(plant_ss(arm, plant.motors[0]), pid.kp, pid.ki, pid.kd, pid.tau_d)
    after = tr.time_s >= t_step
    y_lin = np.zeros_like(tr.time_s)
    y_lin[after] = 0.5 * np.squeeze(ct.step_response(loop, T=tr.time_s[after] - t_step).outputs)
    m_sim = tracking_metrics(tr.time_s, tr.reference_rad, tr.angle_rad)
    m_lin = tracking_metrics(tr.time_s, tr.reference_rad, y_lin)
    fig, ax = plt.subplots(figsize=(7.5, 4))
    ax.plot(tr.time_s, tr.reference_rad, "k--", lw=1, label="reference")
    ax.plot(tr.time_s, tr.angle_rad, lw=1.8,
            label=f"MuJoCo + motor model, PID {pid.kp:g}/{pid.ki:g}/{pid.kd:g}")
    ax.plot(tr.time_s, y_lin, lw=1.2, ls="-.", label="python-control linear model")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("angle (rad)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("PID step response at 0.5 kg (cf. the study's Figure 4)")
    fig.tight_layout()
    atomic_savefig(fig, out / "fig4_pid_step.png", dpi=110)
    plt.close(fig)
    keep = ("RiseTime", "SettlingTime", "Overshoot", "SteadyStateError")
    atomic_write_json(out / "fig4_pid_step.json", {"sim": {k: m_sim[k] for k in keep},
                                                   "linear": {k: m_lin[k] for k in keep}})


def run_side_by_side(out: Path, steps, commands: list[str], timings: dict,
                     grace_s: float = 30.0) -> int:
    """Run the commands at once, each its own process (the evaluations are one process each
    and the sweep's workers leave cores idle between its stages: side by side they fill
    them). Each command's output goes to ``out/NAME.log`` and is printed when it ends; the
    first failure stops the others. Ctrl-C or SIGTERM here is passed on to every child (it
    cleans up as any script does) and waited for, so no child outlives this script."""
    from armsim.io import signals_deferred

    running = {}
    try:
        for name, cmd in steps:
            line = "python " + " ".join(shlex.quote(c) for c in [f"scripts/{cmd[0]}",
                                                                 *cmd[1:]])
            commands.append(line)
            module = f"armsim.experiments.commands.{cmd[0].removesuffix('.py')}"
            log = (out / f"{name}.log").open("w")
            with signals_deferred():  # known to the cleanup below before a signal can cut in
                proc = subprocess.Popen([sys.executable, "-m", module, *cmd[1:]], stdout=log,
                                        stderr=subprocess.STDOUT)
                running[name] = (proc, time.perf_counter(), log, line)
        while running:
            for name, (proc, t, log, line) in list(running.items()):
                rc = proc.poll()
                if rc is None:
                    continue
                timings[name] = time.perf_counter() - t
                log.close()
                del running[name]
                print(f"\n== {line}   ({timings[name]:.0f} s)\n"
                      f"{(out / f'{name}.log').read_text()}", flush=True)
                if rc != 0:
                    print(f"{PROG}: error: {line.split()[1]} exited {rc}; the report is not "
                          f"written", file=sys.stderr)
                    return rc
            time.sleep(0.1)
        return 0
    finally:
        from armsim.experiments.cli import received_signal

        for proc, _, _, _ in running.values():
            if proc.poll() is None:
                proc.send_signal(received_signal() or signal.SIGTERM)
        for proc, _, log, _ in running.values():
            try:
                proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            log.close()


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from armsim.experiments.report import write_report
    from armsim.experiments.results import manifest
    from armsim.io import atomic_write_json

    out = output_dir(args.out or Path("runs") / ("paper-quick" if args.quick else "paper"),
                     "paper-", resume=own_folder("REPORT.md"))
    video = ["--no-video"] if args.no_video else []
    step = ["eval_step.py", "--out", f"{out}/step", "--overwrite", *video]
    load = ["eval_load.py", "--out", f"{out}/load", "--overwrite", *video]
    sweep = ["sweep_network_size.py", "--out", f"{out}/sweep", "--jobs", str(args.jobs),
             "--quiet"]
    board = ["scoreboard.py", "--out", f"{out}/scoreboard", "--overwrite"]
    load += ["--threads", str(args.threads)]
    if args.quick:
        step += ["--random-duration", "20"]
        load += ["--payloads", "0", "0.5", "1", "1.5", "2"]
        sweep += ["--epochs", "50", "--seeds", "1", "--sequences", "64", "--episodes", "12",
                  "--plant-epochs", "15", "--plant-rollout-epochs", "5"]
        board += ["--payloads", "0", "0.5", "1", "1.5"]  # the full suite's payloads: 80 s
    if args.smoke:
        step += ["--random-duration", "3", "--step-duration", "2", "--fps", "5", "--width",
                 "160", "--height", "120"]
        load += ["--payloads", "0", "1.5", "--grid-duration", "2", "--change-duration", "3",
                 "--pick-up", "1", "1.0", "--drop-at", "2", "--fps", "5", "--width", "160",
                 "--height", "120"]
        sweep += ["--hidden", "2", "3", "--epochs", "2", "--seeds", "1", "--sequences", "4",
                  "--episodes", "3", "--plant-epochs", "1", "--plant-rollout-epochs", "1"]
        board += ["--seeds", "900", "--payloads", "0", "1.5", "--duration", "3"]
    commands, timings = [], {}
    t0 = time.perf_counter()
    pid_figure(out)
    timings["PID figure"] = time.perf_counter() - t0
    rc = run_side_by_side(out, (("scoreboard", board), ("step", step), ("sweep", sweep),
                                ("load", load)), commands, timings)
    if rc != 0:
        return rc
    timings["total"] = time.perf_counter() - t0
    commands.insert(0, f"python scripts/reproduce_paper.py{' --quick' if args.quick else ''}"
                       f"   # runs all of the following")
    report = write_report(out, commands, args.quick, timings)
    atomic_write_json(out / "manifest.json", manifest(
        {k: str(v) for k, v in vars(args).items()}, commands=commands, timings_s=timings))
    print(f"\nwrote {report} ({timings['total']:.0f} s)")
    return 0


def cli() -> None:
    run_main(main, PROG)


if __name__ == "__main__":
    cli()
