"""Tune the gains of pid or pid2dof on training references only, and write a gains file.

    python scripts/tune_pid.py --controller pid --out my-pid.json
    python scripts/tune_pid.py --controller pid2dof --metric HoldOffset --kd-range 0 0 --out f.json
    python scripts/tune_pid.py --controller pid2dof --kff-vel-range 0 3 --kff-acc-range 0 0.2 \
        --cases randomized --out robust.json     # the neural controller's cases and loss

Fits kp, ki and kd (and, for pid2dof, the feedforward gains if given a range) to a metric
(default ReferenceModelMSE, the mean over the training cases) with scipy's differential
evolution, a whole population per batched plant run (armsim/experiments/tuning.py). Only
training reference seeds are allowed (the scoreboard's test seeds are refused); with
``--cases randomized`` the cases are instead the randomised plants, payload switches, sensor
noise and holds the neural controller ``ann`` is tuned on, scored by the same loss
(TrackingLoss, armsim/randomization.py). Writes the
gains file (JSON: controller, options, metric, cases, bounds, optimiser, the command that
made it) that run_arm.py --gains, the eval scripts and the scoreboard read. Same command,
same software: the same file, byte for byte.
"""

from __future__ import annotations

import sys
from pathlib import Path

from armsim.experiments.cli import ArgumentParser, command_line, number, run_main

PROG = "tune_pid.py"
RANGES = (("kp", "V/rad"), ("ki", "V/(rad*s)"), ("kd", "V/(rad/s)"),
          ("kff-vel", "V/(rad/s), pid2dof only"), ("kff-acc", "V/(rad/s^2), pid2dof only"))


def build_parser() -> ArgumentParser:
    from armsim.experiments.scoreboard import TRAIN_SEEDS
    from armsim.experiments.tuning import (
        CASE_SETS,
        DEFAULT_BOUNDS,
        DEFAULT_PAYLOADS_KG,
        DEFAULT_SEEDS,
        RANDOM_METRIC,
        TuningSpec,
    )

    d = TuningSpec()
    p = ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--controller", choices=["pid", "pid2dof"], default="pid",
                   help="the controller whose gains are tuned (default pid)")
    p.add_argument("--metric", default=None,
                   help=f"metric to optimise, a key of armsim.metrics (default {d.metric}; "
                        f"SettledFraction is maximised, the others minimised); with --cases "
                        f"randomized only {RANDOM_METRIC}, the default there")
    p.add_argument("--cases", choices=CASE_SETS, default="suite",
                   help="suite: the seeds and payloads below on the nominal plant (default); "
                        "randomized: the neural controller's randomised tuning cases "
                        "(armsim.randomization.TUNING_CASES) and its loss")
    g = p.add_argument_group("gain bounds (LO == HI fixes a gain; see armsim/experiments/"
                             "tuning.py for why these defaults)")
    for name, unit in RANGES:
        key = name.replace("-", "_")
        lo_hi = DEFAULT_BOUNDS.get(key)
        g.add_argument(f"--{name}-range", type=number(0, 1e4), nargs=2, metavar=("LO", "HI"),
                       default=None if lo_hi is None else list(lo_hi),
                       help=f"{unit}" + (f" (default {lo_hi[0]:g} {lo_hi[1]:g})" if lo_hi
                                         else " (default: not tuned, 0)"))
    g = p.add_argument_group("training cases (nominal plant)")
    g.add_argument("--seeds", nargs="+", type=number(0, 2**63 - 1, integer=True),
                   default=list(DEFAULT_SEEDS), metavar="SEED",
                   help=f"training reference seeds, from {TRAIN_SEEDS[0]}-{TRAIN_SEEDS[-1]} "
                        f"(default {' '.join(map(str, DEFAULT_SEEDS))})")
    g.add_argument("--payloads", nargs="+", type=number(0, 100), metavar="KG",
                   default=list(DEFAULT_PAYLOADS_KG),
                   help=f"payloads, kg (default {' '.join(f'{x:g}' for x in DEFAULT_PAYLOADS_KG)}"
                        f", the ANN's training range)")
    g.add_argument("--duration", type=number(1, 3600), default=d.duration_s, metavar="S",
                   help=f"length of each training reference, s (default {d.duration_s:g})")
    g = p.add_argument_group("optimiser (scipy.optimize.differential_evolution)")
    g.add_argument("--maxiter", type=number(0, 10000, integer=True), default=d.maxiter,
                   help=f"generations (default {d.maxiter})")
    g.add_argument("--popsize", type=number(1, 1000, integer=True), default=d.popsize,
                   help=f"population per tuned gain (default {d.popsize})")
    g.add_argument("--seed", type=number(0, 2**32 - 1, integer=True), default=d.seed,
                   help=f"optimiser seed (default {d.seed})")
    g = p.add_argument_group("output")
    g.add_argument("--name", default=None,
                   help="the label in tables (default: CONTROLLER-tuned)")
    g.add_argument("--out", type=Path, required=True, metavar="FILE.json",
                   help="the gains file to write")
    g.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    g.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    from armsim.errors import UserError
    from armsim.experiments.cli import writable_dir
    from armsim.experiments.gains import write
    from armsim.experiments.tuning import RANDOM_METRIC, TuningSpec, gains_record, tune

    bounds = {}
    for name, _ in RANGES:
        value = getattr(args, f"{name.replace('-', '_')}_range")
        if value is None:
            continue
        lo, hi = value
        if lo > hi:
            raise UserError(f"--{name}-range {lo:g} {hi:g}: LO must not exceed HI")
        if name.startswith("kff") and args.controller != "pid2dof":
            raise UserError(f"--{name}-range applies to --controller pid2dof only")
        bounds[name.replace("-", "_")] = (lo, hi)
    metric = args.metric or (RANDOM_METRIC if args.cases == "randomized" else
                             TuningSpec().metric)
    spec = TuningSpec(controller=args.controller, metric=metric, bounds=bounds,
                      seeds=tuple(args.seeds), payloads_kg=tuple(args.payloads),
                      duration_s=args.duration, maxiter=args.maxiter, popsize=args.popsize,
                      seed=args.seed, cases=args.cases)
    out = args.out
    if out.suffix.lower() != ".json":
        raise UserError(f"--out {out}: a gains file must end in .json")
    if out.is_dir():
        raise UserError(f"--out {out} is a folder; give a FILE.json")
    if out.exists() and not args.overwrite:
        raise UserError(f"--out {out} already exists; pass --overwrite to replace it")
    writable_dir(out.parent if str(out.parent) else Path("."))
    result = tune(spec, log=None if args.quiet else (lambda s: print(s, flush=True)))
    name = args.name or f"{args.controller}-tuned"
    record = gains_record(result, name, command_line(PROG, argv))
    write(out, record)
    gains = ", ".join(f"{k}={v:.6g}" for k, v in result.options.items())
    print(f"{name}: {gains}; {spec.metric} {result.value:.4g} on the training cases "
          f"({result.wall_s:.0f} s); wrote {out}")
    return 0


def cli() -> None:
    run_main(main, PROG)


if __name__ == "__main__":
    cli()
