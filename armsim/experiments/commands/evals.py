"""Compare controllers on the same runs: step tracking, a payload grid, plant faults.

    python scripts/eval_step.py                      # pid and ann-mrc on a step and on random steps
    python scripts/eval_load.py --controllers pid ann pid2dof-tuned
    python scripts/eval_faults.py --supply-sag 1:1:2
    python scripts/eval_adaptation.py                # ann-adaptive's weights over 10 minutes

Each writes its tables (markdown, CSV, JSON), plots, (step, load) a side-by-side MP4 and a
manifest into --out; the folder appears complete or not at all.
"""

from __future__ import annotations

import argparse
import math

from armsim import plots
from armsim.errors import UserError
from armsim.experiments.cli import (
    add_comparison_args,
    add_fault_args,
    add_output_args,
    args_for_manifest,
    comparison_controllers,
    faults_from_args,
    integer,
    number,
    path_arg,
    payload_kg,
)


def _base(args):
    from armsim.experiments.experiment import load_config
    from armsim.experiments.plants import plant

    if getattr(args, "plant", None) is None:
        return load_config(args.config)
    if args.config is not None:
        raise UserError("give the plant as --plant or as --config, not both")
    return plant(args.plant).config


def _check(base, controllers, checkpoint, video: bool, width: int, height: int, **changes):
    """Every controller built on ``base`` (a bad checkpoint, config or fault fails before any
    output), its video checked against the framebuffer."""
    from armsim.experiments.experiment import check_video, for_controller, prepare

    for c in controllers:
        prepared = prepare(for_controller(base, c, checkpoint, **changes))
        if video:
            check_video(prepared, width, height, panels=len(controllers))


def _finish(folder, files, config: dict, **extra) -> None:
    from armsim.io import atomic_write_json
    from armsim.results import manifest

    files.append(folder.path / "manifest.json")
    atomic_write_json(files[-1], manifest(config, **extra))


# -- eval step -------------------------------------------------------------------------------
def step_arguments(p: argparse.ArgumentParser) -> None:
    add_comparison_args(p)
    p.add_argument("--payload", type=payload_kg, default=0.5, metavar="KG",
                   help="tip payload, kg (0.5)")
    p.add_argument("--step-to", type=number(-3.14, 3.14), default=0.5, metavar="RAD",
                   help="target of the step from 0 rad at 0.5 s (0.5)")
    p.add_argument("--step-duration", type=number(1, 3600), default=8.0, metavar="S",
                   help="length of the step run, s (8)")
    p.add_argument("--random-duration", type=number(1, 3600), default=30.0, metavar="S",
                   help="length of the random-step run, s (30)")
    p.add_argument("--ref-seed", type=integer(0, 2**32 - 1), default=2024,
                   help="seed of the random-step reference (default 2024, not a training seed)")
    p.add_argument("--video-reference", choices=["step", "random"], default="random",
                   help="which reference the side-by-side video shows (default random)")
    add_fault_args(p, title="plant faults in every run (off by default; repeatable)")
    add_output_args(p)


def step_main(args) -> int:
    from armsim.experiments.experiment import (
        STEP_REFERENCE,
        describe,
        for_controller,
        label_of,
        metric_row,
        random_reference,
        run_experiment,
        side_by_side_video,
    )
    from armsim.references import StepReference
    from armsim.results import ResultsFolder, stage, write_table

    controllers = comparison_controllers(args)
    base = _base(args)
    events = faults_from_args(args, min(args.step_duration, args.random_duration),
                              base.motor.supply_voltage_v, "--step-duration/--random-duration")
    base = base.with_(arm={"payload_kg": args.payload}, faults=base.faults + events,
                      payload_events=tuple(args.payload_change or base.payload_events))
    refs = {"step": (StepReference(0.0, args.step_to, STEP_REFERENCE.time_s),
                     args.step_duration),
            "random": (random_reference(args.ref_seed), args.random_duration)}
    for ref, duration in refs.values():
        _check(base, controllers, args.checkpoint, not args.no_video, args.width, args.height,
               reference=ref, sim={"duration_s": duration})
    folder = ResultsFolder(args.out, "eval_step-", args.overwrite)
    with folder:
        out = folder.path
        results = {name: {label_of(c): run_experiment(for_controller(
            base, c, args.checkpoint, reference=ref, sim={"duration_s": duration}),
            label_of(c)) for c in controllers} for name, (ref, duration) in refs.items()}
        stage("simulated")
        rows = [metric_row(res, reference=ref, controller=c)
                for ref, by_c in results.items() for c, res in by_c.items()]
        files = write_table(rows, out / "step_metrics",
                            title=f"step tracking at {args.payload:g} kg")
        print((out / "step_metrics.md").read_text())
        for ref, by_c in results.items():
            files.append(out / f"overlay_{ref}.png")
            plots.overlay(files[-1], {c: (r.trajectory, r.model_output_rad)
                                      for c, r in by_c.items()},
                          (" vs ".join(by_c) if len(by_c) <= 3 else f"{len(by_c)} controllers")
                          + f" on the {ref} reference, {args.payload:g} kg")
        if not args.no_video:
            files.append(out / f"{args.video_reference}_side_by_side.mp4")
            side_by_side_video(results[args.video_reference], files[-1], args.fps,
                               args.width, args.height, live_plot=args.live_plot)
        _finish(folder, files, {"args": args_for_manifest(args), "base": base.to_dict(),
                                "references": {k: {"reference": r.describe(), "duration_s": d}
                                               for k, (r, d) in refs.items()}},
                controllers={c: describe(r.controller) for c, r in results["step"].items()})
    print(f"wrote {len(files)} files to {folder.final}/")
    return 0


# -- eval load -------------------------------------------------------------------------------
def load_arguments(p: argparse.ArgumentParser) -> None:
    from armsim.io import available_cores

    add_comparison_args(p)
    p.add_argument("--payloads", type=payload_kg, nargs="+", metavar="KG",
                   default=[0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0],
                   help="payload grid, kg (default 0 to 2 in 0.25 steps)")
    p.add_argument("--step-to", type=number(-math.pi, math.pi), default=0.5, metavar="RAD",
                   help="step of the grid runs, from 0 at 0.5 s (default 0.5 rad)")
    p.add_argument("--grid-duration", type=number(1, 3600), default=8.0, metavar="S",
                   help="length of each grid run, s (8)")
    p.add_argument("--hold-angle", type=number(-math.pi, math.pi), default=1.0, metavar="RAD",
                   help="angle held during the payload change run (default 1.0 rad)")
    p.add_argument("--pick-up", type=number(0, 3600), nargs=2, default=[4.0, 1.0],
                   metavar=("T", "KG"), help="pick up KG at time T s (default 4 1.0)")
    p.add_argument("--drop-at", type=number(0, 3600), default=9.0, metavar="T",
                   help="drop the payload at T s (default 9)")
    p.add_argument("--change-duration", type=number(1, 3600), default=14.0, metavar="S",
                   help="length of the payload change run, s (14)")
    p.add_argument("--threads", type=integer(1, 256), default=available_cores(),
                   help=f"threads for the batched payload grid (default: the available "
                        f"cores, {available_cores()}; the numbers do not depend on it)")
    add_fault_args(p, payload=False, title="plant faults in every run (off by default; "
                                           "repeatable)")
    add_output_args(p)


def load_main(args) -> int:
    from armsim.experiments.experiment import (
        STEP_REFERENCE,
        build_controller,
        change_response,
        describe,
        for_controller,
        label_of,
        payload_grid,
        run_experiment,
        side_by_side_video,
    )
    from armsim.references import StepReference
    from armsim.results import ResultsFolder, stage, write_table

    controllers = comparison_controllers(args)
    (t_pick, kg_pick), t_drop = args.pick_up, args.drop_at
    if not (0 < t_pick < t_drop < args.change_duration):
        raise UserError(f"need 0 < pick-up time ({t_pick}) < --drop-at ({t_drop}) < "
                        f"--change-duration ({args.change_duration})")
    base = _base(args)
    events = faults_from_args(args, min(args.grid_duration, args.change_duration),
                              base.motor.supply_voltage_v, "--grid-duration/--change-duration")
    base = base.with_(reference=StepReference(0.0, args.step_to, STEP_REFERENCE.time_s),
                      sim={"duration_s": args.grid_duration}, faults=base.faults + events)
    hold = StepReference(args.hold_angle, args.hold_angle, 0.0)
    changes = [(0.0, 0.0), (t_pick, kg_pick), (t_drop, 0.0)]
    change_cfgs = {label_of(c): for_controller(
        base, c, args.checkpoint, payload_events=changes[1:], reference=hold,
        arm={"payload_kg": 0.0}, sim={"duration_s": args.change_duration,
                                      "initial_angle_rad": args.hold_angle})
        for c in controllers}
    _check(base, controllers, args.checkpoint, not args.no_video, args.width, args.height)
    folder = ResultsFolder(args.out, "eval_load-", args.overwrite)
    with folder:
        out = folder.path
        rows = payload_grid(base, controllers, args.payloads, args.checkpoint, args.threads)
        stage("simulated")
        files = write_table(rows, out / "payload_grid", title="metrics against payload")
        print((out / "payload_grid.md").read_text())
        train_range = None
        if "ann-mrc" in controllers:
            meta = describe(build_controller(for_controller(base, "ann-mrc", args.checkpoint)))
            train_range = meta.get("checkpoint_meta", {}).get("payload_range_kg")
        files.append(out / "payload_grid.png")
        plots.against_payload(files[-1], rows, train_range)
        change = {c: run_experiment(cfg, c) for c, cfg in change_cfgs.items()}
        crows = [{"controller": c, **r} for c, res in change.items()
                 for r in change_response(res.trajectory, changes)[1:]]
        files += write_table(crows, out / "payload_change",
                             title=f"payload picked up and dropped at {args.hold_angle:g} rad")
        print((out / "payload_change.md").read_text())
        files.append(out / "payload_change.png")
        plots.overlay(files[-1], {c: (r.trajectory, r.model_output_rad)
                                  for c, r in change.items()},
                      f"payload picked up and dropped, holding {args.hold_angle:g} rad",
                      "current_a")
        if not args.no_video:
            files.append(out / "payload_change_side_by_side.mp4")
            side_by_side_video(change, files[-1], args.fps, args.width, args.height,
                               live_plot=args.live_plot)
        _finish(folder, files, {"args": args_for_manifest(args), "base": base.to_dict(),
                                "events": changes})
    print(f"wrote {len(files)} files to {folder.final}/")
    return 0


# -- eval faults -----------------------------------------------------------------------------
def faults_arguments(p: argparse.ArgumentParser) -> None:
    add_comparison_args(p)
    p.add_argument("--payload", type=payload_kg, default=0.5, metavar="KG",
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


def faults_main(args) -> int:
    from armsim.experiments.experiment import (
        BASELINE,
        describe,
        fault_response,
        fault_scenarios,
        for_controller,
        label_of,
        run_experiment,
    )
    from armsim.faults import Faults, PayloadChange
    from armsim.references import StepReference
    from armsim.results import ResultsFolder, stage, write_table

    controllers = comparison_controllers(args)
    if not args.step_time < args.duration:
        raise UserError(f"--step-time {args.step_time:g} s must be inside the run "
                        f"(--duration {args.duration:g} s)")
    base = _base(args).with_(arm={"payload_kg": args.payload},
                             sim={"duration_s": args.duration, "initial_angle_rad": 0.0},
                             reference=StepReference(0.0, args.step_to, args.step_time))
    chosen = faults_from_args(args, args.duration, base.motor.supply_voltage_v)
    chosen += tuple(PayloadChange(t, kg) for t, kg in args.payload_change or ())
    twice = len({e.kind for e in chosen}) < len(chosen)  # the same kind twice: number them
    scenarios = ({(f"{e.kind}_{k + 1}" if twice else e.kind): Faults((e,))
                  for k, e in enumerate(chosen)} if chosen
                 else fault_scenarios(args.step_time, args.duration))
    scenarios = {BASELINE: Faults(), **{k: v for k, v in scenarios.items() if k != BASELINE}}
    for faults in scenarios.values():
        _check(base, controllers, args.checkpoint, False, 0, 0,
               faults=base.faults + faults.events)
    folder = ResultsFolder(args.out, "eval_faults-", args.overwrite)
    with folder:
        out = folder.path
        results = {name: {label_of(c): run_experiment(for_controller(
            base, c, args.checkpoint, faults=base.faults + faults.events), label_of(c))
            for c in controllers} for name, faults in scenarios.items()}
        stage("simulated")
        rows = []
        for name, by_c in results.items():
            window = scenarios[name].window()
            start, end = window if window else (args.step_time, args.step_time)
            rows += [{"scenario": name, "controller": c, "fault_start_s": start,
                      "fault_end_s": end, **fault_response(res, results[BASELINE][c], start,
                                                           args.band)}
                     for c, res in by_c.items()]
        files = write_table(rows, out / "fault_response",
                            title=f"fault scenarios, step 0 -> {args.step_to:g} rad at "
                                  f"{args.step_time:g} s, {args.payload:g} kg")
        print((out / "fault_response.md").read_text())
        files.append(out / "fault_response.png")
        plots.faults(files[-1], {n: {c: r.trajectory for c, r in by_c.items()}
                                 for n, by_c in results.items()},
                     {n: f.window() for n, f in scenarios.items()}, BASELINE)
        _finish(folder, files, {"args": args_for_manifest(args), "base": base.to_dict(),
                                "scenarios": {k: v.to_list() for k, v in scenarios.items()}},
                controllers={c: describe(r.controller)
                             for c, r in results[BASELINE].items()})
    print(f"wrote {len(files)} files to {folder.final}/")
    return 0


# -- eval adaptation ---------------------------------------------------------------------------
def adaptation_arguments(p: argparse.ArgumentParser) -> None:
    from armsim.experiments.adaptation import SwitchingRun

    d = SwitchingRun()
    p.add_argument("--controller", choices=("ann-adaptive", "neural-fly"),
                   default="ann-adaptive", help="whose weights (ann-adaptive)")
    p.add_argument("--checkpoint", type=path_arg, default=None,
                   help="a checkpoint of that controller (default: the shipped one)")
    p.add_argument("--duration", type=number(1, 7200), default=d.duration_s, metavar="S",
                   help=f"length of the run, s ({d.duration_s:g})")
    p.add_argument("--switch-every", type=number(0.01, 3600), default=d.switch_every_s,
                   metavar="S", help=f"time between payload changes, s ({d.switch_every_s:g})")
    p.add_argument("--payload-range", nargs=2, type=payload_kg, metavar=("LO", "HI"),
                   default=d.payload_range_kg, help="each new payload uniform in this range, kg "
                                                    "(0 2)")
    p.add_argument("--noise-std", type=number(0, 1), default=d.noise_std_rad, metavar="RAD",
                   help=f"encoder noise, rad ({d.noise_std_rad:g})")
    p.add_argument("--seed", type=integer(0, 2**62), default=d.seed,
                   help=f"reference, noise and payload seed, never a test seed ({d.seed})")
    add_output_args(p, video=False)


def adaptation_main(args) -> int:
    from armsim.experiments.adaptation import SwitchingRun, plot_weights, weights_run
    from armsim.io import atomic_write_json, atomic_write_text
    from armsim.results import ResultsFolder
    if args.controller == "neural-fly":
        from controllers.neural_fly import from_checkpoint
    else:
        from controllers.ann_adaptive import from_checkpoint

    run = SwitchingRun(duration_s=args.duration, switch_every_s=args.switch_every,
                       payload_range_kg=tuple(args.payload_range),
                       noise_std_rad=args.noise_std, seed=args.seed)
    controller = from_checkpoint(1e-3, 24.0, None if args.checkpoint is None
                                 else str(args.checkpoint))
    folder = ResultsFolder(args.out, "eval_adaptation-", args.overwrite)
    with folder:
        out = folder.path
        result = weights_run(controller, run)
        s = result["summary"]
        every = max(1, int(round(0.1 / 1e-3)))  # the CSV at 0.1 s
        rows = ["time_s,distance,norm,payload_estimate_kg"] + [
            f"{t!r},{d!r},{m!r},{p!r}" for t, d, m, p in zip(
                result["time_s"][::every], result["distance"][::every],
                result["norm"][::every], result["payload_estimate_kg"][::every], strict=True)]
        files = [out / "weights.csv", out / "weights.png", out / "summary.json"]
        atomic_write_text(files[0], "\n".join(rows) + "\n")
        plot_weights(files[1], result, run, name=args.controller)
        atomic_write_json(files[2], {"run": run.to_dict(), **s})
        print(f"weights over {run.duration_s:g} s ({s['switches']} payload switches, noise "
              f"{run.noise_std_rad:g} rad): |theta - theta0| at most {s['max_distance']:.4g} "
              f"(projection radius {s['radius_v']:g}, active {s['projection_active_fraction']:.3g}"
              f" of the time), |theta| at most {s['max_norm']:.4g} (|theta0| "
              f"{s['theta0_norm']:.4g}); per minute, the largest distance: "
              + " ".join(f"{v:.3g}" for v in s["max_distance_per_minute"]))
        _finish(folder, files, {"args": args_for_manifest(args), "run": run.to_dict()},
                controller=controller.describe())
    print(f"wrote {len(files) + 1} files to {folder.final}/")
    return 0


SUBCOMMANDS = {
    "step": (step_arguments, step_main, "controllers on one step and on random steps: a "
                                        "table, overlay plots, a side-by-side MP4"),
    "load": (load_arguments, load_main, "a payload grid 0-2 kg and a payload picked up and "
                                        "dropped during a run"),
    "faults": (faults_arguments, faults_main, "each controller through each plant fault: "
                                              "deviation from its fault-free run, recovery"),
    "adaptation": (adaptation_arguments, adaptation_main, "ann-adaptive's (or neural-fly's) "
                   "weights over a long "
                   "run with payload switches and noise: their norm against time (PNG)"),
}
