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
    """Fit ``record`` from the plant of ``start`` and write the results folder ``out``."""
    result = _identify.fit(record, start.arm, start.motor, free,
                           physics_dt_s=start.sim.physics_dt_s,
                           xml_path=start.model_xml or DEFAULT_XML, noise=noise, seed=seed,
                           log=log)
    files = [out / name for name in FIT_FILES]
    fitted = start.with_(arm=result.arm, motor=result.motor)
    atomic_write_json(files[0], fitted.to_dict())
    atomic_write_text(files[1], _identify.report(result, start_label))
    _identify.plot(result, files[2], start_label)
    summary = {
        "command": command,
        "record": {"path": record.source, "sha256": _sha256(record.source),
                   "samples": record.n_samples, "duration_s": record.duration_s,
                   "current": record.has_current},
        "fit": {"free": list(result.free), "seed": seed, "start": result.start,
                "fitted": result.fitted, "stderr": result.stderr,
                "not_separable": result.not_separable,
                "correlation": result.corr.tolist(), "combinations": result.combinations,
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
