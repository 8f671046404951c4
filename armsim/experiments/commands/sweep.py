"""The network-size sweep (the study's Table 2): hidden sizes x seeds at 500 epochs, the MSE in
the plant model and in the MuJoCo loop, on a laptop or a Ray cluster; resumable.

    python scripts/sweep_network_size.py --jobs 2 --out runs/sweep
    python scripts/sweep_network_size.py --executor ray --ray-address auto --out /shared/sweep

Points are written into a temporary folder beside --out as they finish; rerunning the same
command after a stop continues it (finished points are skipped), and the folder takes its
name when every point is done. A finished sweep rerun prints its table.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from armsim.errors import TrainingError, UserError
from armsim.experiments.cli import integer, path_arg


def arguments(p: argparse.ArgumentParser) -> None:
    from armsim.io import available_cores

    p.add_argument("--hidden", type=integer(1, 1000), nargs="+",
                   default=[1, 2, 3, 5, 10, 15, 20], metavar="N",
                   help="hidden sizes (default 1 2 3 5 10 15 20; the study's: 5 10 15)")
    p.add_argument("--epochs", type=integer(1, 100000), default=500,
                   help="controller epochs (default 500, as the study)")
    p.add_argument("--seeds", type=integer(1, 1000), default=3,
                   help="number of seeds, FIRST..FIRST+N-1 (default 3)")
    p.add_argument("--first-seed", type=integer(0, 10**6), default=0,
                   help="the first seed (default 0)")
    p.add_argument("--activation", choices=["sigmoid", "tanh"], default="sigmoid",
                   help="hidden activation (sigmoid, the study's)")
    p.add_argument("--sequences", type=integer(2, 100000), default=256,
                   help="controller training sequences (default 256)")
    p.add_argument("--episodes", type=integer(2, 10000), default=40,
                   help="identification episodes per seed (default 40)")
    p.add_argument("--plant-epochs", type=integer(0, 10000), default=40,
                   help="plant-model one-step epochs (default 40)")
    p.add_argument("--plant-rollout-epochs", type=integer(0, 10000), default=20,
                   help="plant-model free-run epochs (default 20)")
    p.add_argument("--jobs", type=integer(1, 256), default=available_cores(),
                   help=f"parallel worker processes, one batched training group each "
                        f"(default: the available cores, {available_cores()})")
    p.add_argument("--executor", choices=["local", "ray"], default="local",
                   help="local: a process pool on this machine (default); ray: Ray tasks")
    p.add_argument("--ray-address", "--address", dest="ray_address", default=None,
                   metavar="auto|HOST:PORT",
                   help="a running Ray cluster (default: start a local Ray instance); --out "
                        "must be on a file system every node mounts")
    p.add_argument("--out", type=path_arg, default=Path("runs") / "sweep_network_size",
                   help="results folder; rerunning with the same folder resumes (default "
                        "runs/sweep_network_size)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace a finished sweep at --out and start afresh")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def main(args) -> int:
    import json

    from armsim.executors import make_executor
    from armsim.experiments.sweep import SweepConfig, run_sweep
    from armsim.io import atomic_write_json, read_json
    from armsim.results import MARKER, ResultsFolder, manifest, partial_stem

    cfg = SweepConfig(hidden_sizes=tuple(dict.fromkeys(args.hidden)), epochs=args.epochs,
                      seeds=tuple(range(args.first_seed, args.first_seed + args.seeds)),
                      activation=args.activation, n_sequences=args.sequences,
                      n_episodes=args.episodes, plant_epochs=args.plant_epochs,
                      plant_rollout_epochs=args.plant_rollout_epochs)
    if args.ray_address and args.executor != "ray":
        raise UserError("--ray-address needs --executor ray")
    done = args.out / "sweep_config.json"
    if done.is_file() and not args.overwrite:
        have = read_json(done, UserError, what="sweep configuration")
        if not isinstance(have, dict):
            raise UserError(f"{done}: not a sweep configuration (a JSON object); use "
                            f"--overwrite to start the sweep afresh, or another --out")
        want = json.loads(json.dumps(cfg.to_dict()))
        if have != want:
            diff = sorted(k for k in set(have) | set(want) if have.get(k) != want.get(k))
            raise UserError(f"{args.out} holds a sweep with other settings "
                            f"({', '.join(diff[:10])}); use another --out, or --overwrite to "
                            f"start it afresh")
        reopened = args.out.parent / partial_stem(args.out.name)
        os.rename(args.out, reopened)  # reopened: every point is checked and a damaged or
        # missing one runs again; the marker says this project made the folder
        (reopened / MARKER).write_text(f"{os.getpid()}\n")
    executor = make_executor(args.executor, args.jobs, args.ray_address)
    try:
        if hasattr(executor, "start"):  # a cluster that does not answer: before any file
            executor.start()
        folder = ResultsFolder(args.out, "sweep-", args.overwrite, resume=True)
        with folder:
            summary = run_sweep(cfg, folder.path.resolve(), executor,
                                progress=not args.quiet)
            if summary.get("failures"):
                raise TrainingError(f"{len(summary['failures'])} point(s) failed twice; rerun the "
                                f"command to retry them: {summary['failures'][0]}")
            atomic_write_json(folder.path / "manifest.json", manifest(
                cfg.to_dict(), args={k: str(v) for k, v in vars(args).items()
                                     if not callable(v)},
                wall_seconds_last_run=summary.get("wall_seconds_this_run"),
                trend_holds=summary.get("trend_holds")))
    finally:
        if hasattr(executor, "shutdown"):
            executor.shutdown()
    if summary.get("markdown"):
        print(summary["markdown"])
        t = summary["trend_holds"]
        for key, where in (("plant_model_mse", "in the plant model"),
                           ("mujoco_reference_model_mse", "in the MuJoCo loop")):
            print(f"larger network, lower mean MSE {where}: {'yes' if t[key] else 'no'} "
                  f"({'beyond' if t[key + '_beyond_spread'] else 'not beyond'} the spread "
                  f"over seeds)")
    print(f"sweep took {summary['wall_seconds_this_run']:.0f} s; results in {folder.final}/")
    return 0
