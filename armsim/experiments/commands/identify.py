"""Fit the plant's physical parameters to a record of a real motor, and write the fitted twin.

Examples:
    python scripts/identify.py record.csv --out fit/
    python scripts/identify.py record.csv --out fit/ --config my_bench.json
    python scripts/identify.py record.csv --out fit/ --free resistance_ohm payload_kg \
        link_mass_kg

The record is a CSV with the columns time_s, voltage_v, angle_rad and, if the drive reports
it, current_a (any sample rate; the voltage is held from each sample to the next; start with
the arm at rest). Its voltage is replayed through the plant and the free parameters fitted
with scipy's least_squares (armsim/training/identify.py). Writes to --out: fitted.json (an
experiment config: run_arm.py --config fitted.json runs the twin), fit.md (values, standard
errors, correlations, identifiable combinations, residuals), fit.png and manifest.json.
See docs/identification.md. A bad record or flag exits with status 2 and one line; a fit
whose twin stays above the record's noise floor writes its folder marked failed (fit.md's
verdict, manifest.json's fit.failed) and exits with status 1 and one line.
"""

from __future__ import annotations

import argparse
import sys

from armsim.experiments.cli import add_output_args, command_line, integer, number, path_arg

SCRIPT = "identify.py"


def arguments(p: argparse.ArgumentParser) -> None:
    from armsim.training.identify import DEFAULT_FREE, PARAMETERS

    p.epilog = ("The record: a CSV with columns time_s, voltage_v, angle_rad and "
                "optionally current_a; any sample rate; the voltage held from "
                "each sample to the next; start at rest at 0 V. Writes to --out "
                "fitted.json (run_arm.py/tune_pid.py --config fitted.json runs "
                "the twin), fit.md, fit.png and manifest.json. Parameters not "
                "fitted keep the --config file's value, else the datasheet's "
                "(maxon RE 40 + GP 42 C 43:1, 0.3 m link). See "
                "docs/identification.md.")
    p.add_argument("record", type=path_arg, metavar="RECORD.csv",
                   help="the record: time_s, voltage_v, angle_rad[, current_a]")
    p.add_argument("--free", nargs="+", default=None, metavar="NAME",
                   help=f"the parameters to fit (default: {' '.join(DEFAULT_FREE)}); also "
                        f"possible: {', '.join(k for k in PARAMETERS if k not in DEFAULT_FREE)}"
                        f" (link mass, length, payload and rotor inertia are not all "
                        f"separable from one record)")
    p.add_argument("--config", type=path_arg,
                   help="JSON experiment config: the start point and every parameter not "
                        "fitted (see run_arm.py --help); its sim.physics_dt_s is the replay's "
                        "step")
    p.add_argument("--angle-noise", type=number(0, 1, low_open=True), metavar="RAD",
                   help="the angle's noise level (default: its spread during the rest at "
                        "the start, then the fit's errors)")
    p.add_argument("--current-noise", type=number(0, 100, low_open=True), metavar="A",
                   help="the current's noise level (default: as for the angle)")
    p.add_argument("--seed", type=integer(0, 2**32 - 1), default=0,
                   help="seed of the start candidates tried before the fit (default 0)")
    add_output_args(p, video=False)
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def main(args) -> int:
    from armsim.config import ExperimentConfig
    from armsim.errors import UserError
    from armsim.experiments.identification import identify
    from armsim.results import ResultsFolder
    from armsim.training.identify import DEFAULT_FREE, check_free, parameter_table, read_record

    start = ExperimentConfig.from_file(args.config) if args.config else ExperimentConfig()
    free = check_free(args.free or DEFAULT_FREE)
    record = read_record(args.record)
    noise = None
    if args.angle_noise is not None or args.current_noise is not None:
        if args.angle_noise is None or (record.has_current and args.current_noise is None):
            raise UserError("give --angle-noise and (for a record with current) "
                            "--current-noise together, or neither")
        noise = {"angle": args.angle_noise, "current": args.current_noise}
    folder = ResultsFolder(args.out, "identify-", args.overwrite)
    with folder:
        result, files = identify(record, folder.path, start, free,
                                 command_line(SCRIPT, args.script_argv),
                                 start_label="--config" if args.config else "datasheet",
                                 noise=noise, seed=args.seed,
                                 log=None if args.quiet else print)
    for warning in result.warnings:
        print(f"{SCRIPT}: warning: {warning}", file=sys.stderr)
    print("\n" + parameter_table(result, "--config" if args.config else "datasheet"))
    print(f"\nwrote {len(files)} files to {folder.final}/: " + ", ".join(f.name for f in files))
    if result.failed:
        print(f"{SCRIPT}: fit {result.verdict} (see {folder.final}/fit.md)", file=sys.stderr)
        return 1
    return 0
