"""Stability margins of a controller on the plant: the sampled loop linearised at an operating
point, gain, phase and delay margins, Ms, bandwidth (margins.json, margins.md, margins.png).

    python scripts/analyze.py --controller pid2dof-ff-tuned
    python scripts/analyze.py --controller ctff-adaptive-robust --config flex.json --angle 0.5

The plant (rigid, or the flexible joint of the config's arm) and the sensor's delay (exact, at
the control period) come from --config; the controller's feedback law is linearised as it
runs (armsim/experiments/margins.py says how for each law). Laws without a linear form
(ann-mrc, rl, voltage, plug-ins) are refused with exit status 2.
"""

from __future__ import annotations

import argparse
import math

from armsim.experiments.cli import add_output_args, controller_choice, number, path_arg, payload_kg


def arguments(p: argparse.ArgumentParser) -> None:
    from armsim.experiments.margins import LAWS

    p.add_argument("--controller", type=controller_choice, metavar="NAME",
                   help=f"a controller whose law has a linear form ({', '.join(LAWS)}) or a "
                        f"gains file of one (e.g. pid2dof-ff-tuned); default: the config's")
    p.add_argument("--config", type=path_arg,
                   help="JSON experiment config: arm (a flexible joint with "
                        "joint_stiffness_nm_per_rad), motor, sensor (delay_s), sim "
                        "(control_dt_s), controller and options (see `armsim run --help`)")
    p.add_argument("--angle", type=number(-math.pi / 2, math.pi / 2), default=0.0,
                   metavar="RAD", help="operating angle, rad; 0 hangs down (default 0)")
    p.add_argument("--payload", type=payload_kg, metavar="KG",
                   help="payload at the operating point, kg (default: the config's, 0.5)")
    p.add_argument("--delay", type=number(0, 1), metavar="S",
                   help="measurement delay, s (default: the config's sensor delay_s, 0)")
    p.add_argument("--control-dt", type=number(1e-5, 1.0), metavar="S",
                   help="control period, s (default: the config's control_dt_s, 0.001)")
    add_output_args(p, video=False)


def main(args) -> int:
    import dataclasses

    from armsim.errors import UserError
    from armsim.experiments.experiment import for_controller, load_config
    from armsim.experiments.margins import LAWS, NotLinearisable, analyse, markdown, plot
    from armsim.io import atomic_write_json, atomic_write_text
    from armsim.results import ResultsFolder, manifest
    from controllers import registry

    cfg = load_config(args.config)
    choice = args.controller or cfg.controller
    c = registry.choice(choice)
    if c.controller not in LAWS:
        raise NotLinearisable(f"--controller {choice}: {c.controller} has no linear form for "
                              f"analyze; supported: {', '.join(LAWS)} and their gains files")
    cfg = for_controller(cfg, choice)
    try:
        if args.payload is not None:
            cfg = cfg.with_(arm=dataclasses.replace(cfg.arm, payload_kg=args.payload))
        if args.delay is not None:
            cfg = cfg.with_(sensor=dataclasses.replace(cfg.sensor, delay_s=args.delay))
        if args.control_dt is not None:
            cfg = cfg.with_(sim=dataclasses.replace(cfg.sim, control_dt_s=args.control_dt,
                                                    physics_dt_s=min(cfg.sim.physics_dt_s,
                                                                     args.control_dt)))
    except UserError as exc:
        raise UserError(f"--payload/--delay/--control-dt: {exc}") from None
    try:
        controller = registry.make_controller(c.controller, cfg.sim.control_dt_s,
                                              cfg.motor.supply_voltage_v, 1, cfg.options)
    except ValueError as exc:
        raise UserError(f"--controller {choice}: {exc}") from None
    a = analyse(controller, c.controller, cfg.arm, cfg.motor, cfg.sensor,
                cfg.sim.control_dt_s, args.angle)
    label = c.label
    with ResultsFolder(args.out, f"analyze-{label.replace(':', '-').replace('/', '-')}-",
                       args.overwrite) as folder:
        out = folder.path
        text = markdown(a, label)
        atomic_write_text(out / "margins.md", text)
        atomic_write_json(out / "margins.json", {
            "controller": label, "law": a.law, "plant": a.plant, "angle_rad": a.angle_rad,
            "payload_kg": a.payload_kg, "control_dt_s": a.dt_s, "delay_s": a.delay_s,
            **a.margins.to_dict()})
        plot(a, out / "margins.png", label)
        atomic_write_json(out / "manifest.json", manifest(
            cfg.to_dict(), label=label, command="analyze", angle_rad=args.angle))
    print(text)
    print(f"wrote margins.md, margins.json, margins.png, manifest.json to {folder.final}/")
    return 0
