"""Run one closed-loop experiment of the DC-motor arm: a metrics table, response.png, arm.mp4.

    python scripts/run_arm.py --controller ann --payload 0.5
    python scripts/run_arm.py --controller pid-tuned --reference random --duration 20
    python scripts/run_arm.py --controller voltage --voltage 6 --duration 2 --no-video
    python scripts/run_arm.py --config my_experiment.json --kp 30

    python scripts/run_arm.py --controller ann --no-video --viewer   # on a desktop: watch it

Writes to --out (default: a new timestamped folder under runs/): trajectory.csv,
metrics.json, response.png, arm.mp4 (unless --no-video) and manifest.json; the folder appears
complete or not at all. Every setting is checked before any work: a bad one exits with status
2 and one line.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import time
from pathlib import Path

from armsim.errors import UserError, short
from armsim.experiments.cli import (
    add_fault_args,
    add_output_args,
    controller_choice,
    faults_from_args,
    number,
    option_value,
    path_arg,
    payload_change,
    payload_kg,
)

SHORTHANDS = (("--kp", "kp", "kp"), ("--ki", "ki", "ki"), ("--kd", "kd", "kd"),
              ("--voltage", "voltage", "volts"), ("--checkpoint", "checkpoint", "checkpoint"))


def arguments(p: argparse.ArgumentParser) -> None:
    from controllers import registry

    p.epilog = ("Settings not given keep the --config file's value, else the default (maxon "
                "RE 40 + GP 42 C 43:1 motor, 0.3 m link; see arm_models/README.md).")
    p.add_argument("--controller", type=controller_choice, default=None, metavar="NAME",
                   help="; ".join(f"{n}: {registry.spec(n).summary}" for n in registry.names())
                   + f"; a shipped gains file ({', '.join(registry.shipped_gains())}) or a "
                     "path FILE.json; or your own 'package.module:Class' / 'file.py:Class'. "
                     "Default: pid")
    p.add_argument("--gains", type=controller_choice, metavar="FILE",
                   help="a gains file (`armsim tune`): its controller and options; flags such "
                        "as --kp override them")
    from armsim.experiments.plants import add_plant_arg

    add_plant_arg(p)
    p.add_argument("--config", type=path_arg, help="JSON file with any of: controller, "
                   "options, arm, motor, sensor, sim, reference, payload_events, faults, "
                   "reference_model, model_xml")
    p.add_argument("--model", type=path_arg, metavar="MJCF",
                   help="MJCF scene with the joint 'shoulder', bodies 'link', 'payload', "
                        "'ghost', actuator 'motor', camera 'side' (default arm_models/scene.xml)")
    g = p.add_argument_group("plant")
    g.add_argument("--payload", type=payload_kg, metavar="KG",
                   help="tip payload in kg, 0-100 (default 0.5)")
    g.add_argument("--payload-change", type=payload_change, action="append", default=None,
                   metavar="T:KG", help="change the payload to KG at time T s during the run "
                                        "(repeatable), e.g. --payload-change 3:1.5")
    g.add_argument("--noise-std", type=number(0, 1), metavar="RAD",
                   help="Gaussian angle-measurement noise, rad (default 0)")
    g.add_argument("--encoder-counts", type=number(0, 1e9, integer=True), metavar="N",
                   help="encoder counts per joint revolution, 0 = exact (default 88064)")
    g = p.add_argument_group("timing")
    g.add_argument("--duration", type=number(0, 3600, low_open=True), metavar="S",
                   help="run length in s (default 8)")
    g.add_argument("--physics-dt", type=number(1e-5, 0.01), metavar="S",
                   help="physics step in s (default 0.001)")
    g.add_argument("--control-dt", type=number(1e-5, 1.0), metavar="S",
                   help="control period in s, a whole multiple of the physics step "
                        "(default 0.001)")
    g.add_argument("--initial-angle", type=number(-math.pi, math.pi), metavar="RAD",
                   help="initial angle, rad; 0 hangs down (default 0)")
    g.add_argument("--seed", type=number(0, 2**32 - 1, integer=True),
                   help="seed for the sensor noise and the random reference (default 0)")
    g = p.add_argument_group("reference")
    g.add_argument("--reference", default=None, metavar="{step,random,FILE.csv}",
                   help="a step (default), random steps, or a CSV with columns "
                        "time_s,reference_rad")
    g.add_argument("--step-from", type=number(-math.pi, math.pi), default=0.0, metavar="RAD",
                   help="step start, rad (default 0)")
    g.add_argument("--step-to", type=number(-math.pi, math.pi), default=0.5, metavar="RAD",
                   help="step target, rad (default 0.5)")
    g.add_argument("--step-time", type=number(0, 3600), default=None, metavar="S",
                   help="time of the step, s, inside the run (default 0.5)")
    g.add_argument("--ref-range", type=number(-math.pi, math.pi), nargs=2, default=[-0.7, 0.7],
                   metavar=("LO", "HI"), help="random-step levels, rad (default -0.7 0.7)")
    g.add_argument("--ref-hold", type=number(0.01, 1000), nargs=2, default=[1.0, 3.0],
                   metavar=("MIN", "MAX"), help="random-step hold times, s (default 1 3)")
    g = p.add_argument_group("controller options")
    g.add_argument("--kp", type=number(0, 1e4), help="proportional gain, V/rad (pid: 25)")
    g.add_argument("--ki", type=number(0, 1e4), help="integral gain, V/(rad*s) (pid: 17)")
    g.add_argument("--kd", type=number(0, 1e4), help="derivative gain, V/(rad/s) (pid: 11)")
    g.add_argument("--voltage", type=number(-1000, 1000), metavar="V",
                   help="open-loop voltage for --controller voltage (default 0)")
    g.add_argument("--checkpoint", type=path_arg, help="a checkpoint for ann or ann-mrc "
                                                       "(default: the shipped one)")
    g.add_argument("--label", type=label_arg, default=None, metavar="NAME",
                   help="the controller's name in the table, the figure's title and the "
                        "folder name (default: a gains file's or a plug-in class's name, else "
                        "the --controller text)")
    g.add_argument("--option", action="append", default=None, metavar="NAME=VALUE",
                   help="any option of the controller (a keyword argument of its class), "
                        "converted to the type of its default; repeatable")
    add_fault_args(p, payload=False)
    add_output_args(p)
    p.add_argument("--viewer", action="store_true",
                   help="after the run, replay it at real speed in MuJoCo's interactive viewer "
                        "(needs a display; without one: an error before any work)")


def label_arg(text: str) -> str:
    """A --label: printable, 1-64 characters, no surrounding spaces."""
    if not (0 < len(text) <= 64 and text.isprintable() and text == text.strip()):
        raise argparse.ArgumentTypeError(f"{short(text)}: a label is 1-64 printable "
                                         f"characters without surrounding spaces")
    return text


def folder_word(label: str) -> str:
    """A label as the start of a folder name: letters, digits, ``.``, ``_`` and ``-`` only,
    never beginning with ``-`` or ``.`` (``compare_runs`` would take it for a flag)."""
    word = re.sub(r"[^A-Za-z0-9._-]+", "-", label).lstrip("-.")
    return word[:60] or "run"


def _is_file(text: str) -> bool:
    try:
        return Path(text).is_file()
    except (OSError, ValueError):
        return False


def _given(args, pairs) -> str:
    """The flags of ``pairs`` (flag, dest) that were given, else the config file."""
    return ", ".join(f"{flag} {getattr(args, dest)}" for flag, dest in pairs
                     if getattr(args, dest) is not None) or f"--config {args.config}"


def _replace(obj, flags: str, **changes):
    """``dataclasses.replace`` whose range errors name the flags that set the values."""
    try:
        return dataclasses.replace(obj, **changes)
    except UserError as exc:
        raise UserError(f"{flags}: {exc}") from None


def config_from_args(args):
    """The experiment of the flags over the --config file, and its label; every check names
    its flag."""
    from armsim.experiments.experiment import load_config
    from armsim.experiments.plants import plant
    from armsim.references import CsvReference, RandomStepsReference, StepReference
    from controllers import registry

    spec, extra = None, {}
    if getattr(args, "plant", None) is not None:
        if args.config is not None:
            raise UserError("give the plant as --plant or as --config, not both")
        spec = plant(args.plant)
        if args.controller is not None:
            args.controller, extra = spec.resolve(args.controller)
    cfg = load_config(args.config) if spec is None else spec.config
    label = None
    for flag, text in (("--gains", args.gains), ("--controller", args.controller)):
        if text is None:
            continue
        c = registry.choice(text)
        if c.gains is not None:
            if flag == "--controller" and args.gains is not None:
                raise UserError(f"--controller {text} is a gains file; give it once, with "
                                f"--controller or --gains")
            cfg = cfg.with_(controller=c.controller, options=c.options)
            label = c.label
        elif c.controller != cfg.controller:
            if args.gains is not None:
                g = registry.choice(args.gains)
                raise UserError(f"--gains {args.gains} holds gains of {g.controller}, not "
                                f"of --controller {text}")
            cfg = cfg.with_(controller=c.controller, options={})
        if flag == "--controller" and args.gains is None:
            label = c.label
    controller, options = cfg.controller, dict(cfg.options)
    if spec is not None:
        options = {**({} if args.gains or str(args.controller).endswith(".json") else
                      spec.model_options(controller)), **extra, **options}
    known = registry.options_of(controller)
    for flag, dest, key in SHORTHANDS:
        value = getattr(args, dest)
        if value is None:
            continue
        if key not in known:
            owners = [n for n in registry.names() if key in registry.options_of(n)]
            raise UserError(f"{flag} applies to --controller {'/'.join(owners)} only; the "
                            f"controller is {controller}")
        options[key] = str(value) if isinstance(value, Path) else value
    for text in args.option or ():
        name, value = option_value(controller, text)
        options[name] = value
    arm = cfg.arm if args.payload is None else _replace(cfg.arm, "--payload",
                                                        payload_kg=args.payload)
    sensor = _replace(cfg.sensor, _given(args, [("--noise-std", "noise_std"),
                                                ("--encoder-counts", "encoder_counts")]), **{
        k: v for k, v in (("noise_std_rad", args.noise_std),
                          ("counts_per_rev", args.encoder_counts)) if v is not None})
    sim = {k: v for k, v in (("duration_s", args.duration), ("physics_dt_s", args.physics_dt),
                             ("control_dt_s", args.control_dt),
                             ("initial_angle_rad", args.initial_angle),
                             ("seed", args.seed)) if v is not None}
    if "physics_dt_s" in sim and "control_dt_s" not in sim \
            and cfg.sim.control_dt_s == cfg.sim.physics_dt_s:
        sim["control_dt_s"] = sim["physics_dt_s"]
    sim = _replace(cfg.sim, _given(args, [("--duration", "duration"),
                                          ("--physics-dt", "physics_dt"),
                                          ("--control-dt", "control_dt")]), **sim)
    reference = cfg.reference
    if args.reference == "step" or (args.reference is None and not args.config):
        if args.step_time is not None and not args.step_time < sim.duration_s:
            raise UserError(f"--step-time {args.step_time:g} s is not inside the run "
                            f"(--duration {sim.duration_s:g} s); allowed: "
                            f"[0, {sim.duration_s:g}) s")
        reference = StepReference(args.step_from, args.step_to,
                                  0.5 if args.step_time is None else args.step_time)
    elif args.reference == "random":
        (lo, hi), (hmin, hmax) = args.ref_range, args.ref_hold
        if not lo < hi:
            raise UserError(f"--ref-range {lo:g} {hi:g}: LO must be below HI")
        if not hmin <= hmax:
            raise UserError(f"--ref-hold {hmin:g} {hmax:g}: MIN must not exceed MAX")
        reference = RandomStepsReference(seed=sim.seed, low_rad=lo, high_rad=hi,
                                         min_hold_s=hmin, max_hold_s=hmax)
    elif args.reference is not None:
        if not (args.reference.lower().endswith(".csv") or _is_file(args.reference)):
            raise UserError(f"--reference {short(args.reference)}: expected step, random or a "
                            f"FILE.csv with columns time_s,reference_rad")
        reference = CsvReference(args.reference)
    if isinstance(reference, StepReference) and not reference.time_s < sim.duration_s:
        raise UserError(f"the step at {reference.time_s:g} s is not inside the run "
                        f"(--duration {sim.duration_s:g} s); set --step-time in [0, "
                        f"{sim.duration_s:g}) s")
    events = faults_from_args(args, sim.duration_s, cfg.motor.supply_voltage_v)
    cfg = cfg.with_(controller=controller, options=options, arm=arm, sensor=sensor, sim=sim,
                    reference=reference,
                    payload_events=tuple(args.payload_change or cfg.payload_events),
                    faults=cfg.faults + events,
                    model_xml=str(args.model) if args.model is not None else cfg.model_xml)
    return cfg, args.label or label or controller


def main(args) -> int:
    from armsim.experiments.experiment import (
        check_video,
        output_bytes,
        payload_words,
        prepare,
        run,
        write_results,
    )
    from armsim.metrics import format_table
    from armsim.resources import check_disk
    from armsim.results import ResultsFolder, stage

    cfg, label = config_from_args(args)  # every parameter checked (dataclasses check too)
    if args.viewer:
        from armsim.viewer import display_problem

        problem = display_problem()
        if problem:
            raise UserError(f"--viewer: {problem}")
    prepared = prepare(cfg, label)  # a bad MJCF, checkpoint or option fails before any output
    if not args.no_video:
        check_video(prepared, args.width, args.height)
    folder = ResultsFolder(args.out, f"{folder_word(label)}-", args.overwrite)
    with folder:
        out = folder.path
        check_disk(out, output_bytes(cfg, not args.no_video, args.fps, args.width,
                                     args.height), "the results")
        t0 = time.perf_counter()
        result = run(prepared)
        t_sim = time.perf_counter() - t0
        stage("simulated")
        print(f"{label} at {payload_words(cfg)}, {cfg.sim.duration_s:g} s simulated in "
              f"{t_sim:.2f} s ({cfg.sim.n_steps / t_sim:,.0f} physics steps/s)")
        print(format_table({label: result.metrics}))
        files = write_results(result, out, video=not args.no_video, fps=args.fps,
                              width=args.width, height=args.height, live_plot=args.live_plot)
    if cfg.faults:
        print(f"faults: {', '.join(e.kind for e in cfg.faults)}")
    print(f"\nwrote {len(files)} files to {folder.final}/: " + ", ".join(f.name for f in files))
    if args.viewer:
        from armsim.viewer import show

        print("replaying the run in MuJoCo's viewer at real speed (close the window to end)")
        show(result.plant.model, result.trajectory)
    return 0
