"""Every controller on one fixed suite of held-out cases: the controller scoreboard.

    python scripts/scoreboard.py                       # the default controllers, test seeds
    python scripts/scoreboard.py --seeds 7 8 9 10      # on references nobody tuned to
    python scripts/scoreboard.py --controllers pid ann my-gains.json --variants nominal

The suite (armsim/experiments/scoreboard.py): random-step references on the test seeds,
payloads 0-1.5 kg, the nominal plant and its variants, and a hold with a 1.2 kg pick-up and
drop; every case of a controller runs in one batched plant. Writes scoreboard.{md,csv,json}
(the headline, every metric per controller and variant, the claims table), cases.{csv,json}
(every metric of every case), scoreboard.png, step_detail.png and manifest.json.
"""

from __future__ import annotations

import argparse
import sys
import time

from armsim.errors import UserError
from armsim.experiments.cli import (
    add_output_args,
    command_line,
    controller_choice,
    integer,
    number,
    path_arg,
    payload_kg,
)

SCRIPT = "scoreboard.py"


def variant_name(text: str) -> str:
    from armsim.experiments.scoreboard import VARIANT_BY_NAME
    from controllers.registry import did_you_mean

    if text not in VARIANT_BY_NAME:
        raise argparse.ArgumentTypeError(f"unknown variant {text!r}"
                                         f"{did_you_mean(text, VARIANT_BY_NAME)}; allowed: "
                                         f"{', '.join(VARIANT_BY_NAME)}")
    return text


def arguments(p: argparse.ArgumentParser) -> None:
    from armsim.experiments.scoreboard import (
        DEFAULT_CONTROLLERS,
        DURATION_S,
        PAYLOADS_KG,
        VARIANTS,
    )
    from armsim.training.cases import TEST_SEEDS, TRAIN_SEEDS

    p.add_argument("--controllers", nargs="+", type=controller_choice,
                   default=list(DEFAULT_CONTROLLERS), metavar="NAME",
                   help="controllers, in this order: registered names, gains files (a path, "
                        "or a shipped name) or entry points 'module:Class' / 'file.py:Class' "
                        f"(default: {' '.join(DEFAULT_CONTROLLERS)})")
    p.add_argument("--gains", nargs="+", type=controller_choice, default=[], metavar="FILE",
                   help="gains files to add after --controllers")
    p.add_argument("--checkpoint", type=path_arg,
                   help="a checkpoint for the controllers that read its format")
    p.add_argument("--config", type=path_arg,
                   help="JSON experiment config: the plant the suite's variants are made from "
                        "(e.g. a fitted.json of `armsim identify`)")
    p.add_argument("--seeds", nargs="+", type=integer(0, 2**63 - 1), default=list(TEST_SEEDS),
                   metavar="SEED",
                   help=f"reference seeds, replacing the test seeds "
                        f"{' '.join(map(str, TEST_SEEDS))}; the training seeds "
                        f"{TRAIN_SEEDS[0]}-{TRAIN_SEEDS[-1]} are flagged")
    p.add_argument("--payloads", nargs="+", type=payload_kg, metavar="KG",
                   default=list(PAYLOADS_KG),
                   help=f"payloads, kg (default {' '.join(f'{x:g}' for x in PAYLOADS_KG)})")
    p.add_argument("--variants", nargs="+", type=variant_name, default=None, metavar="NAME",
                   help="plant variants (default: all): " + "; ".join(
                       f"{v.name}: {v.description}" for v in VARIANTS).replace("%", "%%"))
    p.add_argument("--duration", type=number(1, 3600), default=DURATION_S, metavar="S",
                   help=f"length of each reference, s (default {DURATION_S:g})")
    p.add_argument("--no-hold", action="store_true", help="skip the pick-up and drop case")
    p.add_argument("--no-figures", action="store_true", help="skip the PNGs")
    add_output_args(p, video=False)


def main(args) -> int:
    from armsim.experiments.experiment import build_controller, for_controller, load_config
    from armsim.experiments.scoreboard import (
        VARIANT_BY_NAME,
        VARIANTS,
        HoldCase,
        Suite,
        run_board,
        write_board,
    )
    from armsim.results import ResultsFolder, stage

    t0 = time.perf_counter()
    if len(set(args.seeds)) != len(args.seeds):
        raise UserError(f"--seeds: each seed once, got {' '.join(map(str, args.seeds))}")
    variants = VARIANTS if args.variants is None else tuple(
        VARIANT_BY_NAME[v] for v in dict.fromkeys(args.variants))
    suite = Suite(seeds=tuple(args.seeds), payloads_kg=tuple(dict.fromkeys(args.payloads)),
                  variants=variants, duration_s=args.duration,
                  hold=None if args.no_hold else HoldCase())
    choices = list(dict.fromkeys(args.controllers + args.gains))
    if suite.uses_train_seeds:
        print(f"warning: seeds {suite.uses_train_seeds} are training seeds: tuned "
              f"controllers have seen them", file=sys.stderr)
    base = load_config(args.config)
    for c in choices:  # a bad checkpoint, option or gains file fails before any output
        build_controller(for_controller(base, c, args.checkpoint))
    folder = ResultsFolder(args.out, "scoreboard-", args.overwrite)
    with folder:
        board = run_board(choices, suite, checkpoint=args.checkpoint, base=base,
                          log=lambda s: print(s, flush=True))
        stage("simulated")
        board.wall_s = time.perf_counter() - t0  # the whole command, imports included
        files = write_board(board, folder.path, command_line(SCRIPT, args.script_argv),
                            {"args": {k: str(v) for k, v in vars(args).items()
                                      if not callable(v)}}, figures=not args.no_figures)
        print((folder.path / "scoreboard.md").read_text().split("## Every headline")[0])
    print(f"wrote {len(files)} files to {folder.final}/ ({board.wall_s:.0f} s)")
    return 0
