"""The identification commands' work (``scripts/identify.py``, ``scripts/excite.py``): the fit
of :mod:`armsim.training.identify` and the excitation of :mod:`armsim.training.excite`, with
their files written atomically (``armsim.io``) and an experiment config around them.

A fit's results folder holds ``fitted.json`` (the start config with the fitted arm and motor:
an :class:`~armsim.experiments.config.ExperimentConfig` that ``run_arm.py --config``,
``tune_pid.py --config`` and the eval commands accept), ``fit.md``, ``fit.png`` and
``manifest.json``.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from pathlib import Path

from armsim.config import ExperimentConfig
from armsim.io import atomic_write_json, atomic_write_text
from armsim.model import DEFAULT_XML
from armsim.results import manifest
from armsim.training import excite as _excite
from armsim.training import identify as _identify

FIT_FILES = ("fitted.json", "fit.md", "fit.png", "manifest.json")


def _sha256(path: Path | str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def identify(record: _identify.Record, out: Path, start: ExperimentConfig,
             free: tuple[str, ...], command: str, *, start_label: str = "datasheet",
             noise: dict[str, float] | None = None, seed: int = 0,
             log: Callable[[str], None] | None = print) -> tuple[_identify.FitResult,
                                                                 list[Path]]:
    """Fit ``record`` from the plant of ``start`` and write the results folder ``out``; a
    failed fit (``result.failed``) writes it too, its manifest's ``fit.failed`` true and its
    ``fit.verdict`` and ``fit.md`` saying why."""
    result = _identify.fit(record, start.arm, start.motor, free,
                           physics_dt_s=start.sim.physics_dt_s,
                           xml_path=start.model_xml or DEFAULT_XML, noise=noise, seed=seed,
                           sensor=start.sensor, log=log)
    files = [out / name for name in FIT_FILES]
    fitted = start.with_(arm=result.arm, motor=result.motor)
    atomic_write_json(files[0], fitted.to_dict())
    atomic_write_text(files[1], _identify.report(result, start_label))
    _identify.plot(result, files[2], start_label)

    def finite(v: float) -> float | None:
        return v if math.isfinite(v) else None  # JSON has no NaN: a missing error is null

    combos = [{**c, "stderr": finite(c["stderr"])} for c in result.combinations]
    summary = {
        "command": command,
        "record": {"path": record.source, "sha256": _sha256(record.source),
                   "samples": record.n_samples, "duration_s": record.duration_s,
                   "current": record.has_current},
        "fit": {"failed": result.failed, "verdict": result.verdict,
                "noise_floor": result.noise_floor, "noise_ratio": result.noise_ratio,
                "noise_limit": result.noise_limit, "at_bound": result.bounds,
                "warnings": result.warnings,
                "free": list(result.free), "seed": seed, "start": result.start,
                "fitted": result.fitted,
                "stderr": {k: finite(v) for k, v in result.stderr.items()},
                "not_separable": result.not_separable,
                "correlation": result.corr.tolist(), "combinations": combos,
                "noise": result.noise, "rms_residual_pct": result.rms_pct,
                "start_rms_residual_pct": result.start_rms_pct,
                "converged": result.converged, "rounds": result.rounds,
                "evaluations": result.evaluations, "plant_runs": result.plant_runs,
                "wall_s": result.wall_s, "message": result.message},
    }
    atomic_write_json(files[3], manifest(start.to_dict(), **summary))
    return result, files


def excite(exc: _excite.Excitation, out: Path, plant: ExperimentConfig, *, simulate: bool,
           current: bool, current_noise_a: float) -> tuple[list[Path], dict]:
    """Write the excitation plan ``out`` (columns ``time_s, target_rad, excitation_v``) and,
    with ``simulate``, the run of its law on the plant of ``plant``: ``STEM-simulated.csv``
    (a record, with or without ``current_a``) and ``STEM-simulated.json`` (that true plant as
    an experiment config, which ``run_arm.py --config`` runs). Returns the files and the
    run's summary (empty without ``simulate``)."""
    t, target, ms = _excite.plan(exc)
    _identify.write_csv(out, ("time_s", "target_rad", "excitation_v"), (t, target, ms))
    files, summary = [out], {}
    if simulate:
        stem = out.with_suffix("")
        record, summary = _excite.simulate_record(
            exc, plant.arm, plant.motor, plant.sensor, current=current,
            current_noise_a=current_noise_a, physics_dt_s=plant.sim.physics_dt_s)
        sim_csv, sim_json = Path(f"{stem}-simulated.csv"), Path(f"{stem}-simulated.json")
        record.to_csv(sim_csv)
        atomic_write_json(sim_json, plant.to_dict())
        files += [sim_csv, sim_json]
    return files, summary


# -- servo records: several at once, in closed loop ---------------------------------------------
XL330_CONFIG = DEFAULT_XML.parent / "xl330.json"


def servo_of(config: ExperimentConfig):
    """The servo twin of an experiment config (its motor, arm, sensor and time steps)."""
    from armsim.training.servo import Servo

    return Servo(config.motor, config.arm, config.sensor, config.sim.control_dt_s,
                 config.sim.physics_dt_s)


def servo_table(records, twins: dict, train: set) -> str:
    """One row per record: its role and each twin's RMS angle error (mrad); then the
    geometric means over the validation records and over all."""
    import math

    import numpy as np

    from armsim.training.servo import score

    names = list(twins)
    err = score(records, list(twins.values())) * 1e3
    lines = ["| record | role | " + " | ".join(f"{n} (mrad)" for n in names) + " |",
             "|---|---|" + "---|" * len(names)]
    for rec, row in zip(records, err, strict=True):
        role = "training" if rec.label in train else "validation"
        lines.append(f"| {rec.label} | {role} | " + " | ".join(f"{v:.1f}" for v in row) + " |")
    val = [i for i, r in enumerate(records) if r.label not in train]

    def gm(rows) -> str:
        return " | ".join(f"{math.exp(np.mean(np.log(err[rows, j]))):.1f}"
                          for j in range(len(names)))

    if val:
        lines.append(f"| geometric mean, validation ({len(val)}) | | {gm(val)} |")
    lines.append(f"| geometric mean, all ({len(records)}) | | {gm(list(range(len(records))))} |")
    return "\n".join(lines)


def plot_servo(records, twins: dict, path: Path) -> None:
    """``fit.png``: one panel per record, the record, its goal and each twin's replay."""
    import math

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from armsim.io import atomic_savefig
    from armsim.training.servo import replay

    cols = 2
    rows = math.ceil(len(records) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(12, 2.2 * rows + 0.5), squeeze=False)
    for ax, rec in zip(axes.flat, records, strict=False):
        ax.plot(rec.time_s, rec.goal_rad, color="0.75", lw=0.8, label="goal")
        ax.plot(rec.time_s, rec.angle_rad, "k", lw=1.2, label="record")
        for (name, twin), style in zip(twins.items(), ("C0", "C3--", "C2:"), strict=False):
            ax.plot(rec.time_s, replay(rec, [twin])[:, 0], style, lw=0.9, label=name)
        ax.set_title(rec.label, fontsize=9)
        ax.set_ylabel("angle (rad)", fontsize=8)
    for ax in list(axes.flat)[len(records):]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(0, 1.45), ncol=4)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=80)
    plt.close(fig)


def fit_servo_records(train_paths, validate_paths, config_path, friction: str,
                      generations: int, popsize: int, seed: int, command: str, out: Path,
                      compare: dict | None = None, log: Callable[[str], None] | None = print):
    """Fit a servo twin to ``train_paths`` (closed loop, ``armsim.training.servo``) from the
    config ``config_path`` (default :data:`XL330_CONFIG`), score it with every twin of
    ``compare`` (name -> config path) on training and validation records, and write the
    results folder ``out``. Returns (the table, the files)."""
    from armsim.training import servo as _servo

    start_cfg = ExperimentConfig.from_file(config_path or XL330_CONFIG)
    train = [_servo.read_servo_record(p) for p in train_paths]
    validate = [_servo.read_servo_record(p) for p in validate_paths]
    free = _servo.MOTOR_FREE + _servo.FRICTION_MODELS[friction]
    search = _servo.SearchConfig(popsize=popsize, generations=generations, seed=seed)
    result = _servo.fit_servo(train, servo_of(start_cfg), free, search, log=log)
    twins = {"fitted twin": result.servo, "start": servo_of(start_cfg)}
    for name, path in (compare or {}).items():
        twins[name] = servo_of(ExperimentConfig.from_file(path))
    records = train + validate
    table = servo_table(records, twins, {r.label for r in train})
    files = [out / name for name in FIT_FILES]
    fitted = start_cfg.with_(arm=result.servo.arm, motor=result.servo.motor,
                             sensor=result.servo.sensor)
    atomic_write_json(files[0], fitted.to_dict())
    params = ["| parameter | fitted | unit | start | at a bound |", "|---|---|---|---|---|"]
    bound = "yes: the bound limits it, the value is not a measurement"
    for k in result.free:
        p = _servo.SERVO_PARAMETERS[k]
        params.append(f"| {k} | {result.fitted[k]:.5g} | {p.unit} | "
                      f"{_servo.value_of(servo_of(start_cfg), k) + 0.0:.4g} | "
                      f"{bound if k in result.at_bound else 'no'} |")
    md = ["# Servo twin fitted to records in closed loop", "",
          f"Friction model: {friction}. Verdict: {result.verdict}.", "",
          "## Parameters", "", *params, "", "## RMS angle error per record", "", table, "",
          f"CMA-ES: {search.generations} generations of {search.popsize} (seed {seed}), "
          f"{result.evaluations} twins replayed, {result.wall_s:.1f} s.", ""]
    atomic_write_text(files[1], "\n".join(md))
    plot_servo(records, twins, files[2])
    summary = {"command": command,
               "records": [{"path": r.source, "sha256": _sha256(r.source), "label": r.label,
                            "role": "training" if any(r is x for x in train) else "validation"}
                           for r in records],
               "fit": {"friction": friction, "free": list(free), "fitted": result.fitted,
                       "at_bound": result.at_bound, "rms_rad": result.rms_rad,
                       "noise_ratio": result.noise_ratio, "verdict": result.verdict,
                       "evaluations": result.evaluations, "wall_s": result.wall_s,
                       "search": search.__dict__}}
    atomic_write_json(files[3], manifest(start_cfg.to_dict(), **summary))
    return table, files
