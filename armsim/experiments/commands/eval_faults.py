"""Fault scenarios: how PID and ANN ride through plant faults during a step and a hold.

    python scripts/eval_faults.py                         # the default scenarios, pid and ann-mrc
    python scripts/eval_faults.py --supply-sag 1:2:6 --torque-impulse 6:0.1:3

From rest hanging down, each controller steps to --step-to at --step-time and holds it, once
without faults (the baseline) and once per scenario. With no fault flags the scenarios are one
of each fault (armsim/experiments/faults_eval.py: default_scenarios); each fault flag given instead
makes one scenario of its own. Writes to --out: fault_response.{md,csv,json} (peak deviation
from the fault-free run, recovery time into the band, steady-state error after the fault, per
controller and scenario), fault_response.png and manifest.json.
"""

from __future__ import annotations

import math

from armsim.experiments.cli import (
    ArgumentParser,
    add_comparison_args,
    add_fault_args,
    add_output_args,
    args_for_manifest,
    check_fault_flags,
    comparison_controllers,
    faults_from_args,
    number,
    output_dir,
    run_main,
)

PROG = "eval_faults.py"


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    add_comparison_args(p)
    p.add_argument("--payload", type=number(0, 100), default=0.5, metavar="KG",
                   help="tip payload, kg (0.5)")
    p.add_argument("--step-to", type=number(-math.pi, math.pi), default=0.5, metavar="RAD",
                   help="target of the step from 0 rad (0.5, the study's step)")
    p.add_argument("--step-time", type=number(0, 3600), default=1.0, metavar="S",
                   help="time of the step, s (1.0)")
    p.add_argument("--duration", type=number(0.5, 3600), default=10.0, metavar="S",
                   help="length of every run, s (10)")
    p.add_argument("--band", type=number(0.001, 0.5), default=0.02, metavar="FRACTION",
                   help="recovery band as a fraction of the target (0.02)")
    add_fault_args(p, title="fault scenarios (each flag one scenario; none given: one of "
                            "each fault)")
    add_output_args(p, video=False)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    controllers = comparison_controllers(args)
    from armsim.errors import UserError
    from armsim.experiments.faults_eval import (
        BASELINE,
        default_scenarios,
        plot_fault_scenarios,
        response_rows,
        run_fault_scenarios,
        scenario_name,
    )
    from armsim.experiments.results import manifest, write_table
    from armsim.experiments.run import base_config, describe, for_controller, prepare
    from armsim.faults import Faults
    from armsim.io import atomic_write_json
    from armsim.references import StepReference

    if not args.step_time < args.duration:
        raise UserError(f"--step-time {args.step_time:g} s must be inside the run "
                        f"(--duration {args.duration:g} s)")
    base = base_config(args.config)
    base = base.with_(arm={"payload_kg": args.payload},
                      sim={"duration_s": args.duration, "initial_angle_rad": 0.0},
                      reference=StepReference(0.0, args.step_to, args.step_time))
    check_fault_flags(args, args.duration, base.motor.supply_voltage_v)
    chosen = faults_from_args(args)
    scenarios = ({scenario_name(Faults((e,))): Faults((e,)) for e in chosen.events} if chosen
                 else default_scenarios(args.step_time, args.duration))
    if len(scenarios) < len(chosen.events):  # the same kind twice: number them
        scenarios = {f"{e.kind}_{k + 1}": Faults((e,)) for k, e in enumerate(chosen.events)}
    scenarios.pop(BASELINE, None)
    for c in controllers:  # a bad checkpoint, config or fault fails before any output
        for faults in scenarios.values():
            for_controller(base, c, args.checkpoint, faults=base.faults + faults.events)
        prepare(for_controller(base, c, args.checkpoint))
    out = output_dir(args.out, "eval_faults-", args.overwrite)

    results = run_fault_scenarios(base, controllers, scenarios, args.checkpoint)
    scenarios = {BASELINE: Faults(), **scenarios}
    rows = response_rows(results, scenarios, args.step_time, args.band)
    files = write_table(rows, out / "fault_response",
                        title=f"fault scenarios, step 0 -> {args.step_to:g} rad at "
                              f"{args.step_time:g} s, {args.payload:g} kg")
    print((out / "fault_response.md").read_text())
    files.append(out / "fault_response.png")
    plot_fault_scenarios(results, scenarios, files[-1])
    files.append(out / "manifest.json")
    atomic_write_json(files[-1], manifest(
        {"args": args_for_manifest(args), "base": base.to_dict(),
         "scenarios": {k: v.to_list() for k, v in scenarios.items()}},
        controllers={c: describe(r.controller) for c, r in results[BASELINE].items()}))
    print(f"wrote {len(files)} files to {out}/")
    return 0


def cli() -> None:
    run_main(main, PROG)


if __name__ == "__main__":
    cli()
