"""Fit the EMPS benchmark's rigid-body model (M, Fv, Fc, offset) in closed loop on the
plant, and score the twin beside the reference model on the validation record.

Examples:
    python scripts/fetch_emps.py                       # the two records into data/emps/
    python scripts/fit_emps.py --out results/emps      # --data data/emps by default
    python scripts/fit_emps.py --data /tmp/emps --out fit/ --generations 20

Reads DATA_EMPS.mat (estimation) and DATA_EMPS_PULSES.mat (validation, with force pulses)
from --data. The recorded reference qg runs through the rig's cascaded P-P law
(controllers/cascade.py) on the plant (a MuJoCo hinge standing for the axis: 1 m <-> 1 rad,
1 N <-> 1 N*m; the mass as the reflected inertia, a current drive with Kt = gtau), and CMA-ES
fits M, Fv, Fc and the offset on the RMS force error through IDIM-LS's decimation filter
(armsim/training/emps.py). IDIM-LS (Script_IDIM_LS.m) runs on both records as an independent
check. Writes to --out: fitted.json (an experiment config: run_arm.py --config fitted.json
runs the twin), fit.md (parameters vs the reference with % differences, closed-loop errors,
IDIM-LS), fit.png and manifest.json. See docs/identification.md.
"""

from __future__ import annotations

import argparse

from armsim.experiments.cli import add_output_args, add_search_args, command_line, path_arg

SCRIPT = "fit_emps.py"


def arguments(p: argparse.ArgumentParser) -> None:
    from armsim.training.emps import FIT_SEARCH, LOSSES

    p.add_argument("--data", type=path_arg, default=None, metavar="DIR",
                   help="the folder with DATA_EMPS.mat and DATA_EMPS_PULSES.mat (default "
                        "data/emps/, which fetch_emps.py fills)")
    p.add_argument("--loss", choices=LOSSES, default="force",
                   help="the fit's loss (default force: RMS force error through the "
                        "decimation filter, 0-40 Hz)")
    add_search_args(p, FIT_SEARCH.generations, FIT_SEARCH.popsize)
    add_output_args(p, video=False)
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def main(args) -> int:
    from armsim.experiments.emps import fit_emps_records
    from armsim.results import ResultsFolder

    folder = ResultsFolder(args.out, "fit-emps-", args.overwrite)
    with folder:
        text, files = fit_emps_records(
            args.data, folder.path, args.generations, args.popsize, args.seed, args.loss,
            command_line(SCRIPT, args.script_argv), log=None if args.quiet else print)
    print("\n" + text)
    print(f"wrote {len(files)} files to {folder.final}/: " + ", ".join(f.name for f in files))
    return 0
