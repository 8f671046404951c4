"""Train the neural controller: identification data, NARX plant model, model-reference
controller. The logic lives in ``controllers.ann.train``; this parses arguments and reports.

The shipped default checkpoint was made by:

    python scripts/train_ann.py --out controllers/ann/checkpoints/default.json

Outputs: the checkpoint (``NAME.json`` + ``NAME.npz``) at ``--out`` and, in the run folder
(``--run-dir``; default: ``--out`` when it is a folder, else a new folder under ``runs/``),
``dataset.npz`` + ``dataset.json``, ``losses.json``, ``losses.png`` and ``training.json``.
Bad input exits with status 2 and a one-line message.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage block
        self.exit(2, f"{self.prog}: error: {message}\n")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = _Parser(prog="train_ann.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--hidden", type=int, default=15, help="controller hidden units (15)")
    p.add_argument("--activation", choices=["sigmoid", "tanh"], default="sigmoid",
                   help="controller hidden activation (sigmoid, the study's equation 4)")
    p.add_argument("--epochs", type=int, default=500, help="controller epochs (500)")
    p.add_argument("--plant-epochs", type=int, default=None,
                   help="plant one-step epochs (40); a free-run phase follows")
    p.add_argument("--plant-rollout-epochs", type=int, default=None,
                   help="plant free-run (multi-step loss) epochs (20)")
    p.add_argument("--plant-hidden", type=int, default=None, help="plant hidden units (24)")
    p.add_argument("--episodes", type=int, default=None,
                   help="identification episodes of 20 s (40)")
    p.add_argument("--sequences", type=int, default=None,
                   help="controller training reference sequences of 6 s (256)")
    p.add_argument("--batch-size", type=int, default=None, help="sequences per step (256)")
    p.add_argument("--payload-range", nargs=2, type=float, metavar=("LO", "HI"),
                   default=(0.0, 1.0), help="payload range in kg (0 1)")
    p.add_argument("--seed", type=int, default=0, help="seed for numpy and torch (0)")
    p.add_argument("--out", type=Path, default=None,
                   help="checkpoint NAME.json or a folder (default: a new folder in runs/)")
    p.add_argument("--run-dir", type=Path, default=None,
                   help="folder for dataset, losses and plots (see above)")
    p.add_argument("--threads", "--jobs", type=int, default=1, dest="threads",
                   help="torch threads (1 is fastest for these tiny networks)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p.parse_args(argv)


def build_config(args: argparse.Namespace):
    """TrainConfig from the arguments (raises ValueError on bad values)."""
    from controllers.ann.data import ExcitationConfig
    from controllers.ann.plant import PlantConfig
    from controllers.ann.train import TrainConfig

    lo, hi = args.payload_range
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
    if args.threads < 1:
        raise ValueError(f"--threads must be >= 1, got {args.threads}")
    return TrainConfig(hidden=args.hidden, activation=args.activation, epochs=args.epochs,
                       payload_range_kg=(lo, hi), seed=args.seed,
                       excitation=ExcitationConfig(**exc_kw),
                       plant=replace(PlantConfig(), **plant_kw), **kw)


def output_paths(out: Path | None, run_dir: Path | None) -> tuple[Path, Path]:
    """(checkpoint, run folder) following the rules in the module docstring."""
    from armsim.results import new_run_dir

    if out is not None and out.suffix not in (".json", ".npz"):
        run_dir = run_dir or out
        out = out / "controller.json"
    if run_dir is None:
        run_dir = new_run_dir("runs", prefix="ann-")
    return (out or run_dir / "controller.json"), run_dir


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        cfg = build_config(args)
    except ValueError as exc:
        print(f"train_ann.py: error: {exc}", file=sys.stderr)
        return 2
    import torch

    from controllers.ann.train import run_training

    torch.set_num_threads(args.threads)
    try:
        checkpoint, run_dir = output_paths(args.out, args.run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        checkpoint.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"train_ann.py: error: cannot create the output folder: {exc}", file=sys.stderr)
        return 2
    run_training(cfg, checkpoint, run_dir, progress=not args.quiet)
    return 0


if __name__ == "__main__":
    sys.exit(main())
