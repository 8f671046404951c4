"""Write an excitation to record on a bench, and (with --simulate) its run on the simulated
plant: a record to try scripts/identify.py on before touching hardware.

Examples:
    python scripts/excite.py --out plan.csv
    python scripts/excite.py --out plan.csv --simulate --random-plant --seed 3
    python scripts/excite.py --out plan.csv --simulate --no-current --config true_plant.json

The plan (--out, columns time_s, target_rad, excitation_v) is played by a slow position loop:
v = clip(kp (target_rad - angle) + excitation_v, -A, A), the excitation dropped while
|angle| > --angle-limit, 0 V during the first rest (armsim/training/excite.py). Record
time_s, voltage_v (what was applied), angle_rad and, if the drive reports it, current_a.
With --simulate the same law runs on the plant (--config, the flags, or a --random-plant
drawn from armsim.training.excite.RANDOM_RANGES) with encoder quantisation and noise:
STEM-simulated.csv is that record, STEM-simulated.json the true plant (an experiment
config). STEM-manifest.json: the command, the excitation and the versions. See
docs/identification.md.
"""

from __future__ import annotations

import argparse

from armsim.experiments.cli import integer, number, path_arg, payload_kg


def arguments(p: argparse.ArgumentParser) -> None:
    from armsim.training.excite import MAX_LIMIT_RAD, Excitation

    d = Excitation()
    p.epilog = ("On the rig, at each sample: v = clip(kp (target_rad - angle) + "
                "excitation_v, -A, A), excitation_v dropped while |angle| > "
                "--angle-limit, 0 V during the first rest (0.5 s); record "
                "time_s, voltage_v (as applied), angle_rad and, if the drive "
                "reports it, current_a, and fit it with scripts/identify.py. "
                "See docs/identification.md.")
    g = p.add_argument_group("excitation")
    g.add_argument("--duration", type=number(1, 3600), default=d.duration_s, metavar="S",
                   help=f"length, s (default {d.duration_s:g})")
    g.add_argument("--amplitude", type=number(0, 1000, low_open=True), default=d.amplitude_v,
                   metavar="V", help=f"the voltage's bound, V (default {d.amplitude_v:g}; the "
                                     f"supply is 24 V)")
    g.add_argument("--multisine", type=number(0, 1000), default=d.multisine_v, metavar="V",
                   help=f"the multisine's peak, V, at most --amplitude (default "
                        f"{d.multisine_v:g})")
    g.add_argument("--band", type=number(0.01, 500, low_open=True), nargs=2,
                   default=list(d.band_hz), metavar=("LO", "HI"),
                   help=f"the multisine's band, Hz (default {d.band_hz[0]:g} {d.band_hz[1]:g})")
    g.add_argument("--angle-limit", type=number(0, MAX_LIMIT_RAD, low_open=True),
                   default=d.angle_limit_rad, metavar="RAD",
                   help=f"beyond +-RAD the multisine stops (default {d.angle_limit_rad:g}; at "
                        f"most {MAX_LIMIT_RAD:g}, below horizontal)")
    g.add_argument("--kp", type=number(0, 1e4, low_open=True), default=d.kp_v_per_rad,
                   help=f"the position loop's gain, V/rad (default {d.kp_v_per_rad:g})")
    g.add_argument("--sample-time", type=number(1e-5, 0.1), default=d.dt_s, metavar="S",
                   help=f"sample period of the plan and the record, s (default {d.dt_s:g})")
    g.add_argument("--seed", type=integer(0, 2**32 - 1), default=0,
                   help="seed of the targets, the multisine's phases, the random plant and "
                        "the simulated noise (default 0)")
    g = p.add_argument_group("simulated plant (with --simulate)")
    g.add_argument("--simulate", action="store_true",
                   help="also run the law on the plant and write STEM-simulated.csv/.json")
    g.add_argument("--no-current", action="store_true",
                   help="the simulated record without current_a")
    g.add_argument("--config", type=path_arg,
                   help="JSON experiment config: the true plant (see run_arm.py --help)")
    g.add_argument("--random-plant", action="store_true",
                   help="draw the true plant from ranges around the config's (R "
                        "x0.8-1.5, Kt x0.9-1.1, friction x0.5-3, efficiency 0.55-0.9, payload "
                        "0-2 kg) with --seed")
    g.add_argument("--payload", type=payload_kg, metavar="KG",
                   help="the true payload, kg (default: the config's, 0.5)")
    g.add_argument("--noise-std", type=number(0, 1), default=1e-3, metavar="RAD",
                   help="encoder noise, rad (default 0.001)")
    g.add_argument("--encoder-counts", type=integer(0, 10**9), metavar="N",
                   help="encoder counts per joint revolution, 0 = exact (default: the "
                        "config's, 88064)")
    g.add_argument("--current-noise", type=number(0, 100), default=0.01, metavar="A",
                   help="current-sensor noise, A (default 0.01)")
    g = p.add_argument_group("output")
    g.add_argument("--out", type=path_arg, required=True, metavar="PLAN.csv",
                   help="the plan to write")
    g.add_argument("--overwrite", action="store_true", help="replace existing files")


def main(args) -> int:
    from dataclasses import asdict, replace
    from pathlib import Path

    from armsim.config import ExperimentConfig
    from armsim.errors import UserError
    from armsim.experiments.cli import command_line
    from armsim.experiments.identification import excite
    from armsim.io import atomic_write_json
    from armsim.results import StagedFiles, manifest
    from armsim.training.excite import Excitation, random_plant

    if args.multisine > args.amplitude:
        raise UserError(f"--multisine {args.multisine:g} V exceeds --amplitude "
                        f"{args.amplitude:g} V, the bound on the whole voltage")
    exc = Excitation(duration_s=args.duration, amplitude_v=args.amplitude,
                     multisine_v=args.multisine, band_hz=tuple(args.band),
                     angle_limit_rad=args.angle_limit, kp_v_per_rad=args.kp,
                     dt_s=args.sample_time, seed=args.seed)
    plant = ExperimentConfig.from_file(args.config) if args.config else ExperimentConfig()
    supply = plant.motor.supply_voltage_v
    if args.amplitude > supply:
        raise UserError(f"--amplitude {args.amplitude:g} V is beyond the supply, {supply:g} V "
                        f"({'the config' if args.config else 'the default'}'s "
                        f"motor.supply_voltage_v); allowed: up to {supply:g} V")
    if args.random_plant:
        arm, motor = random_plant(args.seed, plant.arm, plant.motor)
        plant = plant.with_(arm=arm, motor=motor)
    sensor = {"noise_std_rad": args.noise_std}
    if args.encoder_counts is not None:
        sensor["counts_per_rev"] = args.encoder_counts
    plant = plant.with_(sensor=replace(plant.sensor, **sensor), sim={"seed": args.seed})
    if args.payload is not None:
        plant = plant.with_(arm={"payload_kg": args.payload})
    out = Path(args.out)
    if out.suffix.lower() != ".csv":
        raise UserError(f"--out {out}: the plan is a CSV file, FILE.csv")
    stem = out.with_suffix("")
    record = Path(f"{stem}-manifest.json")
    targets = [out, record] + ([Path(f"{stem}-simulated.csv"), Path(f"{stem}-simulated.json")]
                               if args.simulate else [])
    for f in targets:
        if f.is_dir():
            raise UserError(f"{f} is a folder; --out names a FILE.csv")
        if f.exists() and not args.overwrite:
            raise UserError(f"{f} already exists; pass --overwrite to replace it")
    if not (out.parent if str(out.parent) else Path(".")).is_dir():
        raise UserError(f"--out {out}: the folder {out.parent} does not exist")
    with StagedFiles(out.parent, out.name) as staged:  # the plan, its pair, its manifest
        files, summary = excite(exc, staged.path / out.name, plant, simulate=args.simulate,
                                current=not args.no_current,
                                current_noise_a=args.current_noise)
        atomic_write_json(staged.path / record.name, manifest(
            {"excitation": asdict(exc), "simulated": args.simulate,
             "plant": plant.to_dict() if args.simulate else None},
            command=command_line("excite.py", args.script_argv), files=[f.name for f in files],
            simulated_summary=summary or None))
    files = [out.parent / f.name for f in files] + [record]
    print(f"plan: {exc.duration_s:g} s at {exc.dt_s * 1e3:g} ms, |v| <= {exc.amplitude_v:g} V, "
          f"multisine {exc.multisine_v:g} V over {exc.band_hz[0]:g}-{exc.band_hz[1]:g} Hz, "
          f"angle limit +-{exc.angle_limit_rad:g} rad, kp {exc.kp_v_per_rad:g} V/rad")
    if summary:
        lo, hi = summary["angle_range_rad"]
        limit = plant.motor.current_limit_a
        print(f"simulated on the plant: angle {lo:+.3f} to {hi:+.3f} rad, peak current "
              f"{summary['peak_current_a']:.2f} A (RMS {summary['rms_current_a']:.2f} A; "
              f"drive limit {limit:g} A), peak voltage {summary['peak_voltage_v']:.2f} V")
        if summary["peak_current_a"] > 0.8 * limit or max(-lo, hi) > exc.angle_limit_rad:
            print("warning: the simulated run comes near the drive's current limit or passes "
                  "the angle limit; lower --amplitude or --multisine before playing it")
    print(f"wrote {', '.join(str(f) for f in files)}")
    return 0
