"""One closed-loop experiment, end to end: build, run, measure, write the results folder.

Used by ``scripts/run_arm.py`` and the evaluation scripts; everything a test needs lives here.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from armsim.errors import UserError
from armsim.metrics import format_table, tracking_metrics
from armsim.params import ArmParams, MotorParams, ParamError, SensorParams, SimConfig
from armsim.reference_model import ReferenceModel
from armsim.references import CsvReference, RandomStepsReference, StepReference
from armsim.results import atomic_savefig, atomic_write_json, manifest
from armsim.sim import ArmSim, Trajectory
from controllers.base import Controller
from controllers.pid import PID
from controllers.voltage import OpenLoopVoltage

CONTROLLERS = ("pid", "voltage", "ann")


class UsageError(UserError):
    """A user mistake in an experiment's settings (one line: what is wrong, what is allowed)."""


@dataclass
class ExperimentConfig:
    """Everything that defines one run. ``from_file`` reads a JSON file of the same shape."""

    controller: str = "pid"
    arm: ArmParams = field(default_factory=ArmParams)
    motor: MotorParams = field(default_factory=MotorParams)
    sensor: SensorParams = field(default_factory=SensorParams)
    sim: SimConfig = field(default_factory=SimConfig)
    pid: dict = field(default_factory=lambda: {"kp": 25.0, "ki": 17.0, "kd": 11.0,
                                               "derivative_filter_s": 0.005})
    volts: float = 0.0
    checkpoint: str | None = None
    reference: dict = field(default_factory=lambda: {"kind": "step", "initial_rad": 0.0,
                                                     "final_rad": 0.5, "time_s": 0.5})
    payload_events: list = field(default_factory=list)
    reference_model: dict | None = None  # None: the ANN checkpoint's, or the default

    def to_dict(self) -> dict:
        return {"controller": self.controller, "arm": self.arm.to_dict(),
                "motor": self.motor.to_dict(), "sensor": self.sensor.to_dict(),
                "sim": self.sim.to_dict(), "pid": dict(self.pid), "volts": self.volts,
                "checkpoint": self.checkpoint, "reference": dict(self.reference),
                "payload_events": [list(e) for e in self.payload_events],
                "reference_model": self.reference_model}

    @classmethod
    def from_dict(cls, d: dict) -> ExperimentConfig:
        allowed = set(cls().to_dict())
        unknown = set(d) - allowed
        if unknown:
            raise UsageError(f"unknown config key(s) {', '.join(sorted(unknown))}; allowed: "
                             f"{', '.join(sorted(allowed))}")
        cfg = cls()
        kinds = {"arm": ArmParams, "motor": MotorParams, "sensor": SensorParams,
                 "sim": SimConfig}
        for key, value in d.items():
            if key in kinds:
                base = getattr(cfg, key).to_dict()
                if not isinstance(value, dict):
                    raise UsageError(f"config '{key}' must be an object of fields")
                setattr(cfg, key, kinds[key].from_dict({**base, **value}))
            elif key == "pid":
                setattr(cfg, key, {**cfg.pid, **value})
            else:
                setattr(cfg, key, value)
        return cfg

    @classmethod
    def from_file(cls, path: Path | str) -> ExperimentConfig:
        path = Path(path)
        try:
            d = json.loads(path.read_text())
        except FileNotFoundError:
            raise UsageError(f"{path}: config file not found") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise UsageError(f"{path}: not a readable JSON config: {exc}") from None
        if not isinstance(d, dict):
            raise UsageError(f"{path}: a config must be a JSON object")
        try:
            return cls.from_dict(d)
        except (ParamError, TypeError) as exc:
            raise UsageError(f"{path}: {exc}") from None


def make_reference(spec: dict):
    """A reference object from its description (``describe()`` output)."""
    spec = dict(spec)
    kind = spec.pop("kind", None)
    try:
        if kind == "step":
            return StepReference(**spec)
        if kind == "random_steps":
            return RandomStepsReference(**spec)
        if kind == "csv":
            return CsvReference(spec["path"])
    except TypeError as exc:
        raise UsageError(f"bad reference settings: {exc}") from None
    raise UsageError(f"unknown reference kind {kind!r}; allowed: step, random_steps, csv")


def make_controller(cfg: ExperimentConfig) -> Controller:
    dt, vmax = cfg.sim.control_dt_s, cfg.motor.supply_voltage_v
    if cfg.controller == "pid":
        try:
            return PID(dt, vmax, **cfg.pid)
        except TypeError as exc:
            raise UsageError(f"bad pid settings: {exc}") from None
    if cfg.controller == "voltage":
        return OpenLoopVoltage(dt, vmax, volts=cfg.volts)
    if cfg.controller == "ann":
        from controllers import ann

        loader = getattr(ann, "load_controller", None)
        if loader is None:
            raise UsageError("the ann controller is not available in this version")
        return loader(cfg.checkpoint, voltage_limit_v=vmax)
    raise UsageError(f"unknown controller {cfg.controller!r}; allowed: {', '.join(CONTROLLERS)}")


def reference_model_for(cfg: ExperimentConfig, controller: Controller) -> ReferenceModel:
    if cfg.reference_model is not None:
        return ReferenceModel(**cfg.reference_model)
    return getattr(controller, "reference_model", None) or ReferenceModel()


@dataclass
class Result:
    config: ExperimentConfig
    sim: ArmSim
    controller: Controller
    trajectory: Trajectory
    model_output_rad: np.ndarray
    metrics: dict


def run_experiment(cfg: ExperimentConfig) -> Result:
    """Build the simulation and the controller, run, and measure."""
    sim = ArmSim(cfg.arm, cfg.motor, cfg.sensor, cfg.sim)
    controller = make_controller(cfg)
    reference = make_reference(cfg.reference)
    traj = sim.run(controller, reference, cfg.payload_events)
    rm = reference_model_for(cfg, controller)
    y_model = rm.simulate(traj.reference_rad, cfg.sim.physics_dt_s, y0=float(traj.angle_rad[0]))
    metrics = tracking_metrics(traj.time_s, traj.reference_rad, traj.angle_rad, traj.voltage_v,
                               traj.current_a, y_model)
    return Result(cfg, sim, controller, traj, y_model, metrics)


def derived_values(sim: ArmSim) -> dict:
    m, a = sim.motor_params, sim.arm
    return {
        "total_inertia_about_joint_kg_m2": sim.total_inertia_kg_m2,
        "reflected_rotor_inertia_kg_m2": m.reflected_inertia_kg_m2,
        "gravity_moment_at_payload_nm": a.gravity_moment_nm(),
        "electrical_time_constant_s": m.electrical_time_constant_s,
        "no_load_speed_rad_s": m.no_load_speed_rad_s,
        "stall_current_a": m.stall_current_a,
        "max_joint_torque_nm": m.joint_torque_per_amp_nm_per_a * m.current_limit_a,
    }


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
    fig.suptitle(title or f"{result.controller.name} at {result.config.arm.payload_kg} kg")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)


def write_results(result: Result, out: Path, video: bool = True, fps: float = 30.0,
                  width: int = 640, height: int = 480) -> list[Path]:
    """Write trajectory.csv, metrics.json, response.png, arm.mp4 and manifest.json to out."""
    out = Path(out)
    files = [out / "trajectory.csv", out / "metrics.json", out / "response.png"]
    result.trajectory.to_csv(files[0])
    atomic_write_json(files[1], {k: (None if isinstance(v, float) and math.isnan(v) else v)
                                 for k, v in result.metrics.items()})
    plot_response(result, files[2])
    if video:
        from armsim.render import render_video

        files.append(out / "arm.mp4")
        render_video(result.sim, result.trajectory, files[-1], fps, width, height)
    files.append(out / "manifest.json")
    atomic_write_json(files[-1], manifest(
        result.config.to_dict(), controller=result.controller.describe(),
        reference_model=reference_model_for(result.config, result.controller).to_dict(),
        derived=derived_values(result.sim),
        video={"enabled": video, "fps": fps, "width": width, "height": height}))
    return files


def metrics_table(result: Result) -> str:
    return format_table({result.controller.name: result.metrics})
