"""Turn a servo log into a servo record CSV (the format fit_servo.py reads).

Examples:
    python scripts/import_record.py bam_log.json --out record.csv

Reads a raw log of the BAM project (Rhoban/bam; a Dynamixel's JSON log with kp, vin and
entries of timestamp, position, goal_position, load, input_volts, torque_enable) and writes
time_s, angle_rad, goal_rad, voltage_v (int16(load) / 885 x input_volts), drive_enabled and
supply_v, with the firmware's P gain in V/rad on the first line.
"""

from __future__ import annotations

import argparse

from armsim.experiments.cli import path_arg

SCRIPT = "import_record.py"


def arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", type=path_arg, metavar="LOG.json", help="a BAM raw log")
    p.add_argument("--out", type=path_arg, required=True, metavar="RECORD.csv",
                   help="the servo record to write")


def main(args) -> int:
    from armsim.training.servo import import_bam_log

    record = import_bam_log(args.log)
    record.to_csv(args.out)
    print(f"wrote {args.out}: {len(record.time_s)} samples over {record.duration_s:.3g} s, "
          f"kp {record.kp_v_per_rad:.4g} V/rad, drive on {100 * record.drive_enabled.mean():.0f}"
          f" % of the time")
    return 0
