"""Lay several runs over one another: angle, error to the reference model, voltage, current.

    python scripts/compare_runs.py runs/pid runs/ann
    python scripts/compare_runs.py runs/a runs/b runs/c --out runs/compare --what current_a

Reads each run folder of ``armsim run`` (trajectory.csv and manifest.json; the label and the
reference model come from the manifest) and writes compare.png (angle with the reference and
the first run's reference model, angle - reference model, and --what) and compare.md (each
run's ReferenceModelMSE and MSE over the shared time span, recomputed from the files) with
manifest.json into a new results folder. The runs should share a reference; a warning says
when they do not.
"""

from __future__ import annotations

import argparse

from armsim.experiments.cli import add_output_args, path_arg


def arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("runs", nargs="+", type=path_arg, metavar="RUN",
                   help="run folders written by run_arm.py (two or more)")
    p.add_argument("--what", choices=("voltage_v", "current_a"), default="voltage_v",
                   help="the bottom panel (default voltage_v)")
    add_output_args(p, video=False)


def read_run(folder):
    """(label, trajectory, reference model output) of a run folder; UserError if it is not
    one."""
    import json
    from pathlib import Path

    from armsim.errors import UserError
    from armsim.reference_model import ReferenceModel
    from armsim.trajectory import Trajectory

    folder = Path(folder)
    files = folder / "trajectory.csv", folder / "manifest.json"
    for f in files:
        if not f.is_file():
            raise UserError(f"{folder}: not a run folder of run_arm.py (no {f.name})")
    try:
        manifest = json.loads(files[1].read_text())
        model = ReferenceModel(**manifest["reference_model"])
        label = str(manifest.get("label") or folder.name)
    except (ValueError, KeyError, TypeError) as exc:
        raise UserError(f"{files[1]}: not a run's manifest ({exc})") from None
    tr = Trajectory.from_csv(files[0])
    dt = float(tr.time_s[1] - tr.time_s[0]) if len(tr.time_s) > 1 else 1e-3
    return label, tr, model.simulate(tr.reference_rad, dt, y0=float(tr.angle_rad[0]))


def main(args) -> int:
    import numpy as np

    from armsim import plots
    from armsim.errors import UserError
    from armsim.io import atomic_write_json, atomic_write_text
    from armsim.results import ResultsFolder, manifest, markdown_table

    if len(args.runs) < 2:
        raise UserError("give two or more run folders to compare")
    runs = {}
    for folder in args.runs:
        label, tr, ym = read_run(folder)
        key = label if label not in runs else f"{label} ({folder})"
        runs[key] = (tr, ym)
    n = min(len(tr.time_s) for tr, _ in runs.values())
    first = next(iter(runs.values()))[0]
    same = all(np.array_equal(tr.reference_rad[:n], first.reference_rad[:n])
               for tr, _ in runs.values())
    rows = [{"run": k, "ReferenceModelMSE (rad^2)": float(np.mean((tr.angle_rad[:n]
                                                                  - ym[:n]) ** 2)),
             "MSE (rad^2)": float(np.mean((tr.angle_rad[:n] - tr.reference_rad[:n]) ** 2))}
            for k, (tr, ym) in runs.items()]
    folder = ResultsFolder(args.out, "compare-", args.overwrite)
    with folder:
        plots.overlay(folder.path / "compare.png", runs, "runs compared"
                      + ("" if same else " (different references)"), what=args.what)
        table = markdown_table(rows)
        atomic_write_text(folder.path / "compare.md", f"# Runs compared\n\nOver the first "
                          f"{first.time_s[n - 1]:g} s.\n\n{table}\n\n![runs](compare.png)\n")
        atomic_write_json(folder.path / "manifest.json", manifest(
            {"runs": [str(r) for r in args.runs], "what": args.what}))
    print(table)
    if not same:
        print("warning: the runs follow different references; their errors are each to "
              "its own")
    print(f"wrote compare.png, compare.md, manifest.json to {folder.final}/")
    return 0
