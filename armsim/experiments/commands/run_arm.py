"""Run one closed-loop experiment of the DC-motor arm and write its results folder.

Examples:
    python scripts/run_arm.py --controller pid --payload 0.5
    python scripts/run_arm.py --controller ann --payload 0.5 --reference random --duration 20
    python scripts/run_arm.py --controller voltage --voltage 6 --duration 2 --no-video
    python scripts/run_arm.py --config my_experiment.json --kp 30
    python scripts/run_arm.py --gains pid2dof-tuned --reference random --duration 20

Writes to --out (default: a new timestamped folder under runs/; a folder that already holds
files is refused unless --overwrite): trajectory.csv, metrics.json, response.png, arm.mp4
(unless --no-video) and manifest.json. Plant faults (--noise-burst, --encoder-dropout,
--supply-sag, --torque-impulse, --payload-change) are switched on per run; see armsim/faults.py.
Every setting is checked before any work: a bad one exits with status 2 and one line.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

from armsim.errors import UserError
from armsim.experiments import registry
from armsim.experiments.cli import (
    ArgumentParser,
    add_fault_args,
    add_output_args,
    check_fault_flags,
    controller_name,
    faults_from_args,
    gains_file,
    number,
    output_dir,
    payload_change,
    run_main,
)

PROG = "run_arm.py"


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0],
                       epilog="Settings not given keep the --config file's value, else the "
                              "default (maxon RE 40 + GP 42 C 43:1 motor, 0.3 m link; see "
                              "arm_models/README.md).")
    p.add_argument("--controller", type=controller_name, default=None, metavar="NAME",
                   help="; ".join(f"{s.name}: {s.summary}" for s in map(registry.spec,
                                                                        registry.names()))
                   + "; or your own as 'package.module:Class' or 'file.py:Class'. Default: pid")
    p.add_argument("--gains", type=gains_file, metavar="FILE",
                   help="a gains file (scripts/tune_pid.py; a path, or a shipped name such as "
                        "pid-tuned): its controller and options; flags such as --kp override "
                        "them")
    p.add_argument("--config", type=Path, help="JSON file with any of: controller, options, "
                   "arm, motor, sensor, sim, reference, payload_events, faults, "
                   "reference_model, model_xml")
    p.add_argument("--model", type=Path, metavar="MJCF",
                   help="MJCF scene with the joint 'shoulder', bodies 'link', 'payload', "
                        "'ghost', actuator 'motor', camera 'side' (default arm_models/scene.xml)")
    g = p.add_argument_group("plant")
    g.add_argument("--payload", type=number(0, 100), metavar="KG",
                   help="tip payload in kg, 0-100 (default 0.5)")
    g.add_argument("--payload-change", type=payload_change, action="append", default=None,
                   metavar="T:KG",
                   help="change the payload to KG at time T s during the run (repeatable), "
                        "e.g. --payload-change 3:1.5 --payload-change 6:0")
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
    g.add_argument("--step-from", type=number(-math.pi, math.pi), default=0.0, metavar="RAD")
    g.add_argument("--step-to", type=number(-math.pi, math.pi), default=0.5, metavar="RAD",
                   help="step target, rad (default 0.5)")
    g.add_argument("--step-time", type=number(0, 3600), default=None, metavar="S",
                   help="time of the step, s, inside the run (default 0.5)")
    g.add_argument("--ref-range", type=number(-math.pi, math.pi), nargs=2, default=[-0.7, 0.7],
                   metavar=("LO", "HI"), help="random-step levels, rad (default -0.7 0.7)")
    g.add_argument("--ref-hold", type=number(0.01, 1000), nargs=2, default=[1.0, 3.0],
                   metavar=("MIN", "MAX"), help="random-step hold times, s (default 1 3)")
    g = p.add_argument_group("controllers")
    g.add_argument("--kp", type=number(0, 1e4), help="PID proportional gain, V/rad (25)")
    g.add_argument("--ki", type=number(0, 1e4), help="PID integral gain, V/(rad*s) (17)")
    g.add_argument("--kd", type=number(0, 1e4), help="PID derivative gain, V/(rad/s) (11)")
    g.add_argument("--voltage", type=number(-1000, 1000), metavar="V",
                   help="open-loop voltage for --controller voltage (default 0)")
    g.add_argument("--checkpoint", type=Path, help="ANN checkpoint (default: the shipped one)")
    g.add_argument("--option", action="append", default=None, metavar="NAME=VALUE",
                   help="any option of the controller (a keyword argument of its class), "
                        "VALUE as JSON (a number, true, \"text\") or else a string; "
                        "repeatable")
    add_fault_args(p, payload=False)
    add_output_args(p)
    return p


SHORTHANDS = (("--kp", "kp", "kp"), ("--ki", "ki", "ki"), ("--kd", "kd", "kd"),
              ("--voltage", "voltage", "volts"), ("--checkpoint", "checkpoint", "checkpoint"))


def option(text: str) -> tuple[str, object]:
    """``NAME=VALUE`` of ``--option``: the value as JSON, else as a string."""
    name, sep, raw = text.partition("=")
    if not (sep and name.strip()):
        raise UserError(f"--option {text!r}: expected NAME=VALUE, e.g. --option kp=30")
    try:
        value = json.loads(raw)
    except ValueError:
        value = raw
    return name.strip(), value


def _given(args, pairs) -> str:
    return ", ".join(f"{flag} {getattr(args, dest)}" for flag, dest in pairs
                     if getattr(args, dest) is not None) or f"--config {args.config}"


def _replace(obj, flags: str, **changes):
    """``dataclasses.replace`` whose range errors name the flags that set the values."""
    import dataclasses

    try:
        return dataclasses.replace(obj, **changes)
    except UserError as exc:
        raise UserError(f"{flags}: {exc}") from None


def config_from_args(args):
    """The experiment of the flags over the --config file; every check names its flag."""
    from armsim.experiments.config import ExperimentConfig
    from armsim.references import CsvReference, RandomStepsReference, StepReference

    cfg = ExperimentConfig.from_file(args.config) if args.config else ExperimentConfig()
    if args.gains is not None:
        from armsim.experiments import gains

        g = gains.lookup(args.gains) or gains.read(args.gains)
        if args.controller is not None and args.controller != g.controller:
            raise UserError(f"--gains {args.gains} holds gains of {g.controller}, not of "
                            f"--controller {args.controller}")
        cfg = cfg.with_(controller=g.controller, options=g.options)
    controller = args.controller or cfg.controller
    options = dict(cfg.options) if controller == cfg.controller else {}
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
        name, value = option(text)
        options[name] = value
    arm = cfg.arm if args.payload is None else _replace(cfg.arm, "--payload",
                                                        payload_kg=args.payload)
    sensor = {k: v for k, v in (("noise_std_rad", args.noise_std),
                                ("counts_per_rev", args.encoder_counts)) if v is not None}
    sensor = _replace(cfg.sensor, _given(args, [("--noise-std", "noise_std"),
                                                ("--encoder-counts", "encoder_counts")]),
                      **sensor)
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
        if not (args.reference.lower().endswith(".csv") or Path(args.reference).is_file()):
            raise UserError(f"--reference {args.reference!r}: expected step, random or a "
                            f"FILE.csv with columns time_s,reference_rad")
        reference = CsvReference(args.reference)
    if isinstance(reference, StepReference) and not reference.time_s < sim.duration_s:
        raise UserError(f"the step at {reference.time_s:g} s is not inside the run "
                        f"(--duration {sim.duration_s:g} s); set --step-time in [0, "
                        f"{sim.duration_s:g}) s")
    check_fault_flags(args, sim.duration_s, cfg.motor.supply_voltage_v)
    return cfg.with_(controller=controller, options=options, arm=arm, sensor=sensor, sim=sim,
                     reference=reference,
                     payload_events=tuple(args.payload_change or cfg.payload_events),
                     faults=cfg.faults + faults_from_args(args, payload=False).events,
                     model_xml=str(args.model) if args.model is not None else cfg.model_xml)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    cfg = config_from_args(args)  # validates every parameter (dataclasses check themselves)
    from armsim.experiments.run import metrics_table, prepare, run, write_results

    prepared = prepare(cfg)  # a bad MJCF, checkpoint or option fails before any output
    out = output_dir(args.out, f"{cfg.controller.replace(':', '-').replace('/', '-')}-",
                     args.overwrite)
    t0 = time.perf_counter()
    result = run(prepared)
    t_sim = time.perf_counter() - t0
    print(f"{cfg.controller} at {cfg.arm.payload_kg:g} kg, {cfg.sim.duration_s:g} s simulated "
          f"in {t_sim:.2f} s ({cfg.sim.n_steps / t_sim:,.0f} physics steps/s)")
    print(metrics_table(result))
    files = write_results(result, out, video=not args.no_video, fps=args.fps,
                          width=args.width, height=args.height, live_plot=args.live_plot)
    if cfg.faults:
        print(f"faults: {', '.join(e.kind for e in cfg.faults)}")
    print(f"\nwrote {len(files)} files to {out}/: " + ", ".join(f.name for f in files))
    return 0


def cli() -> None:
    run_main(main, PROG)


if __name__ == "__main__":
    cli()
