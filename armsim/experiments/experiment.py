"""Experiments from a config: one closed-loop run end to end (build, run, measure, write), and
the comparisons the eval commands make (several controllers on the same references, a payload
grid, payload changes, plant faults). Every run is ``armsim.evaluate.evaluate`` on its cases.

:func:`prepare` builds everything a run needs (the plant, which parses the MJCF; the
controller, which reads its checkpoint; the reference, which reads its CSV), so a bad input
fails before any results folder exists.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from armsim import plots
from armsim.config import ConfigError, ExperimentConfig
from armsim.errors import UserError
from armsim.evaluate import cases_of, evaluate, reference_model_of
from armsim.faults import Faults
from armsim.io import atomic_write_json
from armsim.model import DEFAULT_XML
from armsim.plant import Plant
from armsim.references import RandomStepsReference, StepReference
from armsim.results import manifest
from armsim.trajectory import Trajectory
from controllers import registry

TABLE_METRICS = ("RiseTime", "SettlingTime", "SettledFraction", "Overshoot", "SteadyStateError",
                 "IAE", "ISE", "MSE", "ReferenceModelMSE", "HoldOffset", "WrongWayKick",
                 "WrongWayFraction", "PeakVoltage", "VoltageTotalVariation", "PeakCurrent",
                 "RMSCurrent", "TimeAtCurrentLimit", "LimitCycleFraction")
STEP_REFERENCE = StepReference(0.0, 0.5, 0.5)


def random_reference(seed: int = 2024) -> RandomStepsReference:
    """The eval commands' random steps: ``RandomStepsReference``'s own (levels in +-0.7 rad
    held 1-3 s), at a seed not used in training."""
    return RandomStepsReference(seed=seed)


def load_config(path: Path | None) -> ExperimentConfig:
    """The config of a ``--config`` file (the defaults for None), its controller and options
    checked; every error one ConfigError naming the file."""
    if path is None:
        return ExperimentConfig()
    cfg = ExperimentConfig.from_file(path)
    try:
        registry.check_options(cfg.controller, cfg.options)
    except UserError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return cfg


def model_path(cfg: ExperimentConfig) -> Path:
    return DEFAULT_XML if cfg.model_xml is None else Path(cfg.model_xml)


def build_controller(cfg: ExperimentConfig, n_arms: int = 1):
    """The config's controller for N arms (``controllers.registry.make_controller``)."""
    return registry.make_controller(cfg.controller, cfg.sim.control_dt_s,
                                    cfg.motor.supply_voltage_v, n_arms, cfg.options)


def for_controller(base: ExperimentConfig, choice: str, checkpoint: Path | None = None,
                   **changes) -> ExperimentConfig:
    """``base`` with the controller ``choice`` (a name, entry point or gains file,
    ``controllers.registry.choice``): its options kept if it is the base's controller, a gains
    file's options, and ``checkpoint`` for a controller that reads its format."""
    c = registry.choice(choice)
    options = dict(c.options) if c.gains else \
        dict(base.options) if c.controller == base.controller else {}
    if checkpoint is not None and registry.reads_checkpoint(c.controller, checkpoint):
        options["checkpoint"] = str(checkpoint)
    return base.with_(controller=c.controller, options=options, **changes)


def label_of(choice: str) -> str:
    """What tables call a controller choice (a gains file's name, else the text)."""
    return registry.choice(choice).label


@dataclass
class Prepared:
    """A checked experiment, ready to run."""

    config: ExperimentConfig
    plant: Plant
    controller: object
    label: str = ""


@dataclass
class Result:
    config: ExperimentConfig
    plant: Plant
    controller: object
    trajectory: Trajectory
    model_output_rad: np.ndarray
    metrics: dict
    label: str = ""


def prepare(cfg: ExperimentConfig, label: str = "") -> Prepared:
    """Build the plant and the controller (the MJCF parsed and the checkpoint read once).

    Raises:
        UserError: a bad MJCF, checkpoint or controller option (one line naming it).
    """
    plant = Plant(cfg.arm, cfg.motor, cfg.sensor, cfg.sim, model_path(cfg))
    plant.check_memory()  # a run too long for this machine is refused now, not half-way
    return Prepared(cfg, plant, build_controller(cfg), label or cfg.controller)


def run(prepared: Prepared) -> Result:
    """Run a prepared experiment and measure it (``evaluate`` on its one case)."""
    cfg = prepared.config
    case = cases_of([(cfg.arm, cfg.motor, cfg.sensor)], [cfg.reference], cfg.sim,
                    faults=cfg.all_faults, xml_path=model_path(cfg))
    ev = evaluate(prepared.controller, case, prepared.plant,
                  reference_model=cfg.reference_model)
    return Result(cfg, prepared.plant, prepared.controller, ev.trajectory, ev.y_model[:, 0],
                  ev.rows[0], prepared.label)


def run_experiment(cfg: ExperimentConfig, label: str = "") -> Result:
    """:func:`prepare` then :func:`run`."""
    return run(prepare(cfg, label))


def check_video(prepared: Prepared, width: int, height: int, panels: int = 1) -> None:
    """The video (``panels`` side by side) fits the model's offscreen framebuffer: checked
    before a run rather than after its other files."""
    from armsim.model import check_offscreen

    check_offscreen(prepared.plant.model, max(16, width // panels), height,
                    model_path(prepared.config))


def output_bytes(cfg: ExperimentConfig, video: bool, fps: float, width: int, height: int
                 ) -> int:
    """An upper estimate of the bytes :func:`write_results` writes for ``cfg``: 100 bytes a
    CSV row, 150 kB of plot, 0.01 bytes a pixel per frame of video."""
    frames = cfg.sim.duration_s * fps if video else 0
    return int(cfg.sim.n_steps * 100 + 150_000 + frames * width * height * 0.01)


def describe(controller) -> dict:
    return controller.describe() if hasattr(controller, "describe") else \
        {"name": getattr(controller, "name", type(controller).__name__)}


def derived_values(plant: Plant) -> dict:
    m, a = plant.motors[0], plant.arms[0]
    return {"total_inertia_about_joint_kg_m2": plant.total_inertia_kg_m2,
            "reflected_rotor_inertia_kg_m2": m.reflected_inertia_kg_m2,
            "gravity_moment_at_payload_nm": a.gravity_moment_nm(),
            "electrical_time_constant_s": m.electrical_time_constant_s,
            "no_load_speed_rad_s": m.no_load_speed_rad_s,
            "stall_current_a": m.stall_current_a,
            "max_joint_torque_nm": m.joint_torque_per_amp_nm_per_a * m.current_limit_a}


def payload_words(cfg: ExperimentConfig) -> str:
    """The payload over the run: ``0.5 kg``, or ``0.5 kg, 1.5 kg from 4 s`` after changes."""
    return ", ".join([f"{cfg.arm.payload_kg:g} kg"]
                     + [f"{kg:g} kg from {t:g} s" for t, kg in sorted(cfg.payload_events)])


def fault_windows(cfg: ExperimentConfig) -> list[tuple[float, float, str]]:
    """(start_s, end_s, kind) of each fault of the run (payload changes apart)."""
    return [(e.start_s, e.start_s + e.duration_s, e.kind.replace("_", " ")) for e in cfg.faults
            if hasattr(e, "duration_s")]


def write_results(result: Result, out: Path, video: bool = True, fps: float = 30.0,
                  width: int = 640, height: int = 480, live_plot: bool = False) -> list[Path]:
    """trajectory.csv, metrics.json, response.png, arm.mp4 and manifest.json into ``out``."""
    from armsim.results import stage

    out = Path(out)
    files = [out / "trajectory.csv", out / "metrics.json", out / "response.png"]
    result.trajectory.to_csv(files[0])
    atomic_write_json(files[1], {k: (None if isinstance(v, float) and math.isnan(v) else v)
                                 for k, v in result.metrics.items()})
    ref = result.config.reference.describe()
    what = {"step": lambda: f"a step {ref['initial_rad']:g} -> {ref['final_rad']:g} rad at "
                            f"{ref['time_s']:g} s",
            "random_steps": lambda: f"random steps (seed {ref['seed']})",
            "csv": lambda: f"the reference of {Path(ref['path']).name}"}.get(
        ref["kind"], lambda: ref["kind"])()
    plots.response(files[2], result.trajectory, result.model_output_rad,
                   f"{result.label or result.config.controller} at {payload_words(result.config)}"
                   f" on {what}: ReferenceModelMSE "
                   f"{result.metrics.get('ReferenceModelMSE', math.nan):.3g} rad^2",
                   faults=fault_windows(result.config))
    stage("written")
    if video:
        from armsim.render import render_video

        files.append(out / "arm.mp4")
        render_video(result.plant, result.trajectory, files[-1], fps, width, height,
                     label=(result.label or result.config.controller).upper(),
                     live_plot=live_plot)
    files.append(out / "manifest.json")
    atomic_write_json(files[-1], manifest(
        result.config.to_dict(), controller=describe(result.controller), label=result.label,
        reference_model=(result.config.reference_model
                         or reference_model_of(result.controller)).to_dict(),
        derived=derived_values(result.plant),
        video={"enabled": video, "fps": fps, "width": width, "height": height,
               "live_plot": live_plot}))
    return files


# -- comparisons ------------------------------------------------------------------------------
def metric_row(result: Result, **labels) -> dict:
    return {**labels, **{k: result.metrics.get(k, math.nan) for k in TABLE_METRICS}}


def side_by_side_video(results: dict[str, Result], path: Path, fps: float = 30.0,
                       width: int = 640, height: int = 480, live_plot: bool = False) -> int:
    """One MP4 of the controllers' arms side by side, each with its ghost reference and its
    name over its panel."""
    from armsim.render import ArmTrack, render_side_by_side_video

    panels = [(r.plant.model, ArmTrack.from_trajectory(r.trajectory, name.upper()))
              for name, r in results.items()]
    return render_side_by_side_video(panels, path, fps, width, height, live_plot=live_plot)


def payload_grid(base: ExperimentConfig, choices: list[str], payloads_kg: list[float],
                 checkpoint: Path | None = None, threads: int | None = None,
                 shard_arms: int | None = None) -> list[dict]:
    """Each controller (at its defaults) on the base's reference, faults and payload events at
    every payload; one batched plant per controller, in shards (of ``shard_arms``) run on
    ``threads`` threads (``armsim.shards``, the same numbers for any thread count)."""
    from armsim.shards import SHARD_ARMS, ShardedPlant

    rows = []
    for choice in choices:
        cfg = for_controller(base, choice, checkpoint)
        cases = cases_of([(replace(cfg.arm, payload_kg=float(kg)), cfg.motor, cfg.sensor)
                          for kg in payloads_kg], np.repeat(
            cases_of([(cfg.arm, cfg.motor, cfg.sensor)], [cfg.reference], cfg.sim).references,
            len(payloads_kg), axis=1), cfg.sim,
            [{"controller": label_of(choice), "payload_kg": float(kg)} for kg in payloads_kg],
            faults=cfg.all_faults, xml_path=model_path(cfg))
        plant = ShardedPlant(cases.arms, cases.motors, cases.sensors, cfg.sim, model_path(cfg),
                             threads=threads, shard_arms=shard_arms or SHARD_ARMS)
        ev = evaluate(lambda sl, cfg=cfg: build_controller(cfg, sl.stop - sl.start), cases,
                      plant, reference_model=cfg.reference_model
                      or reference_model_of(build_controller(cfg)))
        rows += [{k: r.get(k, math.nan) for k in ("controller", "payload_kg", *TABLE_METRICS)}
                 for r in ev.rows]
    return rows


def change_response(tr: Trajectory, events: list[tuple[float, float]],
                    band_fraction: float = 0.02, band_rad: float | None = None) -> list[dict]:
    """For each payload change in a one-arm trajectory: peak deviation from the reference
    after it, recovery time into the band for good (``band_rad``, else band_fraction of
    |reference|, at least 1 mrad; 0: it never left the band; NaN: not back before the next
    change) and steady-state error (mean |e| over the last 10 % of the interval)."""
    t, e = tr.time_s, tr.reference_rad - tr.angle_rad
    ends = [ev[0] for ev in events[1:]] + [t[-1] + (t[1] - t[0])]
    rows = []
    for (t0, kg), t1 in zip(events, ends, strict=True):
        sel = (t >= t0) & (t < t1)
        ts, es = t[sel], e[sel]
        band = band_rad if band_rad is not None else \
            max(1e-3, band_fraction * float(np.max(np.abs(tr.reference_rad[sel]))))
        outside = np.nonzero(np.abs(es) > band)[0]
        if outside.size == 0:
            recovery = 0.0
        elif outside[-1] == len(es) - 1:
            recovery = math.nan
        else:
            recovery = float(ts[outside[-1] + 1] - t0)
        tail = max(1, len(es) // 10)
        rows.append({"change_at_s": t0, "payload_to_kg": kg,
                     "peak_deviation_rad": float(np.max(np.abs(es))),
                     "recovery_time_s": recovery, "band_rad": band,
                     "steady_state_error_rad": float(np.mean(np.abs(es[-tail:])))})
    return rows


# -- faults -----------------------------------------------------------------------------------
BASELINE = "none"


def fault_scenarios(step_time_s: float = 1.0, duration_s: float = 10.0) -> dict[str, Faults]:
    """One scenario per fault, timed against the step (during the move) or the hold: the
    sensor faults and the sag start with the step, when they matter most (at rest the holding
    voltage is below 1 V; while moving the drive's 10 A limit holds the voltage near 3-8 V, so
    the sag goes to 2 V); the push and the payload change come in the hold, at 60 % of the
    run."""
    from armsim.faults import EncoderDropout, PayloadChange, SensorNoise, SupplySag, TorqueImpulse

    t0, t_hold = step_time_s, 0.6 * duration_s
    return {BASELINE: Faults(),
            "sensor_noise": Faults((SensorNoise(t0, min(3.0, duration_s - t0), 0.01),)),
            "encoder_dropout": Faults((EncoderDropout(t0 + 0.2, 0.2),)),
            "supply_sag": Faults((SupplySag(t0, 1.0, 2.0),)),
            "torque_impulse": Faults((TorqueImpulse(t_hold, 0.05, 5.0),)),
            "payload_change": Faults((PayloadChange(t_hold, 1.5),))}


def fault_response(result: Result, baseline: Result, start_s: float,
                   band_fraction: float = 0.02) -> dict:
    """A run against the same controller's fault-free run, from the fault's start: the peak
    |deviation| of the angle, the time until it is back in the band (``band_fraction`` of the
    target, at least 1 mrad) for good (NaN: never), the steady-state error (mean |r - y| over
    the last 10 %), and whether it rides through (recovered, and the steady-state error within
    the band of the fault-free run's). Measured against the controller's own fault-free run,
    so a controller with an offset of its own is judged on what the fault changed."""
    tr, base = result.trajectory, baseline.trajectory
    t, r, y = tr.time_s, tr.reference_rad, tr.angle_rad
    after = t >= start_s - 1e-9
    band = max(1e-3, band_fraction * float(np.max(np.abs(r[after]))))
    deviation = np.abs(y[after] - base.angle_rad[after])
    outside = np.nonzero(deviation > band)[0]
    ta = t[after]
    if outside.size == 0:
        recovery = 0.0
    elif outside[-1] == ta.size - 1:
        recovery = math.nan
    else:
        recovery = float(ta[outside[-1]] + (t[1] - t[0]) - start_s)
    tail = max(1, len(t) // 10)
    sse = float(np.mean(np.abs(r[-tail:] - y[-tail:])))
    sse_base = float(np.mean(np.abs(r[-tail:] - base.angle_rad[-tail:])))
    return {"peak_deviation_rad": float(np.max(deviation)), "recovery_time_s": recovery,
            "band_rad": band, "steady_state_error_rad": sse,
            "rides_through": bool(math.isfinite(recovery) and sse <= sse_base + band)}
