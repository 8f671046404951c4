"""Train the study's neural controller (``ann-mrc``): identification data, NARX plant model,
model-reference controller. The logic lives in ``controllers.ann.train``; this parses
arguments and reports.

The shipped default checkpoint was made by (``--overwrite`` now that it exists):

    python scripts/train_ann.py --out controllers/ann/checkpoints/default.json

Outputs: the checkpoint (``NAME.json`` + ``NAME.npz``) at ``--out`` and, in the run folder
(``--run-dir``; default: ``--out`` when it is a folder, else a new folder under ``runs/``),
``dataset.npz`` + ``dataset.json``, ``losses.json``, ``losses.png`` and ``training.json``.
An existing checkpoint, or a folder that already holds files, is refused unless
``--overwrite``. Bad input exits with status 2 and a one-line message; Ctrl-C exits with
status 130 and writes no checkpoint (it is written, atomically, only at the end).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from armsim.errors import UserError
from armsim.experiments.cli import (
    ArgumentParser,
    check_output_dir,
    number,
    output_dir,
    path_arg,
    run_main,
    writable_dir,
)

PROG = "train_ann.py"
STUDY_ANN = "ann-mrc"  # the study's controller (armsim.experiments.scoreboard.STUDY_ANN)


def _int(low: int, high: int):
    return number(low, high, integer=True)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--hidden", type=_int(1, 1000), default=15,
                   help="controller hidden units, 1-1000 (15)")
    p.add_argument("--activation", choices=["sigmoid", "tanh"], default="sigmoid",
                   help="controller hidden activation (sigmoid, the study's equation 4)")
    p.add_argument("--epochs", type=_int(1, 100_000), default=500,
                   help="controller epochs, 1-100000 (500)")
    p.add_argument("--plant-epochs", type=_int(0, 100_000), default=None,
                   help="plant one-step epochs (40); a free-run phase follows")
    p.add_argument("--plant-rollout-epochs", type=_int(0, 100_000), default=None,
                   help="plant free-run (multi-step loss) epochs (20)")
    p.add_argument("--plant-hidden", type=_int(1, 1000), default=None,
                   help="plant hidden units (24)")
    p.add_argument("--episodes", type=_int(2, 10_000), default=None,
                   help="identification episodes of 20 s, 2-10000 (40)")
    p.add_argument("--sequences", type=_int(1, 100_000), default=None,
                   help="controller training reference sequences of 6 s (256)")
    p.add_argument("--batch-size", type=_int(1, 100_000), default=None,
                   help="sequences per step (256)")
    p.add_argument("--payload-range", nargs=2, type=number(0, 100), metavar=("LO", "HI"),
                   default=(0.0, 1.0), help="payload range in kg, 0 <= LO <= HI <= 100 (0 1)")
    p.add_argument("--seed", type=_int(0, 2**32 - 1), default=0,
                   help="seed for numpy and torch (0)")
    p.add_argument("--out", type=path_arg, default=None,
                   help="checkpoint NAME.json or a folder (default: a new folder in runs/)")
    p.add_argument("--run-dir", type=path_arg, default=None,
                   help="folder for dataset, losses and plots (see above)")
    p.add_argument("--overwrite", action="store_true",
                   help="allow replacing an existing checkpoint or a folder's files")
    p.add_argument("--threads", "--jobs", type=_int(1, 256), default=1, dest="threads",
                   help="torch threads, 1-256 (1 is fastest for these tiny networks)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p.parse_args(argv)


def build_config(args: argparse.Namespace):
    """TrainConfig from the arguments (raises UserError on bad values)."""
    from armsim.experiments import registry

    trainer = registry.trainer(STUDY_ANN)
    ExcitationConfig, PlantConfig = trainer.ExcitationConfig, trainer.PlantConfig  # noqa: N806
    TrainConfig = trainer.TrainConfig  # noqa: N806

    lo, hi = args.payload_range
    if not lo <= hi:
        raise UserError(f"--payload-range {lo:g} {hi:g}: LO must not exceed HI")
    exc_kw = {"payload_range_kg": (lo, hi), "seed": args.seed}
    if args.episodes is not None:
        exc_kw["n_episodes"] = args.episodes
    plant_kw = {}
    for arg, key in (("plant_epochs", "epochs"), ("plant_rollout_epochs", "rollout_epochs"),
                     ("plant_hidden", "hidden")):
        if getattr(args, arg) is not None:
            plant_kw[key] = getattr(args, arg)
    kw = {}
    if args.sequences is not None:
        kw["n_sequences"] = args.sequences
    if args.batch_size is not None:
        kw["batch_size"] = args.batch_size
    try:
        return TrainConfig(hidden=args.hidden, activation=args.activation, epochs=args.epochs,
                           payload_range_kg=(lo, hi), seed=args.seed,
                           excitation=ExcitationConfig(**exc_kw),
                           plant=replace(PlantConfig(), **plant_kw), **kw)
    except ValueError as exc:  # the configs' own checks (ValueError or ParamError)
        raise UserError(str(exc)) from None


def output_paths(out: Path | None, run_dir: Path | None, overwrite: bool = False
                 ) -> tuple[Path, Path]:
    """(checkpoint, run folder) following the rules in the module docstring; creates the
    folders. An existing checkpoint or a folder holding files needs ``overwrite``."""
    from armsim.experiments import registry

    checkpoint_paths = registry.trainer(STUDY_ANN).checkpoint_paths
    ckpt = None
    if out is not None and out.suffix in (".json", ".npz"):
        ckpt = out
        existing = [p for p in checkpoint_paths(out) if p.exists()]
        if existing and not overwrite:
            raise UserError(f"checkpoint {existing[0]} already exists; pass --overwrite to "
                            f"replace it, or choose another --out")
        writable_dir(out.parent)
    elif out is not None:
        run_dir = run_dir or out
        if run_dir.resolve() != out.resolve():
            if run_dir is not None:
                check_output_dir(run_dir, overwrite)  # both checked before either is made
            output_dir(out, "ann-", overwrite)
        ckpt = out / "controller.json"
    run_dir = output_dir(run_dir, "ann-", overwrite)
    return (ckpt or run_dir / "controller.json"), run_dir


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    cfg = build_config(args)
    import torch

    from armsim.experiments.training import run_training

    torch.set_num_threads(args.threads)
    checkpoint, run_dir = output_paths(args.out, args.run_dir, args.overwrite)
    try:
        run_training(cfg, checkpoint, run_dir, progress=not args.quiet)
    except KeyboardInterrupt:
        raise KeyboardInterrupt(f"interrupted; no checkpoint written (finished files in "
                                f"{run_dir}/ are complete)") from None
    return 0


def cli() -> None:
    run_main(main, PROG)


if __name__ == "__main__":
    cli()
