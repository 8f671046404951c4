"""Train a neural or RL controller and write its checkpoint (or policy).

    python scripts/train_ann.py --out controllers/ann/checkpoints/default.json
    python scripts/train_ann_adaptive.py --out controllers/ann_adaptive/checkpoints/default.json
    python scripts/train_ann_mrc.py --out controllers/ann_mrc/checkpoints/default.json
    python scripts/train_neural_fly.py --out controllers/neural_fly/checkpoints/default.json
    python scripts/train_rl.py --out controllers/rl/policies/default.json

``--out`` is a checkpoint ``NAME.json`` (its ``NAME.npz`` beside it) or a folder; the run's
reports (progress, losses, a check on held-out references) go to ``--run-dir`` (default: the
``--out`` folder, else a new folder under runs/), which appears complete or not at all. An
existing checkpoint or results folder is replaced only with ``--overwrite``. The same command
rewrites the same weights, bit for bit, on the same software. Ctrl-C writes no checkpoint.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

from armsim.errors import UserError
from armsim.experiments.cli import (
    EXECUTOR_FLAGS,
    add_executor_args,
    add_flag,
    command_line,
    executor_of,
    integer,
    number,
    path_arg,
)


def _output_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("output")
    g.add_argument("--out", type=path_arg, default=None,
                   help="checkpoint NAME.json or a folder (default: a new folder in runs/)")
    g.add_argument("--run-dir", type=path_arg, default=None,
                   help="folder for the run's reports (default: see above)")
    g.add_argument("--overwrite", action="store_true",
                   help="allow replacing an existing checkpoint or results folder")
    g.add_argument("--quiet", action="store_true", help="no progress on the terminal")
    from armsim.experiments.plants import add_plant_arg

    add_plant_arg(p)


def _plant(args):
    """The plant of ``--plant`` and its (arm, motor, sim): None each for re40 (the trainers'
    own defaults, 1 ms)."""
    from armsim.experiments.plants import plant

    spec = plant(args.plant)
    c = spec.config
    return spec, (None, None, None) if spec.source is None else (c.arm, c.motor, c.sim)


def _gate(spec) -> dict:
    """The selection gate on a twin: its board's payloads, and a wrong-way kick of up to two
    encoder counts (at least ``armsim.metrics.WRONG_WAY_MIN_RAD``: a count of a coarse encoder
    is more than that; re40: the gate's own)."""
    import math

    from armsim.metrics import WRONG_WAY_MIN_RAD

    if spec.source is None:
        return {}
    count_rad = 2 * math.pi / spec.config.sensor.counts_per_rev
    return {"gate_payloads_kg": spec.payloads_kg,
            "gate_kick_rad": max(WRONG_WAY_MIN_RAD, 2 * count_rad)}


def _payload_estimate(spec, fixed: dict) -> dict:
    """ann's payload estimate on a twin: inside the payloads it was trained on, starting
    halfway (re40: the law's own)."""
    if spec.source is None:
        return {}
    lo, hi = spec.payload_range_kg
    return {"fixed": {**fixed, "payload_min_kg": lo, "payload_max_kg": hi,
                      "initial_payload_kg": round((lo + hi) / 2, 6)}}


def _payload_range(spec) -> dict:
    """The randomised cases' payload range on a twin (re40: the distributions' own)."""
    return {} if spec.source is None else {"payload_kg": spec.payload_range_kg}


def _outputs(args, prefix: str, schema) -> tuple[Path | None, object]:
    """(the checkpoint's JSON outside the run folder, or None for one inside it, the run's
    ``ResultsFolder``); ``schema``: the checkpoint's format (``controllers.checkpoint``)."""
    from armsim.results import ResultsFolder
    from controllers.checkpoint import paths

    out = args.out
    if out is not None and out.suffix in (".json", ".npz"):
        existing = [p for p in paths(schema, out) if p.exists()]
        if existing and not args.overwrite:
            raise UserError(f"checkpoint {existing[0]} already exists; pass --overwrite to "
                            f"replace it, or choose another --out")
        if not out.parent.is_dir():
            raise UserError(f"--out {out}: the folder {out.parent} does not exist")
        return out.with_suffix(".json"), ResultsFolder(args.run_dir, prefix, args.overwrite)
    return None, ResultsFolder(args.run_dir or out, prefix, args.overwrite)


def _timed_log(t0: float, quiet: bool):
    """A progress logger stamping each line with the seconds since ``t0`` (printed unless
    ``quiet``), and the list it keeps the lines in."""
    lines: list[str] = []

    def log(message: str) -> None:
        line = f"[{time.perf_counter() - t0:7.1f} s] {message}"
        lines.append(line)
        if not quiet:
            print(line, flush=True)

    return log, lines


def _start(args, prefix: str, script: str, schema):
    """A neural training command's outputs (:func:`_outputs`), its command line, its start
    time and its timed logger with the lines it keeps."""
    checkpoint, folder = _outputs(args, prefix, schema)
    t0 = time.perf_counter()
    log, lines = _timed_log(t0, args.quiet)
    return checkpoint, folder, _command(script, args.script_argv), t0, log, lines


def _metadata(command: str, cfg, reports: dict) -> dict:
    """A neural checkpoint's metadata: its command, seed, training config, the training's
    reports and the software versions (not the platform)."""
    from armsim.io import versions

    sw = {k: v for k, v in versions().items() if k != "platform"}
    return {"command": command, "seed": cfg.seed, "training": cfg.to_dict(), **reports,
            "versions": sw}


def _command(script: str, argv: list[str]) -> str:
    """The command line that rewrites the checkpoint (where the reports go is not part of it)."""
    kept = [a for i, a in enumerate(argv)
            if not (a.split("=")[0] == "--run-dir" or (i and argv[i - 1] == "--run-dir"))]
    return command_line(script, kept, drop=("--overwrite", "--quiet", *EXECUTOR_FLAGS))


def held_out(entries: list[tuple[str, str, dict]]) -> str:
    """Controllers ``(label, name, options)`` on the scoreboard's nominal held-out cases (test
    seeds x payloads, 20 s; printed after training, never used by it): a markdown table of the
    mean metrics and the worst ReferenceModelMSE."""
    import numpy as np

    from armsim.config import ExperimentConfig
    from armsim.evaluate import evaluate
    from armsim.experiments.experiment import build_controller
    from armsim.experiments.scoreboard import VARIANT_BY_NAME, Suite, suite_cases
    from armsim.results import markdown_table

    base = ExperimentConfig()
    cases = suite_cases(Suite(variants=(VARIANT_BY_NAME["nominal"],), hold=None), base)
    plant, rows = cases.plant(), []
    for label, name, options in entries:
        ev = evaluate(build_controller(base.with_(controller=name, options=options), cases.n),
                      cases, plant)
        mean = {m: float(np.nanmean([r[m] for r in ev.rows])) for m in (
            "ReferenceModelMSE", "HoldOffset", "PeakCurrent", "VoltageTotalVariation")}
        rows.append({"controller": label, **mean, "ReferenceModelMSE worst": max(
            r["ReferenceModelMSE"] for r in ev.rows)})
    return markdown_table(rows)


# -- ann and ann-adaptive ---------------------------------------------------------------------
def _neural_arguments(p: argparse.ArgumentParser, cfg) -> None:
    """The flags both neural trainings share, from the declarations of their training config
    (``cfg``, its defaults) and of ``armsim.training.ann``."""
    from armsim.training import ann

    add_flag(p, "--seed", type(cfg))
    add_flag(p, "--ident-cases", ann.CASES, default=cfg.ident.n_cases,
             help="identification arms")
    add_flag(p, "--generations", type(cfg))
    add_flag(p, "--popsize", type(cfg))
    add_flag(p, "--case-duration", ann.CASE_DURATION, default=cfg.ident.duration_s,
             metavar="S")
    add_flag(p, "--tuning-cases", ann.CASES, default=cfg.tuning.n_cases,
             help="randomised tuning cases (another number draws other cases)")
    add_flag(p, "--gate-hold", type(cfg), "gate_hold_s", metavar="S")
    add_flag(p, "--gate-seeds", type(cfg), nargs="*", metavar="SEED")
    g = p.add_argument_group("a robust form")
    g.add_argument("--cases", choices=("randomized", "robust"), default="randomized",
                   help="robust: the scalars (ann) or rates (ann-adaptive) tuned on the robust "
                        "forms' cases (the training structures, ROBUST_CASES, with the "
                        "limit-cycle penalty; --tuning-cases and --case-duration do not change "
                        "them)")
    g.add_argument("--max-ms", type=number(1, 100, low_open=True), default=None, metavar="MS",
                   help="margin constraint: the largest sensitivity peak Ms of the law (at a "
                        "hold) on the linearised training structures (armsim.training.loop_laws)")
    p.add_argument("--gate-advisory", action="store_true",
                   help="keep the final mean when no candidate passes the gate (its verdict "
                        "in the reports; a twin's board shows its limit cycles)")
    p.add_argument("--no-check", action="store_true",
                   help="skip the held-out check after training")
    add_executor_args(p, "group of CMA-ES candidates (--shards)", shards=True)
    _output_arguments(p)


def _ann_bounds(ranges) -> dict:
    """ann's CMA-ES box with the ``--range`` entries applied."""
    from armsim.training.ann import BOUNDS

    bounds = dict(BOUNDS)
    for name, lo, hi in ranges or ():
        if name not in bounds:
            raise UserError(f"--range {name}: not a tuned scalar of ann; those: "
                            f"{', '.join(bounds)}")
        try:
            bounds[name] = (float(lo), float(hi), bounds[name][2])
        except ValueError:
            raise UserError(f"--range {name} {lo} {hi}: LO and HI must be numbers") from None
    return bounds


def _neural_config(args, cls, spec, **more):
    """The training config ``cls`` of the shared flags (:func:`_neural_arguments`) on the
    plant ``spec`` and ``more``; the gate seeds checked against the scoreboard's test seeds."""
    from armsim.training.cases import ROBUST_CASES, refuse_test_seeds

    refuse_test_seeds(args.gate_seeds, "--gate-seeds")
    d, dur, pr = cls(), args.case_duration, _payload_range(spec)
    tuning = (ROBUST_CASES if args.cases == "robust" else
              replace(d.tuning, n_cases=args.tuning_cases, duration_s=dur, **pr))
    return cls(seed=args.seed, ident=replace(d.ident, n_cases=args.ident_cases, duration_s=dur,
                                             **pr),
               generations=args.generations, popsize=args.popsize, tuning=tuning,
               gate_hold_s=args.gate_hold, gate_seeds=tuple(args.gate_seeds),
               cases=args.cases, max_ms=args.max_ms, **more)


def ann_arguments(p: argparse.ArgumentParser) -> None:
    from armsim.training.ann import AnnTrainConfig

    for flag, name in (("--hidden", "hidden"), ("--train-samples", "train_samples"),
                       ("--epochs", "epochs"), ("--lbfgs", "lbfgs_iterations")):
        add_flag(p, flag, AnnTrainConfig, name)
    _neural_arguments(p, AnnTrainConfig())
    g = p.add_argument_group("a robust form (ann)")
    g.add_argument("--base", type=path_arg, default=None,
                   help="an ann checkpoint whose network is kept (identification and fit "
                        "skipped; default: make one)")
    g.add_argument("--range", nargs=3, action="append", default=None,
                   metavar=("SCALAR", "LO", "HI"),
                   help="the CMA-ES box of one tuned scalar (its scale kept; repeatable)")


def ann_main(args) -> int:
    from armsim.io import atomic_write_json, atomic_write_text
    from armsim.reference_model import ReferenceModel
    from armsim.training import ann
    from controllers.ann.checkpoint import SCHEMA, save_checkpoint

    spec, (arm, motor, sim) = _plant(args)
    cfg = _neural_config(args, ann.AnnTrainConfig, spec, hidden=args.hidden,
                         train_samples=args.train_samples, epochs=args.epochs,
                         lbfgs_iterations=args.lbfgs,
                         base=None if args.base is None else str(args.base),
                         bounds=_ann_bounds(args.range),
                         **_payload_estimate(spec, ann.AnnTrainConfig().fixed))
    checkpoint, folder, command, t0, log, lines = _start(args, "ann-", "train_ann.py",
                                                         SCHEMA)

    with executor_of(args) as executor, folder:
        gates = {**_gate(spec), "gate_required": not args.gate_advisory}
        trained = ann.train(cfg, arm, motor, log=log, sim=sim, executor=executor,
                            shards=args.shards, **gates)
        reports = {k: v for k, v in trained.reports.items() if k != "timings_s"}
        path = save_checkpoint(checkpoint or folder.path / "controller.json", trained.arrays,
                               trained.scalars, 1e-3 if sim is None else sim.control_dt_s,
                               ReferenceModel(), _metadata(command, cfg, reports))
        log(f"wrote {path}; scalars " + ", ".join(f"{k}={v:.4g}"
                                                  for k, v in trained.scalars.items()))
        summary = {"checkpoint": str(path), "command": command,
                   "timings_s": {**trained.reports["timings_s"],
                                 "total_s": time.perf_counter() - t0}, **reports}
        if not args.no_check and spec.source is None:
            from controllers.registry import choice

            table = held_out([("ann", "ann", {"checkpoint": str(path)})] + [
                (g, choice(g).controller, choice(g).options)
                for g in ("pid2dof-ff-tuned", "pid2dof-ff-robust")])
            summary["held_out"] = table
            log("held-out check (scoreboard test seeds, nominal, 0-1.5 kg):\n" + table)
        atomic_write_text(folder.path / "progress.log", "\n".join(lines) + "\n")
        atomic_write_json(folder.path / "training.json", _manifest(cfg.to_dict(), summary))
    return 0


def _manifest(config: dict, summary: dict) -> dict:
    from armsim.results import manifest

    return manifest(config, **summary)


# -- ann-adaptive ----------------------------------------------------------------------------
def adaptive_arguments(p: argparse.ArgumentParser) -> None:
    from armsim.training.ann_adaptive import AnnAdaptiveTrainConfig

    p.add_argument("--base", type=path_arg, default=None,
                   help="ann's checkpoint whose network and scalars it adapts (default: the "
                        "shipped one)")
    _neural_arguments(p, AnnAdaptiveTrainConfig())


def adaptive_main(args) -> int:
    from armsim.io import atomic_write_json, atomic_write_text
    from armsim.reference_model import ReferenceModel
    from armsim.training import ann_adaptive
    from controllers.ann_adaptive.checkpoint import SCHEMA, save_checkpoint

    spec, plant = _plant(args)
    base = args.base
    if base is None and spec.source is not None:  # the plant's own ann
        step = spec.step("ann")
        base = spec.artifact(step)
        if not base.is_file():
            raise UserError(f"ann-adaptive on plant {spec.name} starts from its ann ({base}); "
                            f"make it first: `{spec.command(step)}`")
    cfg = _neural_config(args, ann_adaptive.AnnAdaptiveTrainConfig, spec,
                         base=None if base is None else str(base))
    checkpoint, folder, command, t0, log, lines = _start(
        args, "ann-adaptive-", "train_ann_adaptive.py", SCHEMA)

    with executor_of(args) as executor, folder:
        gates = {**_gate(spec), "gate_required": not args.gate_advisory}
        trained = ann_adaptive.train(cfg, log=log, plant=plant, executor=executor,
                                     shards=args.shards, **gates)
        reports = {k: v for k, v in trained.reports.items() if k != "timings_s"}
        dt = 1e-3 if plant[2] is None else plant[2].control_dt_s
        path = save_checkpoint(checkpoint or folder.path / "controller.json", trained.arrays,
                               trained.theta0, trained.scalars, trained.adaptive, dt,
                               ReferenceModel(), _metadata(command, cfg, reports))
        log(f"wrote {path}; adaptive scalars " + ", ".join(
            f"{k}={v:.4g}" for k, v in trained.adaptive.items()))
        summary = {"checkpoint": str(path), "command": command,
                   "timings_s": {**trained.reports["timings_s"],
                                 "total_s": time.perf_counter() - t0}, **reports}
        if not args.no_check and spec.source is None:
            from controllers.registry import choice

            table = held_out([("ann-adaptive", "ann-adaptive", {"checkpoint": str(path)}),
                              ("ann-adaptive, adapt off (ann)", "ann-adaptive",
                               {"checkpoint": str(path), "adapt": False})] + [
                (g, choice(g).controller, choice(g).options) for g in ("ctff-adaptive-tuned",)])
            summary["held_out"] = table
            log("held-out check (scoreboard test seeds, nominal, 0-1.5 kg):\n" + table)
        atomic_write_text(folder.path / "progress.log", "\n".join(lines) + "\n")
        atomic_write_json(folder.path / "training.json", _manifest(cfg.to_dict(), summary))
    return 0

# -- neural-fly ------------------------------------------------------------------------------
def neural_fly_arguments(p: argparse.ArgumentParser) -> None:
    from armsim.training.neural_fly import CONDITIONS, DEFAULT_GAINS, NeuralFlyTrainConfig

    add_flag(p, "--seed", NeuralFlyTrainConfig)
    add_flag(p, "--steps", NeuralFlyTrainConfig)
    add_flag(p, "--conditions", CONDITIONS, default=NeuralFlyTrainConfig().data.n_cases)
    p.add_argument("--gains", default=DEFAULT_GAINS,
                   help=f"the feedback's ctff-adaptive gains file, a shipped name or a path "
                        f"({DEFAULT_GAINS})")
    p.add_argument("--no-check", action="store_true",
                   help="skip the held-out check after training")
    _output_arguments(p)


def neural_fly_main(args) -> int:
    from armsim.io import atomic_write_json, atomic_write_text
    from armsim.training import neural_fly
    from controllers.neural_fly.checkpoint import SCHEMA, save_checkpoint

    spec, _ = _plant(args)
    if spec.source is not None:
        raise UserError(f"--plant {args.plant}: neural-fly trains for re40 only (the "
                        f"datasheet arm; docs/neural-fly.md)")
    d = neural_fly.NeuralFlyTrainConfig()
    cfg = neural_fly.NeuralFlyTrainConfig(seed=args.seed, steps=args.steps,
                                          data=replace(d.data, n_cases=args.conditions))
    plant = neural_fly.PlantDescription(gains=args.gains)
    checkpoint, folder, command, t0, log, lines = _start(
        args, "neural-fly-", "train_neural_fly.py", SCHEMA)
    with folder:
        trained = neural_fly.train(plant, cfg, log=log)
        reports = {k: v for k, v in trained.reports.items() if k != "timings_s"}
        path = save_checkpoint(checkpoint or folder.path / "controller.json", trained.features,
                               trained.a0, trained.law, trained.feedback, plant.arm,
                               plant.motor, 1e-3, {**_metadata(command, cfg, reports),
                                                   "feedback_gains": args.gains})
        log(f"wrote {path}; law " + ", ".join(f"{k}={v:.4g}" for k, v in trained.law.items()))
        summary = {"checkpoint": str(path), "command": command,
                   "timings_s": {**trained.reports["timings_s"],
                                 "total_s": time.perf_counter() - t0}, **reports}
        if not args.no_check:
            from controllers.registry import choice

            table = held_out([("neural-fly", "neural-fly", {"checkpoint": str(path)}),
                              ("neural-fly, adapt off", "neural-fly",
                               {"checkpoint": str(path), "adapt": False})] + [
                (args.gains, choice(g).controller, choice(g).options) for g in (
                    str(neural_fly.FEEDBACK_FILE) if args.gains == neural_fly.DEFAULT_GAINS
                    else args.gains,)])
            summary["held_out"] = table
            log("held-out check (scoreboard test seeds, nominal, 0-1.5 kg):\n" + table)
        atomic_write_text(folder.path / "progress.log", "\n".join(lines) + "\n")
        atomic_write_json(folder.path / "training.json", _manifest(cfg.to_dict(), summary))
    return 0


# -- ann-mrc -----------------------------------------------------------------------------------
def mrc_arguments(p: argparse.ArgumentParser) -> None:
    from armsim.training.ann_mrc.narx import PlantConfig
    from armsim.training.ann_mrc.train import AnnMrcTrainConfig as Config

    add_flag(p, "--hidden", Config)
    p.add_argument("--activation", choices=["sigmoid", "tanh"], default="sigmoid",
                   help="controller hidden activation (sigmoid, the study's equation 4)")
    add_flag(p, "--epochs", Config)
    for flag, name in (("--plant-epochs", "epochs"), ("--plant-rollout-epochs",
                                                      "rollout_epochs"),
                       ("--plant-hidden", "hidden")):
        add_flag(p, flag, PlantConfig, name)
    p.add_argument("--episodes", type=integer(2, 10_000), default=None,
                   help="identification episodes of 20 s, 2-10000 (40)")
    add_flag(p, "--sequences", Config, "n_sequences")
    add_flag(p, "--batch-size", Config)
    add_flag(p, "--payload-range", Config, "payload_range_kg", nargs=2, metavar=("LO", "HI"),
             default=None, help="payload range in kg (the plant's; re40: 0 1)")
    add_flag(p, "--seed", Config)
    p.add_argument("--threads", "--jobs", type=integer(1, 256), default=1, dest="threads",
                   help="torch threads, 1-256 (1 is fastest for these tiny networks)")
    _output_arguments(p)


def mrc_main(args) -> int:
    import torch

    from armsim.config import ExperimentConfig
    from armsim.experiments.experiment import for_controller, run_experiment
    from armsim.io import atomic_write_json, provenance
    from armsim.references import RandomStepsReference
    from armsim.results import stage
    from armsim.training.ann_mrc import train as trainer
    from controllers.ann_mrc.checkpoint import SCHEMA

    spec, (arm, motor, _) = _plant(args)
    lo, hi = args.payload_range or ((0.0, 1.0) if spec.source is None else
                                    spec.payload_range_kg)
    if not lo <= hi:
        raise UserError(f"--payload-range {lo:g} {hi:g}: LO must not exceed HI")
    exc = {"payload_range_kg": (lo, hi), "seed": args.seed}
    if args.episodes is not None:
        exc["n_episodes"] = args.episodes
    plant = {key: getattr(args, arg) for arg, key in (
        ("plant_epochs", "epochs"), ("plant_rollout_epochs", "rollout_epochs"),
        ("plant_hidden", "hidden")) if getattr(args, arg) is not None}
    kw = {k: getattr(args, a) for a, k in (("sequences", "n_sequences"),
                                           ("batch_size", "batch_size"))
          if getattr(args, a) is not None}
    try:
        if arm is not None:
            kw.update(arm=arm, motor=motor)
        cfg = trainer.AnnMrcTrainConfig(hidden=args.hidden, activation=args.activation,
                                  epochs=args.epochs, payload_range_kg=(lo, hi), seed=args.seed,
                                  excitation=trainer.ExcitationConfig(**exc),
                                  plant=replace(trainer.PlantConfig(), **plant), **kw)
    except ValueError as exc_:  # the configs' own checks (ValueError or ParamError)
        raise UserError(str(exc_)) from None
    torch.set_num_threads(args.threads)
    checkpoint, folder = _outputs(args, "ann-mrc-", SCHEMA)
    t0 = time.perf_counter()
    with folder:
        out = folder.path
        plant_model, plant_report, ds = trainer.identify_plant(
            cfg, out, not args.quiet, print, provenance=provenance())
        t_plant = time.perf_counter() - t0
        stage("identified")
        ctrl, report = trainer.train_controller(plant_model, cfg, progress=not args.quiet)
        print(f"controller: best validation loss {report['best_val_loss']:.3g} rad^2 (epoch "
              f"{report['best_epoch']}) ({time.perf_counter() - t0 - t_plant:.1f} s)")
        path = trainer.save_trained(checkpoint or out / "controller.json", cfg, ctrl,
                                    plant_model, plant_report, report, ds,
                                    provenance=provenance())
        base = (ExperimentConfig() if spec.source is None else spec.config).with_(
            arm={"payload_kg": 0.5 if spec.source is None else spec.config.arm.payload_kg},
            sim={"duration_s": 20.0}, reference=RandomStepsReference(seed=12345))
        check = {c: run_experiment(for_controller(base, c, path)).metrics["ReferenceModelMSE"]
                 for c in ("ann-mrc", "pid")}
        print(f"MuJoCo check ({base.arm.payload_kg:g} kg, RandomStepsReference(seed=12345), "
              f"20 s): "
              f"ReferenceModelMSE ann-mrc {check['ann-mrc']:.3g}, pid {check['pid']:.3g} rad^2")
        atomic_write_json(out / "losses.json", {"plant": plant_report, "controller": report})
        plot_losses(plant_report, report, out / "losses.png")
        atomic_write_json(out / "training.json", _manifest(cfg.to_dict(), {
            "checkpoint": str(path), "timing_s": {"data_and_plant": t_plant,
                                                  "total": time.perf_counter() - t0},
            "dataset_summary": ds, "plant_validation": plant_report["validation"],
            "controller_best_val_loss": report["best_val_loss"], "mujoco_check": check}))
    print(f"wrote {path} and reports in {folder.final} ({time.perf_counter() - t0:.0f} s)")
    return 0


def plot_losses(plant_report: dict, ctrl_report: dict, path: Path) -> None:
    """Loss curves of both networks, one PNG."""
    from armsim import plots

    plots.curves(path, {title: {k: (h["epoch"], h[f"{k}_loss"]) for k in ("train", "val")}
                        for title, h in (("plant model (one-step, then free-run loss)",
                                          plant_report["history"]),
                                         ("controller: MSE to the reference model (rad$^2$)",
                                          ctrl_report["history"]))}, "epoch")


# -- rl ---------------------------------------------------------------------------------------
# the environment flags of ``train rl``: (flag, ArmPositionConfig option, metavar)
ENV_FLAGS = (("--payload-range", "payload_kg", ("LO", "HI")), ("--duration", "duration_s", "S"),
             ("--control-dt", "control_dt_s", "S"), ("--noise-std", "noise_std_rad", "RAD"),
             ("--effort-weight", "effort_weight", None), ("--rate-weight", "rate_weight", None))


def rl_arguments(p: argparse.ArgumentParser) -> None:
    from armsim.envs.task import ArmPositionConfig
    from armsim.training.rl import TRAINING_ENV, RLTrainConfig

    for flag, name in (("--timesteps", "total_timesteps"), ("--envs", "n_envs"),
                       ("--seed", "seed"), ("--learning-rate", "learning_rate"),
                       ("--n-steps", "n_steps"), ("--batch-size", "batch_size"),
                       ("--epochs", "n_epochs")):
        add_flag(p, flag, RLTrainConfig, name)
    add_flag(p, "--hidden", RLTrainConfig, nargs="+")
    g = p.add_argument_group("environment (ArmPosition-v0 options)")
    for flag, name, metavar in ENV_FLAGS:
        add_flag(g, flag, ArmPositionConfig, name, metavar=metavar,
                 **({"nargs": 2, "default": None,
                     "help": "payload drawn per episode, kg (the plant's; re40: 0 1)"}
                    if name == "payload_kg" else {}),
                 **({"default": TRAINING_ENV[name], "help": "reward weight of (u - u_prev)^2, "
                     "against chatter; the env's own default is 0"}
                    if name in TRAINING_ENV else {}))
    g.add_argument("--structures", choices=("none", "training"), default="none",
                   help="training: arm i of the vector env on the robust cases' training "
                        "structure i (cycled: rigid, flexible joints at 7 and 32 Hz, 0.2 mrad "
                        "free play, 3 ms delay); none: every arm rigid")
    p.add_argument("--threads", type=integer(1, 256), default=1,
                   help="torch threads (1 is fastest for these small networks)")
    p.add_argument("--no-eval", action="store_true", help="skip the held-out evaluation")
    _output_arguments(p)


def rl_main(args) -> int:
    import importlib.util
    import shlex

    for module in ("gymnasium", "stable_baselines3"):
        if importlib.util.find_spec(module) is None:
            raise UserError(f"{module} is not installed; this needs the rl extra: "
                            f"python -m pip install -e \".[rl]\"")
    import torch

    from armsim.io import atomic_write_json, provenance
    from armsim.training.rl import RLTrainConfig, learn, rl_versions, structure_options
    from controllers.rl.policy import SCHEMA, save_policy

    spec, (arm, motor, _) = _plant(args)
    lo, hi = args.payload_range or ((0.0, 1.0) if spec.source is None else
                                    spec.payload_range_kg)
    if not lo <= hi:
        raise UserError(f"--payload-range {lo:g} {hi:g}: LO must not exceed HI")
    parts = {} if arm is None else {"arm": arm.to_dict(), "motor": motor.to_dict()}
    if args.structures == "training":
        parts["structures"] = structure_options(arm)
    cfg = RLTrainConfig(total_timesteps=args.timesteps, n_envs=args.envs, seed=args.seed,
                        learning_rate=args.learning_rate, n_steps=args.n_steps,
                        batch_size=args.batch_size, n_epochs=args.epochs,
                        hidden=tuple(args.hidden),
                        env={name: getattr(args, flag[2:].replace("-", "_"))
                             for flag, name, _ in ENV_FLAGS} | {"payload_kg": (lo, hi), **parts})
    torch.set_num_threads(args.threads)
    policy_json, folder = _outputs(args, "rl-", SCHEMA)
    command = shlex.join(["python", "scripts/train_rl.py", *args.script_argv])
    with folder:
        policy, steps, history, seconds = learn(cfg, not args.quiet, print)
        env = cfg.env_config
        path = save_policy(policy_json or folder.path / "policy.json", policy,
                           env.observation_spec, env.motor.supply_voltage_v, {
                               "algorithm": "PPO (stable-baselines3)", "total_timesteps": steps,
                               "training_s": round(seconds, 1), "command": command,
                               "training": cfg.to_dict(), "return_history": history,
                               "provenance": provenance(), "rl_packages": rl_versions()})
        print(f"wrote {path} (trained {seconds:.0f} s, {steps} steps)")
        summary = {"policy": str(path), "training_s": seconds, "total_timesteps": steps,
                   "return_history": history}
        if not args.no_eval and spec.source is None:
            table = held_out([("rl", "rl", {"policy": str(path)}), ("pid", "pid", {})])
            summary["held_out"] = table
            print(table)
        atomic_write_json(folder.path / "training.json", _manifest(cfg.to_dict(), summary))
    return 0


SUBCOMMANDS = {
    "ann": (ann_arguments, ann_main, "the neural-feedforward controller ann: identification, "
                                     "network, CMA-ES of its scalars, selection gate"),
    "ann-adaptive": (adaptive_arguments, adaptive_main, "the adaptive neural controller "
                     "ann-adaptive: ann's network, a prior for its adaptive last layer, CMA-ES "
                     "of the adaptation rates, ann's selection gate"),
    "ann-mrc": (mrc_arguments, mrc_main, "the study's model-reference ANN: NARX plant model, "
                                         "controller by BPTT through it"),
    "neural-fly": (neural_fly_arguments, neural_fly_main, "Neural-Fly: features meta-learned "
                   "across randomised and structural training plants (DAIML), the last layer "
                   "adapted online by the composite law"),
    "rl": (rl_arguments, rl_main, "a PPO policy on armsim/ArmPosition-v0 (the rl extra)"),
}
