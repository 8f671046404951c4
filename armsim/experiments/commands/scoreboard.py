"""Every controller on one fixed suite of held-out cases: the controller scoreboard.

    python scripts/scoreboard.py                       # the default controllers, test seeds
    python scripts/scoreboard.py --seeds 7 8 9 10      # on references nobody tuned to
    python scripts/scoreboard.py --controllers pid ann my-gains.json --variants nominal
    python scripts/scoreboard.py --plant xl330         # the XL330 twin (armsim prepare first)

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
    EXECUTOR_FLAGS,
    OUTPUT_FLAGS,
    add_executor_args,
    add_output_args,
    command_line,
    controller_choice,
    executor_of,
    integer,
    number,
    path_arg,
    payload_kg,
)

SCRIPT = "scoreboard.py"


def variant_name(text: str, by_name: dict | None = None) -> str:
    from armsim.experiments.scoreboard import VARIANT_BY_NAME
    from controllers.registry import did_you_mean

    by_name = VARIANT_BY_NAME if by_name is None else by_name
    if text not in by_name:
        raise UserError(f"--variants: unknown variant {text!r}{did_you_mean(text, by_name)}; "
                        f"allowed: {', '.join(by_name)}")
    return text


def arguments(p: argparse.ArgumentParser) -> None:
    from armsim.experiments.plants import add_plant_arg
    from armsim.experiments.scoreboard import (
        DEFAULT_CONTROLLERS,
        DURATION_S,
        PAYLOADS_KG,
        VARIANTS,
    )
    from armsim.training.cases import TEST_SEEDS, TRAIN_SEEDS

    p.add_argument("--controllers", nargs="+", type=controller_choice,
                   default=None, metavar="NAME",
                   help="controllers, in this order: registered names, gains files (a path, "
                        "or a shipped name) or entry points 'module:Class' / 'file.py:Class' "
                        f"(default: the plant's; re40: {' '.join(DEFAULT_CONTROLLERS)})")
    add_plant_arg(p)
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
                   default=None,
                   help=f"payloads, kg (default: the plant's; re40: "
                        f"{' '.join(f'{x:g}' for x in PAYLOADS_KG)})")
    p.add_argument("--variants", nargs="+", default=None, metavar="NAME",
                   help="plant variants (default: all of the plant's); re40's: " + "; ".join(
                       f"{v.name}: {v.description}" for v in VARIANTS).replace("%", "%%"))
    p.add_argument("--duration", type=number(1, 3600), default=DURATION_S, metavar="S",
                   help=f"length of each reference, s (default {DURATION_S:g})")
    p.add_argument("--no-hold", action="store_true", help="skip the pick-up and drop case")
    p.add_argument("--no-figures", action="store_true", help="skip the PNGs")
    add_executor_args(p, "controller")
    p.add_argument("--threads", type=integer(1, 256), default=None, metavar="N",
                   help="without --executor ray or --jobs: controllers side by side in this "
                        "process, each its own plant (default: the available cores; the same "
                        "numbers with any)")
    add_output_args(p, video=False)


def main(args) -> int:
    from armsim.experiments.experiment import build_controller, for_controller, load_config
    from armsim.experiments.plants import plant
    from armsim.experiments.scoreboard import Suite, run_board, write_board
    from armsim.results import ResultsFolder, stage

    t0 = time.perf_counter()
    if len(set(args.seeds)) != len(args.seeds):
        raise UserError(f"--seeds: each seed once, got {' '.join(map(str, args.seeds))}")
    spec = plant(args.plant)
    by_name = {v.name: v for v in spec.variants}
    variants = spec.variants if args.variants is None else tuple(
        by_name[variant_name(v, by_name)] for v in dict.fromkeys(args.variants))
    payloads = spec.payloads_kg if args.payloads is None else args.payloads
    suite = Suite(seeds=tuple(args.seeds), payloads_kg=tuple(dict.fromkeys(payloads)),
                  variants=variants, duration_s=args.duration,
                  hold=None if args.no_hold else spec.hold)
    given = list(spec.controllers) if args.controllers is None else args.controllers
    resolved = [spec.resolve(c) for c in dict.fromkeys(given + args.gains)]
    choices = [c for c, _ in resolved]
    options = {c: {**({} if c.lower().endswith(".json") else
                      spec.model_options(for_controller(spec.config, c).controller)), **o}
               for c, o in resolved}
    if suite.uses_train_seeds:
        print(f"warning: seeds {suite.uses_train_seeds} are training seeds: tuned "
              f"controllers have seen them", file=sys.stderr)
    if args.plant is not None and args.config is not None:
        raise UserError("give the plant as --plant or as --config, not both")
    base = load_config(args.config) if args.plant is None else spec.config
    for c in choices:  # a bad checkpoint, option or gains file fails before any output
        cfg = for_controller(base, c, args.checkpoint)
        build_controller(cfg.with_(options={**cfg.options, **options[c]}))
    with executor_of(args) as executor:  # a cluster that does not answer: before any file
        folder = ResultsFolder(args.out, "scoreboard-", args.overwrite)
        with folder:
            board = run_board(choices, suite, checkpoint=args.checkpoint, base=base,
                              log=lambda s: print(s, flush=True), executor=executor,
                              options={c: o for c, o in options.items() if o},
                              threads=args.threads)
            stage("simulated")
            board.wall_s = time.perf_counter() - t0  # the whole command, imports included
            # where it ran is no part of the command that remakes it (the same numbers)
            command = command_line(SCRIPT, args.script_argv,
                                   (*OUTPUT_FLAGS, *EXECUTOR_FLAGS, "--threads"))
            files = write_board(board, folder.path, command,
                                {"args": {k: str(v) for k, v in vars(args).items()
                                          if not callable(v)}}, figures=not args.no_figures)
            print((folder.path / "scoreboard.md").read_text().split("## Every headline")[0])
    print(f"wrote {len(files)} files to {folder.final}/ ({board.wall_s:.0f} s)")
    return 0
