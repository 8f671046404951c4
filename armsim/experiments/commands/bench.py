"""Speed, measured side by side in one run (medians of repeats), printed and saved as JSON.

    python scripts/bench.py               # all benchmarks, a few minutes
    python scripts/bench.py --repeats 7   # more repeats
    python scripts/bench.py --only scaling peers

Ratios are computed within this run only: these machines vary about 20 % from run to run.
Tables: the single-arm and batched loops, renders and training ("main"); threads
1..cores for batched PID at N = 256 and 1024, timed in turn ("scaling"); with
gym-electric-motor installed (``pip install -e '.[peers]'``), its DC-motor speed-control
environment beside our loop ("peers"). Writes bench.json and manifest.json to --out.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from armsim.experiments.cli import add_output_args, integer


def arguments(p: argparse.ArgumentParser) -> None:
    from armsim.experiments.bench import TABLES
    from armsim.io import available_cores

    p.add_argument("--repeats", type=integer(1, 100), default=5,
                   help="repeats per benchmark, the median reported (5)")
    p.add_argument("--steps", type=integer(1000, 10**7), default=20000,
                   help="physics steps per timed single-arm loop (default 20000)")
    p.add_argument("--batch-sizes", type=integer(1, 4096), nargs="+",
                   default=[1, 16, 256, 1024], help="arms per batched model (1 16 256 1024)")
    p.add_argument("--env-arms", type=integer(1, 4096), default=64,
                   help="arms of the Gymnasium vector environments (64)")
    p.add_argument("--threads", type=integer(1, 256), default=available_cores(),
                   help=f"threads for the batched rows and the most in the scaling table "
                        f"(default: the available cores, {available_cores()})")
    p.add_argument("--scaling-sizes", type=integer(1, 4096), nargs="+",
                   default=[256, 1024], help="arms in the threads scaling table (256 1024)")
    p.add_argument("--only", nargs="+", choices=TABLES, default=list(TABLES),
                   help="tables to run (default: all)")
    add_output_args(p, video=False)


def main(args) -> int:
    from armsim.experiments.bench import run
    from armsim.io import atomic_write_json
    from armsim.results import ResultsFolder, manifest

    folder = ResultsFolder(args.out, "bench-", args.overwrite)  # before the minutes of timing
    with folder:
        rows = run(args)
        print("| benchmark | value | unit | x bare mj_step |\n|---|---:|---|---:|")
        for name, (value, unit, ratio) in rows.items():
            print(f"| {name} | {value:,.4g} | {unit} | "
                  f"{'' if math.isnan(ratio) else f'{ratio:.3f}'} |")
        config = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()
                  if not callable(v)}
        atomic_write_json(folder.path / "bench.json", manifest(config, results={
            k: {"value": v, "unit": u, "ratio_to_bare": None if math.isnan(x) else x}
            for k, (v, u, x) in rows.items()}))
        # the folder's own manifest, which lets --overwrite replace it next time
        atomic_write_json(folder.path / "manifest.json", manifest(config))
    print(f"\nwrote {folder.final / 'bench.json'}")
    return 0
