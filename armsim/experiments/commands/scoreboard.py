"""The controller scoreboard: every controller on one fixed suite of held-out cases.

    python scripts/scoreboard.py                       # study PID, tuned PID, tuned 2-DOF PID, ANN
    python scripts/scoreboard.py --seeds 7 8 9 10      # on references nobody tuned to
    python scripts/scoreboard.py --controllers pid ann --gains my-gains.json

The suite (armsim/experiments/scoreboard.py): RandomStepsReference test seeds (levels +-0.7
rad held 1-3 s, 20 s), payloads 0-1.5 kg, the nominal plant and five variants (sensor noise
1e-3 and 5e-3 rad, friction x2, resistance +30 %, both), and a hold at 0.6 rad with a 1.2 kg
pick-up and drop; every case of a controller runs in one batched plant. Writes to --out:
scoreboard.{md,csv,json} (the headline table; every metric per controller and variant, mean
and worst case; the hold case), cases.{csv,json} (every metric of every case),
scoreboard.png, step_detail.png (angle, voltage and current right after a step) and
manifest.json.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from armsim.experiments.cli import (
    ArgumentParser,
    add_output_args,
    command_line,
    controller_choice,
    number,
    output_dir,
    run_main,
)

PROG = "scoreboard.py"


def variant_name(text: str) -> str:
    from armsim.experiments.scoreboard import VARIANT_BY_NAME

    if text not in VARIANT_BY_NAME:
        raise argparse.ArgumentTypeError(f"unknown variant {text!r}; allowed: "
                                          f"{', '.join(VARIANT_BY_NAME)}")
    return text


def build_parser() -> ArgumentParser:
    from armsim.experiments.scoreboard import (
        DEFAULT_CONTROLLERS,
        DURATION_S,
        PAYLOADS_KG,
        TEST_SEEDS,
        TRAIN_SEEDS,
    )

    p = ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--controllers", nargs="+", type=controller_choice,
                   default=list(DEFAULT_CONTROLLERS), metavar="NAME",
                   help="controllers, in this order: registered names, entry points "
                        "'module:Class' / 'file.py:Class', or gains files (a path, or a shipped "
                        f"name) (default: {' '.join(DEFAULT_CONTROLLERS)})")
    p.add_argument("--gains", nargs="+", type=controller_choice, default=[], metavar="FILE",
                   help="gains files (scripts/tune_pid.py) to add after --controllers")
    p.add_argument("--checkpoint", type=Path, help="ANN checkpoint (default: the shipped one)")
    p.add_argument("--seeds", nargs="+", type=number(0, 2**63 - 1, integer=True),
                   default=list(TEST_SEEDS), metavar="SEED",
                   help=f"reference seeds, replacing the test seeds "
                        f"{' '.join(map(str, TEST_SEEDS))}; the training seeds "
                        f"{TRAIN_SEEDS[0]}-{TRAIN_SEEDS[-1]} are flagged")
    p.add_argument("--payloads", nargs="+", type=number(0, 100), metavar="KG",
                   default=list(PAYLOADS_KG),
                   help=f"payloads, kg (default {' '.join(f'{x:g}' for x in PAYLOADS_KG)})")
    p.add_argument("--variants", nargs="+", type=variant_name, default=None, metavar="NAME",
                   help="plant variants (default: all; see the module armsim/experiments/"
                        "scoreboard.py)")
    p.add_argument("--duration", type=number(1, 3600), default=DURATION_S, metavar="S",
                   help=f"length of each reference, s (default {DURATION_S:g})")
    p.add_argument("--no-hold", action="store_true", help="skip the pick-up and drop case")
    p.add_argument("--no-figures", action="store_true", help="skip the PNGs")
    add_output_args(p, video=False)
    return p


def main(argv=None) -> int:
    t0 = time.perf_counter()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    from armsim.errors import UserError
    from armsim.experiments.scoreboard import (
        VARIANT_BY_NAME,
        VARIANTS,
        HoldCase,
        Suite,
        run_board,
        write_board,
    )

    if len(set(args.seeds)) != len(args.seeds):
        raise UserError(f"--seeds: each seed once, got {' '.join(map(str, args.seeds))}")
    variants = VARIANTS if args.variants is None else tuple(
        VARIANT_BY_NAME[v] for v in dict.fromkeys(args.variants))
    suite = Suite(seeds=tuple(args.seeds), payloads_kg=tuple(dict.fromkeys(args.payloads)),
                  variants=variants, duration_s=args.duration,
                  hold=None if args.no_hold else HoldCase())
    choices = list(dict.fromkeys(args.controllers + args.gains))
    if suite.uses_train_seeds:
        print(f"{PROG}: warning: seeds {suite.uses_train_seeds} are training seeds: tuned "
              f"controllers have seen them", file=sys.stderr)
    from armsim.experiments.config import ExperimentConfig
    from armsim.experiments.run import for_controller, make_controller

    for c in choices:  # a bad checkpoint, option or gains file fails before any output
        make_controller(for_controller(ExperimentConfig(), c, args.checkpoint))
    out = output_dir(args.out, "scoreboard-", args.overwrite)
    board = run_board(choices, suite, checkpoint=args.checkpoint,
                      log=lambda s: print(s, flush=True))
    board.wall_s = time.perf_counter() - t0  # the whole command, imports included
    command = command_line(PROG, argv)
    files = write_board(board, out, command, {"args": {k: str(v) if isinstance(v, Path) else v
                                                       for k, v in vars(args).items()}},
                        figures=not args.no_figures)
    print((out / "scoreboard.md").read_text().split("## Controllers")[0])
    print(f"wrote {len(files)} files to {out}/ ({time.perf_counter() - t0:.0f} s)")
    return 0


def cli() -> None:
    run_main(main, PROG)


if __name__ == "__main__":
    cli()
