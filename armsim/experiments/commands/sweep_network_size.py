"""Network-size sweep, the study's Table 2: train the ANN controller at each hidden size and
seed, and measure the MSE in the plant model and in the MuJoCo closed loop.

    python scripts/sweep_network_size.py                  # 1 2 3 5 10 15 20 neurons, 3 seeds
    python scripts/sweep_network_size.py --jobs 2 --out runs/sweep
    python scripts/sweep_network_size.py --out runs/sweep # again: resumes, skips finished points

Each seed identifies one plant model (its own data), reused by every hidden size of that seed;
the controllers train together, one batched group per job (each point as if trained alone).
Writes to --out: table2.{md,csv,json} (mean +- std over seeds, the study's values beside),
points.{md,csv,json}, table2.png, plants/, points/ (a checkpoint and result per point) and
manifest.json. Interrupt it at any time (Ctrl-C): finished points are kept, and the same
command resumes.
"""

from __future__ import annotations

from pathlib import Path

from armsim.experiments.cli import (
    ArgumentParser,
    available_cores,
    number,
    path_arg,
    run_main,
)

PROG = "sweep_network_size.py"


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--hidden", type=number(1, 1000, integer=True), nargs="+",
                   default=[1, 2, 3, 5, 10, 15, 20], metavar="N",
                   help="hidden sizes (default 1 2 3 5 10 15 20; the study's: 5 10 15)")
    p.add_argument("--epochs", type=number(1, 100000, integer=True), default=500,
                   help="controller epochs (default 500, as the study)")
    p.add_argument("--seeds", type=number(1, 1000, integer=True), default=3,
                   help="number of seeds, 0..N-1 (default 3)")
    p.add_argument("--first-seed", type=number(0, 10**6, integer=True), default=0)
    p.add_argument("--activation", choices=["sigmoid", "tanh"], default="sigmoid")
    p.add_argument("--sequences", type=number(2, 100000, integer=True), default=256,
                   help="controller training sequences (default 256)")
    p.add_argument("--episodes", type=number(2, 10000, integer=True), default=40,
                   help="identification episodes per seed (default 40)")
    p.add_argument("--plant-epochs", type=number(0, 10000, integer=True), default=40,
                   help="plant-model one-step epochs (default 40)")
    p.add_argument("--plant-rollout-epochs", type=number(0, 10000, integer=True), default=20)
    p.add_argument("--jobs", type=number(1, 256, integer=True), default=available_cores(),
                   help=f"parallel worker processes, one batched training group each "
                        f"(default: the available cores, {available_cores()}); with --executor "
                        f"ray and no address, the CPUs of the local Ray instance")
    p.add_argument("--executor", choices=["local", "ray"], default="local",
                   help="local: a process pool on this machine (default); ray: Ray tasks")
    p.add_argument("--ray-address", default=None, metavar="auto|HOST:PORT",
                   help="a running Ray cluster (default: start a local Ray instance); the "
                        "--out folder must be shared by every node")
    p.add_argument("--out", type=path_arg, default=Path("runs") / "sweep_network_size",
                   help="results folder; rerunning with the same folder resumes "
                        "(default runs/sweep_network_size)")
    p.add_argument("--overwrite", action="store_true",
                   help="empty --out first (an armsim results folder) and start the sweep "
                        "afresh")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def sweep_config(args):
    from armsim.experiments.sweep import SweepConfig

    return SweepConfig(hidden_sizes=tuple(dict.fromkeys(args.hidden)), epochs=args.epochs,
                       seeds=tuple(range(args.first_seed, args.first_seed + args.seeds)),
                       activation=args.activation, n_sequences=args.sequences,
                       n_episodes=args.episodes, plant_epochs=args.plant_epochs,
                       plant_rollout_epochs=args.plant_rollout_epochs)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from armsim.errors import UserError
    from armsim.experiments.cli import output_dir, own_folder
    from armsim.experiments.executors import make_executor
    from armsim.experiments.results import manifest
    from armsim.experiments.sweep import run_sweep
    from armsim.io import atomic_write_json

    cfg = sweep_config(args)  # every flag is checked before any file is touched
    if args.ray_address and args.executor != "ray":
        raise UserError("--ray-address needs --executor ray")
    executor = make_executor(args.executor, args.jobs, args.ray_address)
    try:
        if hasattr(executor, "start"):  # a cluster that does not answer: before any file
            executor.start()
        out = output_dir(args.out, "sweep-", args.overwrite,
                         resume=own_folder("sweep_config.json"))
        summary = run_sweep(cfg, out.resolve(), executor, progress=not args.quiet)
    finally:
        if hasattr(executor, "shutdown"):
            executor.shutdown()
    atomic_write_json(out / "manifest.json", manifest(
        cfg.to_dict(), args={k: str(v) for k, v in vars(args).items()},
        wall_seconds_last_run=summary.get("wall_seconds_this_run"),
        trend_holds=summary.get("trend_holds"), failures=summary.get("failures")))
    if summary.get("markdown"):
        print(summary["markdown"])
        t = summary["trend_holds"]
        for key, where in (("plant_model_mse", "in the plant model"),
                           ("mujoco_reference_model_mse", "in the MuJoCo loop")):
            spread = "beyond" if t[key + "_beyond_spread"] else "not beyond"
            print(f"larger network, lower mean MSE {where}: {'yes' if t[key] else 'no'} "
                  f"({spread} the spread over seeds)")
    print(f"sweep took {summary['wall_seconds_this_run']:.0f} s; results in {out}/")
    return 1 if summary.get("failures") else 0


def cli() -> None:
    run_main(main, PROG)


if __name__ == "__main__":
    cli()
