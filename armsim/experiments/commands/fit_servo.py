"""Fit one twin to several records of a real servo, replayed in closed loop through the
rig's own P law, and score every record (training and validation) the same way.

Examples:
    python scripts/fit_servo.py data/xl330/up_and_down-kp800.csv \
        data/xl330/sin_sin-kp200.csv --validate data/xl330/sin_sin-kp100.csv \
        --config arm_models/xl330.json --out fit/
    python scripts/import_record.py bam_log.json --out record.csv   # a BAM log -> a record

A servo record is a CSV with time_s, angle_rad, goal_rad, voltage_v, drive_enabled and
supply_v, its first line '# kp_v_per_rad=...' (the rig's P gain in V/rad); import_record.py
makes one from a BAM log. The twin starts from --config (an experiment config: its motor,
arm, sensor and sim; default arm_models/xl330.json, the XL330's datasheet start) and fits the
motor (R, Kt = Ke, rotor inertia, current limit, encoder offset) and the --friction model's
parameters by CMA-ES (armsim/training/servo.py). Writes to --out: fitted.json (run_arm.py
--config fitted.json runs the twin), fit.md (parameters, one row per record), fit.png (one
panel per record) and manifest.json. See docs/identification.md.
"""

from __future__ import annotations

import argparse

from armsim.experiments.cli import add_output_args, add_search_args, command_line, path_arg

SCRIPT = "fit_servo.py"


def arguments(p: argparse.ArgumentParser) -> None:
    from armsim.training.servo import FRICTION_MODELS, SearchConfig

    d = SearchConfig()
    p.add_argument("records", type=path_arg, nargs="+", metavar="RECORD.csv",
                   help="the training records (servo record CSVs, import_record.py)")
    p.add_argument("--validate", type=path_arg, nargs="*", default=[], metavar="RECORD.csv",
                   help="records scored by the twin but never fitted")
    p.add_argument("--config", type=path_arg, default=None,
                   help="the start point and fixed parameters (default arm_models/xl330.json)")
    p.add_argument("--compare", nargs="*", default=[], metavar="NAME=CONFIG",
                   help="other twins (experiment configs) scored beside the fit on every "
                        "record, e.g. bam-m1=arm_models/xl330_bam_m1.json")
    p.add_argument("--friction", choices=sorted(FRICTION_MODELS), default="stribeck-load",
                   help="the friction model fitted (default stribeck-load: Coulomb, Stribeck, "
                        "viscous, the gear's efficiency and static loss; full adds the Stribeck "
                        "exponent and the direction asymmetry)")
    add_search_args(p, d.generations, d.popsize, "the arms of one plant per record")
    add_output_args(p, video=False)
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def main(args) -> int:
    from armsim.errors import UserError
    from armsim.experiments.identification import fit_servo_records
    from armsim.results import ResultsFolder

    compare = {}
    for item in args.compare:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise UserError(f"--compare takes NAME=CONFIG.json, got {item!r}")
        compare[name] = path
    folder = ResultsFolder(args.out, "fit-servo-", args.overwrite)
    with folder:
        table, files = fit_servo_records(
            args.records, args.validate, args.config, args.friction, args.generations,
            args.popsize, args.seed, command_line(SCRIPT, args.script_argv), folder.path,
            compare=compare, log=None if args.quiet else print)
    print("\n" + table)
    print(f"\nwrote {len(files)} files to {folder.final}/: " + ", ".join(f.name for f in files))
    return 0
