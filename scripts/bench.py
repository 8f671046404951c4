#!/usr/bin/env python
"""Benchmarks, measured side by side in one run (medians of repeats), printed and saved as JSON.

    python scripts/bench.py               # all benchmarks
    python scripts/bench.py --repeats 7   # more repeats

Ratios are computed within this run only: these machines vary about 20 % from run to run.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from armsim.cli import ArgumentParser, number, run_main  # noqa: E402

PROG = "bench.py"


def median_rate(fn, units: float, repeats: int) -> float:
    """Median of units/second over ``repeats`` calls of fn (after one warm-up call)."""
    fn()
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        rates.append(units / (time.perf_counter() - t0))
    return statistics.median(rates)


def bench_bare(steps: int, repeats: int) -> float:
    import mujoco

    from armsim.sim import ArmSim

    sim = ArmSim()
    m, d = sim.model, sim.data

    def loop():
        step = mujoco.mj_step
        for _ in range(steps):
            step(m, d)

    return median_rate(loop, steps, repeats)


def bench_pid(steps: int, repeats: int) -> float:
    from armsim.params import SimConfig
    from armsim.references import StepReference
    from armsim.sim import ArmSim
    from controllers import PID

    sim = ArmSim(config=SimConfig(duration_s=steps * 1e-3))
    pid = PID(1e-3, sim.motor_params.supply_voltage_v)
    ref = StepReference(0.0, 0.5, 0.1)
    return median_rate(lambda: sim.run(pid, ref), steps, repeats)


def main(argv=None) -> int:
    p = ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=number(1, 100, integer=True), default=5)
    p.add_argument("--steps", type=number(1000, 10**7, integer=True), default=20000,
                   help="physics steps per timed loop (default 20000)")
    p.add_argument("--out", type=Path, default=Path("runs") / "bench.json")
    args = p.parse_args(argv)
    from armsim.results import atomic_write_json, manifest

    rows = {}
    bare = bench_bare(args.steps, args.repeats)
    rows["bare mj_step loop"] = (bare, "steps/s", 1.0)
    pid = bench_pid(args.steps, args.repeats)
    rows["coupled loop, PID"] = (pid, "steps/s", pid / bare)
    print("| benchmark | rate | unit | x bare mj_step |\n|---|---:|---|---:|")
    for name, (rate, unit, ratio) in rows.items():
        print(f"| {name} | {rate:,.0f} | {unit} | {ratio:.3f} |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(args.out, manifest(vars(args), results={
        k: {"rate": r, "unit": u, "ratio_to_bare": x} for k, (r, u, x) in rows.items()}))
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    run_main(main, PROG)
