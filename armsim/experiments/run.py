"""One closed-loop experiment, end to end: build, run, measure, write the results folder.

:func:`prepare` builds everything a run needs from its config (the plant, which parses the
MJCF; the controller, which reads its checkpoint; the reference, which reads its CSV) and so
fails on any bad input before a results folder exists; :func:`run` runs what was prepared.
Used by ``run_arm.py`` and the evaluations; everything a test needs lives here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from armsim.experiments import registry
from armsim.experiments.config import ExperimentConfig
from armsim.experiments.results import manifest
from armsim.io import atomic_savefig, atomic_write_json
from armsim.metrics import format_table, tracking_metrics
from armsim.model import DEFAULT_XML
from armsim.plant import Plant
from armsim.reference_model import ReferenceModel
from armsim.trajectory import Trajectory


def model_path(cfg: ExperimentConfig) -> Path:
    return DEFAULT_XML if cfg.model_xml is None else Path(cfg.model_xml)


def make_controller(cfg: ExperimentConfig, n_arms: int = 1):
    """The config's controller for N arms (``registry.make_controller``)."""
    return registry.make_controller(cfg.controller, cfg.sim.control_dt_s,
                                    cfg.motor.supply_voltage_v, n_arms, cfg.options)


def reference_model_for(cfg: ExperimentConfig, controller) -> ReferenceModel:
    """The config's reference model, else the controller's own, else the default."""
    if cfg.reference_model is not None:
        return cfg.reference_model
    return getattr(controller, "reference_model", None) or ReferenceModel()


@dataclass
class Prepared:
    """A checked experiment, ready to run."""

    config: ExperimentConfig
    plant: Plant
    controller: object


@dataclass
class Result:
    config: ExperimentConfig
    plant: Plant
    controller: object
    trajectory: Trajectory
    model_output_rad: np.ndarray
    metrics: dict


def prepare(cfg: ExperimentConfig) -> Prepared:
    """Build the plant and the controller (the MJCF parsed and the checkpoint read once).

    Raises:
        UserError: a bad MJCF, checkpoint or controller option (one line naming it).
    """
    plant = Plant(cfg.arm, cfg.motor, cfg.sensor, cfg.sim, model_path(cfg))
    plant.check_memory()  # a run too long for this machine is refused now, not half-way
    return Prepared(cfg, plant, make_controller(cfg))


def check_video(prepared: Prepared, width: int, height: int, panels: int = 1) -> None:
    """The video (``panels`` side by side, each ``width // panels`` wide) fits the model's
    offscreen framebuffer: checked before a run rather than after its other files."""
    from armsim.model import check_offscreen

    check_offscreen(prepared.plant.model, max(16, width // panels), height,
                    model_path(prepared.config))


CSV_BYTES_PER_STEP = 100  # 8 columns of %.9g (about 50 bytes a row is typical)
PNG_BYTES = 150_000
VIDEO_BYTES_PER_PIXEL = 0.01  # per frame; H.264 of this scene needs about a third of it


def output_bytes(cfg: ExperimentConfig, video: bool, fps: float, width: int, height: int
                 ) -> int:
    """An upper estimate of the bytes :func:`write_results` writes for ``cfg``."""
    frames = cfg.sim.duration_s * fps if video else 0
    return int(cfg.sim.n_steps * CSV_BYTES_PER_STEP + PNG_BYTES
               + frames * width * height * VIDEO_BYTES_PER_PIXEL)


def measure(cfg: ExperimentConfig, controller, traj: Trajectory) -> tuple[np.ndarray, dict]:
    """The reference model's output on the run's reference, and every metric of one arm."""
    rm = reference_model_for(cfg, controller)
    y_model = rm.simulate(traj.reference_rad, cfg.sim.physics_dt_s, y0=float(traj.angle_rad[0]))
    metrics = tracking_metrics(traj.time_s, traj.reference_rad, traj.angle_rad, traj.voltage_v,
                               traj.current_a, y_model, current_limit_a=cfg.motor.current_limit_a)
    return y_model, metrics


def run(prepared: Prepared) -> Result:
    """Run a prepared experiment and measure it."""
    cfg, plant, controller = prepared.config, prepared.plant, prepared.controller
    traj = plant.run(controller, cfg.reference, faults=cfg.all_faults)
    y_model, metrics = measure(cfg, controller, traj)
    return Result(cfg, plant, controller, traj, y_model, metrics)


def run_experiment(cfg: ExperimentConfig) -> Result:
    """:func:`prepare` then :func:`run`."""
    return run(prepare(cfg))


def derived_values(plant: Plant) -> dict:
    m, a = plant.motors[0], plant.arms[0]
    return {
        "total_inertia_about_joint_kg_m2": plant.total_inertia_kg_m2,
        "reflected_rotor_inertia_kg_m2": m.reflected_inertia_kg_m2,
        "gravity_moment_at_payload_nm": a.gravity_moment_nm(),
        "electrical_time_constant_s": m.electrical_time_constant_s,
        "no_load_speed_rad_s": m.no_load_speed_rad_s,
        "stall_current_a": m.stall_current_a,
        "max_joint_torque_nm": m.joint_torque_per_amp_nm_per_a * m.current_limit_a,
    }


def controller_name(controller) -> str:
    return getattr(controller, "name", type(controller).__name__)


def describe(controller) -> dict:
    return controller.describe() if hasattr(controller, "describe") else \
        {"name": controller_name(controller)}


def plot_response(result: Result, path: Path, title: str = "") -> None:
    """Angle vs reference (and reference model) above voltage and current."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = result.trajectory
    fig, ax = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    ax[0].plot(tr.time_s, tr.reference_rad, "k--", lw=1, label="reference")
    ax[0].plot(tr.time_s, result.model_output_rad, color="tab:green", lw=1, alpha=0.8,
               label="reference model")
    ax[0].plot(tr.time_s, tr.angle_rad, color="tab:blue", lw=1.5, label="angle")
    ax[0].set_ylabel("angle (rad)")
    ax[0].legend(loc="best", fontsize=8)
    ax[1].plot(tr.time_s, tr.voltage_v, color="tab:orange")
    ax[1].set_ylabel("voltage (V)")
    ax[2].plot(tr.time_s, tr.current_a, color="tab:red")
    ax[2].set_ylabel("current (A)")
    ax[2].set_xlabel("time (s)")
    for a in ax:
        a.grid(alpha=0.3)
    payload = tr.payload_kg
    for k in np.nonzero(np.diff(payload))[0]:
        for a in ax:
            a.axvline(tr.time_s[k + 1], color="gray", lw=0.8, ls=":")
    fig.suptitle(title or f"{controller_name(result.controller)} at "
                          f"{result.config.arm.payload_kg} kg")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)


def write_results(result: Result, out: Path, video: bool = True, fps: float = 30.0,
                  width: int = 640, height: int = 480, live_plot: bool = False) -> list[Path]:
    """Write trajectory.csv, metrics.json, response.png, arm.mp4 and manifest.json to out;
    the video is labelled with the controller's name, ``live_plot`` adds the plot strip."""
    out = Path(out)
    files = [out / "trajectory.csv", out / "metrics.json", out / "response.png"]
    result.trajectory.to_csv(files[0])
    atomic_write_json(files[1], {k: (None if isinstance(v, float) and math.isnan(v) else v)
                                 for k, v in result.metrics.items()})
    plot_response(result, files[2])
    if video:
        from armsim.render import render_video

        files.append(out / "arm.mp4")
        render_video(result.plant, result.trajectory, files[-1], fps, width, height,
                     label=controller_name(result.controller).upper(), live_plot=live_plot)
    files.append(out / "manifest.json")
    atomic_write_json(files[-1], manifest(
        result.config.to_dict(), controller=describe(result.controller),
        reference_model=reference_model_for(result.config, result.controller).to_dict(),
        derived=derived_values(result.plant),
        video={"enabled": video, "fps": fps, "width": width, "height": height,
               "live_plot": live_plot}))
    return files


def metrics_table(result: Result) -> str:
    return format_table({controller_name(result.controller): result.metrics})


def base_config(config_path: Path | None = None, checkpoint: Path | None = None
                ) -> ExperimentConfig:
    """The starting configuration of a comparison script: the file's, or the defaults; the
    ANN checkpoint, when given, is kept for the ann controller (:func:`for_controller`)."""
    cfg = ExperimentConfig.from_file(config_path) if config_path else ExperimentConfig()
    return cfg


def for_controller(base: ExperimentConfig, name: str, checkpoint: Path | None = None,
                   **changes) -> ExperimentConfig:
    """``base`` with the controller ``name``: its options kept if it is the base's
    controller, else none (a checkpoint for a controller that reads its format,
    ``registry.reads_checkpoint``). ``name`` may also
    be a gains file (a path ``*.json`` or a shipped name such as ``pid-tuned``,
    ``armsim.experiments.gains``): its controller with its options."""
    from armsim.experiments import gains

    g = gains.lookup(name)
    if g is not None:
        name, options = g.controller, dict(g.options)
    else:
        options = dict(base.options) if name == base.controller else {}
    if checkpoint is not None and registry.reads_checkpoint(name, checkpoint):
        options["checkpoint"] = str(checkpoint)
    return base.with_(controller=name, options=options, **changes)
