"""Make every artifact the board needs for a plant: each tuner and trainer, run as its printed
command, skipping what is already there.

    armsim prepare --plant xl330          # then: python scripts/scoreboard.py --plant xl330
    armsim prepare --plant my/fitted.json # a twin of your own (artifacts in my/fitted-prepared/)
    armsim prepare --plant xl330 --only pid-tuned ann

The steps and their budgets are the plant's (``armsim/experiments/plants.py``). Each artifact
is written atomically by its command, so a step cut off leaves nothing and runs again next
time; one already made is skipped (``--redo`` makes it again). ``timings.json`` in the plant's
artifact folder keeps each step's seconds.
"""

from __future__ import annotations

import argparse
import time

from armsim.errors import UserError


def arguments(p: argparse.ArgumentParser) -> None:
    from armsim.experiments.plants import add_plant_arg

    add_plant_arg(p)
    p.add_argument("--only", nargs="+", default=None, metavar="NAME",
                   help="only these artifacts (by the board's names, e.g. pid-tuned ann)")
    p.add_argument("--redo", action="store_true", help="make each artifact again")
    p.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    p.add_argument("--quick", action="store_true",
                   help="each step on a smoke test's budget (artifacts that run, not ones "
                        "to report)")


def main(args) -> int:
    from armsim.experiments.cli import run
    from armsim.experiments.plants import _shown, plant
    from armsim.io import atomic_write_json

    spec = plant(args.plant)
    if spec.artifacts is None:
        print(f"plant {spec.name}: its artifacts are the shipped ones (controllers/gains, the "
              f"checkpoints); nothing to prepare")
        return 0
    steps = spec.steps
    if args.only:
        unknown = [n for n in args.only if spec.step(n) is None]
        if unknown:
            raise UserError(f"--only {' '.join(unknown)}: plant {spec.name} has no such "
                            f"artifact; its artifacts: {', '.join(s.name for s in steps)}")
        steps = tuple(s for s in steps if s.name in args.only)
    timings_path = spec.artifacts / "timings.json"
    timings = {}
    if timings_path.is_file():
        import json

        timings = json.loads(timings_path.read_text())
    t0 = time.perf_counter()
    for k, step in enumerate(steps, 1):
        path = spec.artifact(step)
        head = f"[{k}/{len(steps)}] {step.name}:"
        if path.is_file() and not args.redo:
            print(f"{head} done ({_shown(path)}), skipped", flush=True)
            continue
        print(f"{head} {spec.command(step, args.quick)}", flush=True)
        if args.dry_run:
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        t1 = time.perf_counter()
        code = run([*spec.argv(step, args.quick), *(["--overwrite"] if args.redo else [])],
                   step.script)
        if code:
            print(f"prepare: {step.name} failed (exit {code}); the artifacts made so far are "
                  f"kept, run again to go on")
            return code
        timings[step.name] = {"seconds": round(time.perf_counter() - t1, 1),
                              "command": spec.command(step, args.quick)}
        atomic_write_json(timings_path, timings)
        print(f"{head} {timings[step.name]['seconds']:.0f} s", flush=True)
    if not args.dry_run:
        print(f"prepared plant {spec.name} in {time.perf_counter() - t0:.0f} s; now: python "
              f"scripts/scoreboard.py --plant {spec.plant_arg}")
    return 0
