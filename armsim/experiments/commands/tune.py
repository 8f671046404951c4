"""Tune a controller's gains on training cases only and write a gains file.

    python scripts/tune_pid.py --controller pid --out my-pid.json
    python scripts/tune_pid.py --controller pid2dof --kff-vel-range 0 3 --kff-acc-range 0 0.2 \\
        --cases randomized --out robust.json     # the neural controller's cases and loss
    python scripts/tune_pid.py --controller pid2dof --config fitted.json --out twin.json

Fits kp, ki and kd (and any other option given a range) of a vectorised controller to a
metric (default ReferenceModelMSE, the mean over the training cases) with scipy's
differential evolution, a whole population per batched plant run (armsim/training/tuning.py).
Only training reference seeds are allowed; with ``--cases randomized`` the cases are the
randomised plants, payload switches, sensor noise and holds the neural controller ``ann`` is
tuned on, scored by its loss. The gains file (controller, options, metric, cases, bounds,
optimiser, the command that made it) is read by every command that takes a controller. Same
command, same software: the same file, byte for byte.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from armsim.errors import UserError
from armsim.experiments.cli import (
    EXECUTOR_FLAGS,
    OUTPUT_FLAGS,
    add_executor_args,
    command_line,
    executor_of,
    integer,
    number,
    path_arg,
    payload_kg,
)

SCRIPT = "tune_pid.py"
RANGES = (("kp", "V/rad"), ("ki", "V/(rad*s)"), ("kd", "V/(rad/s), pid and pid2dof"),
          ("kff-vel", "V/(rad/s), pid2dof"), ("kff-acc", "V/(rad/s^2), pid2dof"),
          ("gamma-i", "kg/(V^2*s), ctff-adaptive"), ("gamma-e", "kg/(V^2*s), ctff-adaptive"),
          ("gamma-f", "N*m/(V^2*s), ctff-adaptive"), ("sigma0-rad", "rad, ctff-adaptive"),
          ("ki-exponent", "1, ctff-adaptive"))


def arguments(p: argparse.ArgumentParser) -> None:
    from armsim.training.cases import TRAIN_SEEDS
    from armsim.training.tuning import (
        CASE_METRICS,
        CASE_SETS,
        DEFAULT_BOUNDS,
        DEFAULT_PAYLOADS_KG,
        DEFAULT_SEEDS,
        TuningSpec,
    )

    d = TuningSpec()
    p.add_argument("--controller", default="pid",
                   help="a registered vectorised controller whose options are tuned "
                        "(pid, pid2dof, ctff, ctff-adaptive, ...; default pid)")
    p.add_argument("--metric", default=None,
                   help=f"metric to optimise, a key of armsim.metrics (default {d.metric}; "
                        f"SettledFraction is maximised, the others minimised); with --cases "
                        f"randomized only {CASE_METRICS['randomized']}, with --cases robust "
                        f"only {CASE_METRICS['robust']}, the defaults there")
    p.add_argument("--cases", choices=CASE_SETS, default="suite",
                   help="suite: the seeds and payloads below on the plant (default); "
                        "randomized: the neural controller's randomised tuning cases and loss; "
                        "robust: randomised cases on training structures (flexible joint, "
                        "free play, delay) with a limit-cycle penalty (the robust forms)")
    p.add_argument("--config", type=path_arg,
                   help="JSON experiment config of the plant to tune on (e.g. a fitted.json "
                        "of `armsim identify`; default: the datasheet plant)")
    from armsim.experiments.plants import add_plant_arg

    add_plant_arg(p)
    g = p.add_argument_group("bounds (LO == HI fixes an option; see armsim/training/tuning.py "
                             "for why these defaults)")
    for name, unit in RANGES:
        lo_hi = DEFAULT_BOUNDS.get(name.replace("-", "_"))
        g.add_argument(f"--{name}-range", type=number(0, 1e4), nargs=2, metavar=("LO", "HI"),
                           default=None,
                       help=unit + (f" (default {lo_hi[0]:g} {lo_hi[1]:g} where the "
                                    f"controller has it)" if lo_hi else
                                    " (default: not tuned)"))
    g.add_argument("--range", nargs=3, action="append", default=None,
                   metavar=("OPTION", "LO", "HI"),
                   help="bounds of any other option of the controller (repeatable)")
    p.add_argument("--max-ms", type=number(1, 100, low_open=True), default=None, metavar="MS",
                   help="margin constraint: the largest sensitivity peak Ms allowed on the "
                        "linearised training structures (armsim.training.loop_laws; e.g. 2); "
                        "a candidate beyond it pays a large cost (default: none)")
    g = p.add_argument_group("training cases")
    g.add_argument("--seeds", nargs="+", type=integer(0, 2**63 - 1),
                   default=list(DEFAULT_SEEDS), metavar="SEED",
                   help=f"training reference seeds, from {TRAIN_SEEDS[0]}-{TRAIN_SEEDS[-1]} "
                        f"(default {' '.join(map(str, DEFAULT_SEEDS))})")
    g.add_argument("--payloads", nargs="+", type=payload_kg, metavar="KG",
                   default=None,
                   help=f"payloads, kg (default: the plant's; re40: "
                        f"{' '.join(f'{x:g}' for x in DEFAULT_PAYLOADS_KG)})")
    g.add_argument("--duration", type=number(1, 3600), default=d.duration_s, metavar="S",
                   help=f"length of each training reference, s (default {d.duration_s:g})")
    g = p.add_argument_group("optimiser (scipy.optimize.differential_evolution)")
    g.add_argument("--maxiter", type=integer(0, 10000), default=d.maxiter,
                   help=f"generations (default {d.maxiter})")
    g.add_argument("--popsize", type=integer(1, 1000), default=d.popsize,
                   help=f"population per tuned option (default {d.popsize})")
    g.add_argument("--seed", type=integer(0, 2**32 - 1), default=d.seed,
                   help=f"optimiser seed (default {d.seed})")
    add_executor_args(p, "group of candidates (--shards)", shards=True)
    g = p.add_argument_group("output")
    g.add_argument("--name", default=None,
                   help="the label in tables (default: the --out file's name, never a shipped "
                        "controller's or gains file's name)")
    g.add_argument("--out", type=path_arg, required=True, metavar="FILE.json",
                   help="the gains file to write")
    g.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    g.add_argument("--quiet", action="store_true", help="no progress lines")


def default_name(out: Path) -> str:
    """A gains file's label by default: its file name, unless that is a name the project
    ships (a tuner's output must never pass for a shipped file in a table).

    Raises:
        UserError: the file name is a shipped controller or gains name.
    """
    from controllers import registry

    if out.stem in registry.shipped():
        raise UserError(f"--out {out}: {out.stem!r} is the name of a shipped controller or "
                        f"gains file; give --name for your own (e.g. --name my-{out.stem})")
    return out.stem


def main(args) -> int:
    from armsim.config import ExperimentConfig
    from armsim.training.tuning import (
        CASE_METRICS,
        DEFAULT_BOUNDS,
        Objective,
        TuningSpec,
        gains_record,
        tune_gains,
    )
    from controllers.registry import options_of, write_gains

    options = options_of(args.controller)
    bounds = {k: v for k, v in DEFAULT_BOUNDS.items() if k in options}
    for name, _ in RANGES:
        key = name.replace("-", "_")
        value = getattr(args, f"{key}_range")
        if value is None:
            continue
        if key not in options:
            raise UserError(f"--{name}-range: controller {args.controller} has no option "
                            f"{key!r}; its options: {', '.join(options) or 'none'}")
        bounds[key] = tuple(value)
    for option, lo, hi in args.range or ():
        try:
            bounds[option] = (float(lo), float(hi))
        except ValueError:
            raise UserError(f"--range {option} {lo} {hi}: LO and HI must be numbers") from None
    if not bounds and not args.range:
        raise UserError(f"controller {args.controller} has no option 'kp' (nor ki, kd or any "
                        f"other with a default range) to tune; give --range OPTION LO HI for "
                        f"one of its options: {', '.join(options) or 'none'}")
    for name, (lo, hi) in bounds.items():
        if lo > hi:
            raise UserError(f"--{name.replace('_', '-')}-range {lo:g} {hi:g}: LO must not "
                            f"exceed HI")
    from armsim.experiments.plants import plant as plant_of

    if args.plant is not None and args.config is not None:
        raise UserError("give the plant as --plant or as --config, not both")
    pspec = plant_of(args.plant)
    if pspec.source is not None and args.cases != "suite":
        raise UserError(f"--cases {args.cases}: the randomised cases are the datasheet "
                        f"plant's; on plant {pspec.name} tune on the suite cases")
    metric = args.metric or CASE_METRICS.get(args.cases, TuningSpec().metric)
    payloads = pspec.train_payloads_kg if args.payloads is None else args.payloads
    spec = TuningSpec(controller=args.controller, metric=metric, bounds=bounds,
                      fixed=pspec.model_options(args.controller),
                      seeds=tuple(args.seeds), payloads_kg=tuple(payloads),
                      duration_s=args.duration, maxiter=args.maxiter, popsize=args.popsize,
                      seed=args.seed, cases=args.cases, max_ms=args.max_ms)
    spec.check_scorable()  # before any plant is built
    out: Path = args.out
    if out.suffix.lower() != ".json":
        raise UserError(f"--out {out}: a gains file must end in .json")
    if out.is_dir():
        raise UserError(f"--out {out} is a folder; give a FILE.json")
    if out.exists() and not args.overwrite:
        raise UserError(f"--out {out} already exists; pass --overwrite to replace it")
    if not (out.parent if str(out.parent) else Path(".")).is_dir():
        raise UserError(f"--out {out}: the folder {out.parent} does not exist")
    name = args.name or default_name(out)
    plant = ExperimentConfig.from_file(args.config) if args.config else pspec.config
    with executor_of(args) as executor:
        objective = Objective(spec, plant.arm, plant.motor, plant.sensor, plant.sim,
                              shards=args.shards, executor=executor)
        result = tune_gains(spec, log=None if args.quiet else (lambda s: print(s, flush=True)),
                            objective=objective)
    tuned_on = None if args.config is None and pspec.source is None else {
        k: getattr(plant, k).to_dict() for k in ("arm", "motor", "sensor", "sim")}
    argv = args.script_argv + ([] if args.name else ["--name", name])  # rerun: the same file
    command = command_line(SCRIPT, argv, OUTPUT_FLAGS + EXECUTOR_FLAGS)
    write_gains(out, gains_record(result, name, command, tuned_on, objective, args.shards))
    gains = ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}"
                      for k, v in result.options.items())
    print(f"{name}: {gains}; {spec.metric} {result.value:.4g} on the training cases "
          f"({result.wall_s:.0f} s); wrote {out}")
    return 0
