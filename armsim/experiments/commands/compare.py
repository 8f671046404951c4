"""Lay several runs over one another: angle, error to the reference model, voltage, current.

    python scripts/compare_runs.py runs/pid runs/ann
    python scripts/compare_runs.py runs/a runs/b runs/c --out runs/compare --what current_a

Reads each run folder of ``armsim run`` (trajectory.csv and manifest.json; the label and the
reference model come from the manifest) and writes compare.png (angle with the reference and
the first run's reference model, angle - reference model, and --what) and compare.md (each
run's ReferenceModelMSE and MSE at the sample times all runs share, recomputed from the
files: runs at 1 ms and 2 ms steps are compared at the 2 ms instants, never row by row) with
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
    """(label, trajectory, reference model output) of a run folder; UserError (one line) if it
    is not one: a file missing, empty, truncated, not UTF-8, a manifest that is not a run's or
    nested too deeply, a trajectory of fewer than two rows, of unevenly spaced or non-finite
    values."""
    from pathlib import Path

    import numpy as np

    from armsim.errors import UserError, cut
    from armsim.io import read_json
    from armsim.reference_model import ReferenceModel
    from armsim.trajectory import Trajectory

    folder = Path(folder)
    files = folder / "trajectory.csv", folder / "manifest.json"
    for f in files:
        if not f.is_file():
            raise UserError(f"{cut(folder)}: not a run folder of run_arm.py (no {f.name})")
    manifest = read_json(files[1], what="run manifest")
    try:
        model = ReferenceModel(**manifest["reference_model"])
        label = str(manifest.get("label") or folder.name)
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise UserError(f"{cut(files[1])}: not a run's manifest (no valid reference_model: "
                        f"{type(exc).__name__})") from None
    tr = Trajectory.from_csv(files[0])
    if tr.n_steps < 2:
        raise UserError(f"{cut(files[0])}: {tr.n_steps} row; a run to compare needs two or "
                        f"more")
    steps = np.diff(tr.time_s)
    dt = float(np.median(steps))
    if np.max(np.abs(steps - dt)) > 0.01 * dt:
        raise UserError(f"{cut(files[0])}: time_s is not evenly spaced (steps "
                        f"{steps.min():g} to {steps.max():g} s); not a run of run_arm.py")
    label = cut(" ".join(label.replace("|", "/").split()), 80)  # one cell of a table
    return label, tr, model.simulate(tr.reference_rad, dt, y0=float(tr.angle_rad[0]))


def common_times(trajectories) -> list:
    """For each trajectory, the indices of the sample times all of them share (to 1 us), in
    order: runs at different steps (1 ms and 2 ms) are compared at the same instants.

    Raises:
        UserError: fewer than two shared times.
    """
    import numpy as np

    from armsim.errors import UserError

    keys = [np.round(tr.time_s * 1e6).astype(np.int64) for tr in trajectories]
    shared = keys[0]
    for k in keys[1:]:
        shared = np.intersect1d(shared, k)
    if len(shared) < 2:
        raise UserError(f"the runs share {len(shared)} sample time(s); runs to compare must "
                        f"overlap in time at two or more common samples")
    return [np.searchsorted(k, shared) for k in keys]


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
    at = common_times([tr for tr, _ in runs.values()])
    first, k0 = next(iter(runs.values()))[0], at[0]
    same = all(np.array_equal(tr.reference_rad[k], first.reference_rad[k0])
               for (tr, _), k in zip(runs.values(), at, strict=True))
    rows = [{"run": name, "ReferenceModelMSE (rad^2)": float(np.mean((tr.angle_rad[k]
                                                                     - ym[k]) ** 2)),
             "MSE (rad^2)": float(np.mean((tr.angle_rad[k] - tr.reference_rad[k]) ** 2))}
            for (name, (tr, ym)), k in zip(runs.items(), at, strict=True)]
    t0, t1, n = first.time_s[k0[0]], first.time_s[k0[-1]], len(k0)
    folder = ResultsFolder(args.out, "compare-", args.overwrite)
    with folder:
        plots.overlay(folder.path / "compare.png", runs, "runs compared"
                      + ("" if same else " (different references)"), what=args.what)
        table = markdown_table(rows)
        atomic_write_text(folder.path / "compare.md", f"# Runs compared\n\nAt the {n} sample "
                          f"times the runs share, {t0:g} to {t1:g} s.\n\n{table}\n\n"
                          f"![runs](compare.png)\n")
        atomic_write_json(folder.path / "manifest.json", manifest(
            {"runs": [str(r) for r in args.runs], "what": args.what}))
    print(table)
    if not same:
        print("warning: the runs follow different references; their errors are each to "
              "its own")
    print(f"wrote compare.png, compare.md, manifest.json to {folder.final}/")
    return 0
