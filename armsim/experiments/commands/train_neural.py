"""Train the neural-feedforward controller ``ann``: identification data from the batched
plant over randomised plants, the inverse-dynamics network (torch), its scalars by CMA-ES in
the batched MuJoCo loop, and a selection gate with the scoreboard's detectors. The logic lives
in ``controllers.ann_ff.train`` and ``armsim.experiments.training_neural``.

The shipped checkpoint was made by (``--overwrite`` now that it exists):

    python scripts/train_neural.py --out controllers/ann_ff/checkpoints/default.json

Outputs: the checkpoint (``NAME.json`` + ``NAME.npz``) at ``--out``, and ``progress.log`` and
``training.json`` (configuration, timings, every stage's report, a held-out check) in the run
folder (``--run-dir``; default: ``--out`` when it is a folder, else a new folder under
``runs/``). The same command rewrites the same checkpoint, byte for byte, on the same
software. An existing checkpoint, or a folder that already holds files, is refused unless
``--overwrite``. Bad input exits with status 2 and one line; Ctrl-C exits with status 130 and
writes no checkpoint.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from armsim.errors import UserError
from armsim.experiments.cli import (
    ArgumentParser,
    check_output_dir,
    command_line,
    number,
    output_dir,
    path_arg,
    run_main,
    writable_dir,
)

PROG = "train_neural.py"
CONTROLLER = "ann"


def _int(low: int, high: int):
    return number(low, high, integer=True)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    from armsim.experiments import registry

    d = registry.trainer(CONTROLLER).TrainConfig()
    p = ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--seed", type=_int(0, 2**32 - 1), default=d.seed,
                   help=f"shifts the identification draw; seeds the network and the CMA-ES "
                        f"({d.seed})")
    p.add_argument("--ident-cases", type=_int(1, 10_000), default=d.ident.n_cases,
                   help=f"identification arms of 20 s ({d.ident.n_cases})")
    p.add_argument("--hidden", type=_int(1, 1000), default=d.hidden,
                   help=f"tanh units per part of the network ({d.hidden})")
    p.add_argument("--train-samples", type=_int(100, 10**8), default=d.train_samples,
                   help=f"samples the network is fitted on ({d.train_samples})")
    p.add_argument("--epochs", type=_int(0, 100_000), default=d.epochs,
                   help=f"Adam epochs ({d.epochs})")
    p.add_argument("--lbfgs", type=_int(0, 100_000), default=d.lbfgs_iterations,
                   help=f"L-BFGS iterations after Adam ({d.lbfgs_iterations})")
    p.add_argument("--generations", type=_int(0, 10_000), default=d.generations,
                   help=f"CMA-ES generations ({d.generations})")
    p.add_argument("--popsize", type=_int(2, 1000), default=d.popsize,
                   help=f"CMA-ES candidates per generation ({d.popsize})")
    p.add_argument("--case-duration", type=number(5, 3600), default=d.ident.duration_s,
                   metavar="S", help=f"length of each identification and tuning case, s "
                                     f"({d.ident.duration_s:g})")
    p.add_argument("--gate-hold", type=number(1, 3600), default=d.gate_hold_s, metavar="S",
                   help=f"hold of each step of the selection gate, s ({d.gate_hold_s:g})")
    p.add_argument("--gate-seeds", type=_int(0, 2**32 - 1), nargs="*",
                   default=list(d.gate_seeds), metavar="SEED",
                   help=f"random-step references of the gate's second part, never the "
                        f"scoreboard's test seeds (armsim.randomization.SELECTION_SEEDS: "
                        f"{d.gate_seeds[0]}-{d.gate_seeds[-1]}; none given: skip it)")
    p.add_argument("--tuning-cases", type=_int(1, 10_000), default=d.tuning.n_cases,
                   help=f"randomised tuning cases (armsim.randomization.TUNING_CASES: "
                        f"{d.tuning.n_cases}; another number draws other cases)")
    p.add_argument("--out", type=path_arg, default=None,
                   help="checkpoint NAME.json or a folder (default: a new folder in runs/)")
    p.add_argument("--run-dir", type=path_arg, default=None,
                   help="folder for progress.log and training.json (see above)")
    p.add_argument("--overwrite", action="store_true",
                   help="allow replacing an existing checkpoint or a folder's files")
    p.add_argument("--no-check", action="store_true",
                   help="skip the held-out check after training")
    p.add_argument("--quiet", action="store_true", help="no progress lines on the terminal")
    args = p.parse_args(argv)
    from armsim.experiments.scoreboard import TEST_SEEDS

    if set(args.gate_seeds) & set(TEST_SEEDS):
        p.error(f"--gate-seeds: {sorted(set(args.gate_seeds) & set(TEST_SEEDS))} are the "
                f"scoreboard's test seeds; training must not see them")
    return args


def build_config(args: argparse.Namespace):
    from armsim.experiments import registry

    t = registry.trainer(CONTROLLER)
    d = t.TrainConfig()
    dur = args.case_duration
    return t.TrainConfig(seed=args.seed, ident=replace(d.ident, n_cases=args.ident_cases,
                                                       duration_s=dur),
                         hidden=args.hidden, train_samples=args.train_samples,
                         epochs=args.epochs, lbfgs_iterations=args.lbfgs,
                         generations=args.generations, popsize=args.popsize,
                         tuning=replace(d.tuning, n_cases=args.tuning_cases, duration_s=dur),
                         gate_hold_s=args.gate_hold, gate_seeds=tuple(args.gate_seeds))


def output_paths(out: Path | None, run_dir: Path | None, overwrite: bool = False
                 ) -> tuple[Path, Path]:
    """(checkpoint json, run folder), by train_ann.py's and train_rl.py's rules."""
    from armsim.experiments import registry

    paths = registry.trainer(CONTROLLER).checkpoint_paths
    if out is not None and out.suffix in (".json", ".npz"):
        existing = [p for p in paths(out) if p.exists()]
        if existing and not overwrite:
            raise UserError(f"checkpoint {existing[0]} already exists; pass --overwrite to "
                            f"replace it, or choose another --out")
        writable_dir(out.parent)
        if run_dir is not None:
            check_output_dir(run_dir, overwrite)
        return out.with_suffix(".json"), output_dir(run_dir, "ann-", overwrite)
    if out is not None:
        if run_dir is not None and run_dir.resolve() != out.resolve():
            check_output_dir(run_dir, overwrite)
        out = output_dir(out, "ann-", overwrite)
        return out / "controller.json", output_dir(run_dir, "ann-", overwrite) if run_dir \
            else out
    run = output_dir(run_dir, "ann-", overwrite)
    return run / "controller.json", run


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse_args(argv)
    cfg = build_config(args)
    from armsim.experiments.training_neural import train

    checkpoint, run_dir = output_paths(args.out, args.run_dir, args.overwrite)
    kept = [a for i, a in enumerate(argv)  # where the run folder goes is not part of it
            if not (a.split("=")[0] == "--run-dir" or (i and argv[i - 1] == "--run-dir"))]
    command = command_line(PROG, kept, drop=("--overwrite", "--quiet"))
    try:
        train(cfg, checkpoint, run_dir, command,
              log=None if args.quiet else (lambda s: print(s, flush=True)),
              check=not args.no_check)
    except KeyboardInterrupt:
        raise KeyboardInterrupt("interrupted; no checkpoint written") from None
    return 0


def cli() -> None:
    run_main(main, PROG)


if __name__ == "__main__":
    cli()
