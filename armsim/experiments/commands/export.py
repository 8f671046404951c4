"""Export a controller as dependency-free C for a microcontroller, checked against Python.

    python scripts/export_controller.py --controller ann --out deploy/ann
    python scripts/export_controller.py --gains pid2dof-ff-tuned --float64 --out deploy/pid2dof
    python scripts/export_controller.py --controller ann-mrc --checkpoint my.json --out deploy/mrc

Writes to --out: NAME.h and NAME.c (C99, no heap, nothing beyond <math.h>: the two files for
the microcontroller), NAME_test.c and NAME_vectors.txt (a harness and the inputs and Python
outputs of a closed-loop run: random steps, payload changes, sensor noise), NAME_batch.c
(host-side entry points for armsim), report.{md,json} (the harness's largest error, flash,
RAM and time per call) and manifest.json. The harness is compiled with the system's cc and
run; exportable: pid, pid2dof, ctff, ctff-adaptive, ann, ann-adaptive, ann-mrc, neural-fly,
their gains files (``--controller ctff-adaptive-tuned``) and checkpoints (docs/deploy.md). In any
comparison, ``c:NAME`` (or ``c:GAINS``) runs the compiled C in the loop.
"""

from __future__ import annotations

import argparse

from armsim.experiments.cli import add_output_args, controller_choice, integer, number, path_arg


def arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controller", default=None, metavar="NAME",
                   help="pid, pid2dof, ctff, ctff-adaptive, ann, ann-adaptive, ann-mrc or "
                        "neural-fly, or a shipped gains file's name (default: the --gains "
                        "file's)")
    p.add_argument("--gains", type=controller_choice, metavar="FILE",
                   help="a gains file of pid, pid2dof, ctff or ctff-adaptive (a path, or a "
                        "shipped name such as ctff-adaptive-tuned)")
    p.add_argument("--checkpoint", type=path_arg, metavar="FILE",
                   help="a checkpoint of ann, ann-adaptive, ann-mrc or neural-fly (default: the "
                        "shipped one)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--float32", dest="precision", action="store_const", const="float32",
                   default="float32", help="NAME_real is float (the default)")
    g.add_argument("--float64", dest="precision", action="store_const", const="float64",
                   help="NAME_real is double")
    p.add_argument("--control-dt", type=number(1e-5, 1.0), default=None, metavar="S",
                   help="the period NAME_step is called at, s (default 0.001, the control "
                        "period the controllers were tuned at; ann-mrc: a divisor of its "
                        "0.02 s sample time)")
    p.add_argument("--duration", type=number(1, 600), default=20.0, metavar="S",
                   help="length of the recorded run of the test vectors, s (default 20)")
    p.add_argument("--seed", type=integer(0, 2**32 - 1), default=0,
                   help="seed of its random steps and sensor noise (default 0)")
    add_output_args(p, video=False)


def main(args) -> int:
    from armsim.errors import UserError
    from armsim.experiments import export
    from armsim.results import ResultsFolder

    if args.controller is None and args.gains is None:
        raise UserError("give --controller NAME or --gains FILE")
    export.compiler()  # no compiler: one line before anything is built
    src = export.source(args.controller, gains=args.gains, checkpoint=args.checkpoint,
                        dt_s=args.control_dt)
    folder = ResultsFolder(args.out, f"export-{src.name}-", args.overwrite)
    with folder:
        report = export.export(src, folder.path, args.precision, duration_s=args.duration,
                               seed=args.seed)
        text = (folder.path / "report.md").read_text()
    print(text)
    print(f"wrote {len(report.files)} files to {folder.final}/: "
          + ", ".join(f.name for f in report.files))
    return 0
