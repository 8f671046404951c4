"""Robustness to the load: a payload grid, and a payload picked up and dropped during a run.

    python scripts/eval_load.py                              # grid 0..2 kg, pid and ann-mrc
    python scripts/eval_load.py --payloads 0 0.5 1 1.5 2 2.5 --hold-angle 1.2

Each controller is trained once, at its defaults (the ANN's shipped checkpoint was trained on
0-1 kg: the grid goes beyond it on purpose). Writes to --out: payload_grid.{md,csv,json},
payload_grid.png, payload_change.{md,csv,json}, payload_change.png,
payload_change_side_by_side.mp4 (the payload sphere appears when picked up and vanishes when
dropped) and manifest.json. Fault flags (--supply-sag, --torque-impulse, ...; none by default)
apply to every run; scripts/eval_faults.py compares the faults one by one.
"""

from __future__ import annotations

import math

from armsim.experiments.cli import (
    ArgumentParser,
    add_comparison_args,
    add_fault_args,
    add_output_args,
    args_for_manifest,
    available_cores,
    check_fault_flags,
    comparison_controllers,
    faults_from_args,
    number,
    output_dir,
    run_main,
)

PROG = "eval_load.py"


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    add_comparison_args(p)
    p.add_argument("--payloads", type=number(0, 100), nargs="+", metavar="KG",
                   default=[0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0],
                   help="payload grid, kg (default 0 to 2 in 0.25 steps)")
    p.add_argument("--step-to", type=number(-math.pi, math.pi), default=0.5, metavar="RAD",
                   help="step of the grid runs, from 0 at 0.5 s (default 0.5 rad)")
    p.add_argument("--grid-duration", type=number(1, 3600), default=8.0, metavar="S")
    p.add_argument("--hold-angle", type=number(-math.pi, math.pi), default=1.0, metavar="RAD",
                   help="angle held during the payload change run (default 1.0 rad)")
    p.add_argument("--pick-up", type=number(0, 3600), nargs=2, default=[4.0, 1.0],
                   metavar=("T", "KG"), help="pick up KG at time T s (default 4 1.0)")
    p.add_argument("--drop-at", type=number(0, 3600), default=9.0, metavar="T",
                   help="drop the payload at T s (default 9)")
    p.add_argument("--change-duration", type=number(1, 3600), default=14.0, metavar="S")
    p.add_argument("--threads", type=number(1, 256, integer=True), default=available_cores(),
                   help=f"threads for the batched payload grid (default: the available cores, "
                        f"{available_cores()}; the numbers do not depend on it)")
    add_fault_args(p, payload=False,
                   title="plant faults in every run (off by default; repeatable)")
    add_output_args(p)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    controllers = comparison_controllers(args)
    from armsim.errors import UserError
    from armsim.experiments.evaluate import (
        STEP_REFERENCE,
        change_response,
        payload_grid,
        plot_payload_change,
        plot_payload_grid,
        side_by_side_video,
    )
    from armsim.experiments.results import manifest, write_table
    from armsim.experiments.run import (
        base_config,
        check_video,
        describe,
        for_controller,
        make_controller,
        prepare,
        run_experiment,
    )
    from armsim.experiments.scoreboard import STUDY_ANN
    from armsim.io import atomic_write_json
    from armsim.references import StepReference

    (t_pick, kg_pick), t_drop = args.pick_up, args.drop_at
    if not (0 < t_pick < t_drop < args.change_duration):
        raise UserError(f"need 0 < pick-up time ({t_pick}) < --drop-at ({t_drop}) < "
                        f"--change-duration ({args.change_duration})")
    base = base_config(args.config)
    check_fault_flags(args, min(args.grid_duration, args.change_duration),
                      base.motor.supply_voltage_v, run="--grid-duration/--change-duration")
    base = base.with_(reference=StepReference(0.0, args.step_to, STEP_REFERENCE.time_s),
                      sim={"duration_s": args.grid_duration},
                      faults=base.faults + faults_from_args(args).events)
    hold = StepReference(args.hold_angle, args.hold_angle, 0.0)
    events = [(0.0, 0.0), (t_pick, kg_pick), (t_drop, 0.0)]
    change_cfgs = {c: for_controller(base, c, args.checkpoint, payload_events=events[1:],
                                     reference=hold, arm={"payload_kg": 0.0},
                                     sim={"duration_s": args.change_duration,
                                          "initial_angle_rad": args.hold_angle})
                   for c in controllers}
    for c in controllers:  # a bad checkpoint, config or fault fails before any output
        prepared = prepare(for_controller(base, c, args.checkpoint))
        if not args.no_video:
            check_video(prepared, args.width, args.height, panels=len(controllers))
    out = output_dir(args.out, "eval_load-", args.overwrite)

    rows = payload_grid(base, controllers, args.payloads, args.checkpoint,
                        threads=args.threads)
    files = write_table(rows, out / "payload_grid", title="metrics against payload")
    print((out / "payload_grid.md").read_text())
    train_range = None
    if STUDY_ANN in controllers:
        meta = describe(make_controller(for_controller(base, STUDY_ANN, args.checkpoint)))
        train_range = meta.get("checkpoint_meta", {}).get("payload_range_kg")
    files.append(out / "payload_grid.png")
    plot_payload_grid(rows, files[-1], train_range)

    # payload change: start empty, pick up, drop
    change = {c: run_experiment(cfg) for c, cfg in change_cfgs.items()}
    crows = [{"controller": c, **r} for c, res in change.items()
             for r in change_response(res, events)[1:]]
    files += write_table(crows, out / "payload_change",
                         title=f"payload picked up and dropped at {args.hold_angle:g} rad")
    print((out / "payload_change.md").read_text())
    files.append(out / "payload_change.png")
    plot_payload_change(change, events[1:], files[-1])
    if not args.no_video:
        files.append(out / "payload_change_side_by_side.mp4")
        side_by_side_video(change, files[-1], args.fps, args.width, args.height,
                           live_plot=args.live_plot)
    files.append(out / "manifest.json")
    atomic_write_json(files[-1], manifest({"args": args_for_manifest(args), "base": base.to_dict(),
                                           "events": events}))
    print(f"wrote {len(files)} files to {out}/")
    return 0


def cli() -> None:
    run_main(main, PROG)


if __name__ == "__main__":
    cli()
