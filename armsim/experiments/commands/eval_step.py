"""Step tracking: PID and ANN on the same references (a single step and random steps).

    python scripts/eval_step.py                      # pid and ann-mrc, default references
    python scripts/eval_step.py --payload 1.0 --random-duration 40

Writes to --out: step_metrics.{md,csv,json} (one table: RiseTime, SettlingTime, Overshoot,
steady-state error, IAE, ISE, MSE, ReferenceModelMSE, peak voltage and current), overlay_step.png,
overlay_random.png, step_side_by_side.mp4 (left to right in --controllers order, each arm with
its green ghost reference) and manifest.json. Fault flags (--supply-sag, --torque-impulse, ...;
none by default) apply to every run; scripts/eval_faults.py compares the faults one by one.
"""

from __future__ import annotations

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

PROG = "eval_step.py"


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    add_comparison_args(p)
    p.add_argument("--payload", type=number(0, 100), default=0.5, metavar="KG")
    p.add_argument("--step-to", type=number(-3.14, 3.14), default=0.5, metavar="RAD")
    p.add_argument("--step-duration", type=number(1, 3600), default=8.0, metavar="S")
    p.add_argument("--random-duration", type=number(1, 3600), default=30.0, metavar="S")
    p.add_argument("--ref-seed", type=number(0, 2**32 - 1, integer=True), default=2024,
                   help="seed of the random-step reference (default 2024, not a training seed)")
    p.add_argument("--video-reference", choices=["step", "random"], default="random",
                   help="which reference the side-by-side video shows (default random)")
    add_fault_args(p, title="plant faults in every run (off by default; repeatable)")
    add_output_args(p)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    controllers = comparison_controllers(args)
    from armsim.experiments.evaluate import (
        STEP_REFERENCE,
        compare_on_references,
        metric_row,
        plot_overlay,
        random_reference,
        side_by_side_video,
    )
    from armsim.experiments.results import manifest, write_table
    from armsim.experiments.run import (
        base_config,
        check_video,
        describe,
        for_controller,
        prepare,
    )
    from armsim.io import atomic_write_json

    base = base_config(args.config)
    check_fault_flags(args, min(args.step_duration, args.random_duration),
                      base.motor.supply_voltage_v, run="--step-duration/--random-duration")
    base = base.with_(arm={"payload_kg": args.payload},
                      faults=base.faults + faults_from_args(args).events)
    refs = {"step": (STEP_REFERENCE.__class__(0.0, args.step_to, STEP_REFERENCE.time_s),
                     args.step_duration),
            "random": (random_reference(args.ref_seed), args.random_duration)}
    for c in controllers:  # a bad checkpoint, config or fault fails before any output
        for ref, duration in refs.values():
            for_controller(base, c, args.checkpoint, reference=ref,
                           sim={"duration_s": duration})
        prepared = prepare(for_controller(base, c, args.checkpoint))
        if not args.no_video:
            check_video(prepared, args.width, args.height, panels=len(args.controllers))
    out = output_dir(args.out, "eval_step-", args.overwrite)
    results = compare_on_references(base, controllers, refs, args.checkpoint)
    rows = [metric_row(res, reference=ref, controller=c)
            for ref, by_c in results.items() for c, res in by_c.items()]
    files = write_table(rows, out / "step_metrics",
                        title=f"step tracking at {args.payload:g} kg")
    print((out / "step_metrics.md").read_text())
    for ref, by_c in results.items():
        files.append(out / f"overlay_{ref}.png")
        plot_overlay(by_c, files[-1], f"{' vs '.join(by_c)} on the {ref} reference, "
                                      f"{args.payload:g} kg")
    if not args.no_video:
        files.append(out / f"{args.video_reference}_side_by_side.mp4")
        side_by_side_video(results[args.video_reference], files[-1], args.fps, args.width,
                           args.height, live_plot=args.live_plot)
    files.append(out / "manifest.json")
    atomic_write_json(files[-1], manifest(
        {"args": args_for_manifest(args), "base": base.to_dict(),
         "references": {k: {"reference": r.describe(), "duration_s": d}
                        for k, (r, d) in refs.items()}},
        controllers={c: describe(r.controller) for c, r in results["step"].items()}))
    print(f"wrote {len(files)} files to {out}/")
    return 0


def cli() -> None:
    run_main(main, PROG)


if __name__ == "__main__":
    cli()
