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
from armsim.faults import Faults
from armsim.metrics import format_table, tracking_metrics
from armsim.params import ArmParams, MotorParams, SensorParams, SimConfig
from armsim.reference_model import ReferenceModel
from armsim.references import CsvReference, RandomStepsReference, StepReference
from armsim.results import atomic_savefig, atomic_write_json, manifest
from armsim.sim import DEFAULT_XML, ArmSim, Trajectory, load_spec
from controllers.base import Controller
from controllers.pid import PID
from controllers.voltage import OpenLoopVoltage

CONTROLLERS = ("pid", "voltage", "ann")
PID_KEYS = ("kp", "ki", "kd", "derivative_filter_s")
REFERENCE_FIELDS = {"step": ("initial_rad", "final_rad", "time_s"),
                    "random_steps": ("seed", "low_rad", "high_rad", "min_hold_s", "max_hold_s",
                                     "initial_rad"),
                    "csv": ("path",)}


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
    model_xml: str | None = None  # MJCF scene; None: arm_models/scene.xml
    faults: Faults = field(default_factory=Faults)

    def to_dict(self) -> dict:
        return {"controller": self.controller, "arm": self.arm.to_dict(),
                "motor": self.motor.to_dict(), "sensor": self.sensor.to_dict(),
                "sim": self.sim.to_dict(), "pid": dict(self.pid), "volts": self.volts,
                "checkpoint": self.checkpoint, "reference": dict(self.reference),
                "payload_events": [list(e) for e in self.payload_events],
                "reference_model": self.reference_model, "model_xml": self.model_xml,
                "faults": self.faults.to_list()}

    @classmethod
    def from_dict(cls, d: dict) -> ExperimentConfig:
        """A config from a dict of the ``to_dict`` shape (any subset of keys).

        Raises:
            UsageError / ParamError: an unknown key, a value of the wrong type or out of range
                (the message names the key and what is allowed).
        """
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
                    raise UsageError(f"config '{key}' must be an object of fields, got "
                                     f"{value!r}")
                setattr(cfg, key, kinds[key].from_dict({**base, **value}))
            elif key == "pid":
                cfg.pid = {**cfg.pid, **_pid_settings(value)}
            elif key == "controller":
                if value not in CONTROLLERS:
                    raise UsageError(f"config 'controller' must be one of "
                                     f"{', '.join(CONTROLLERS)}, got {value!r}")
                cfg.controller = value
            elif key == "volts":
                _number("volts", value, -1000.0, 1000.0)
                cfg.volts = float(value)
            elif key in ("checkpoint", "model_xml"):
                if value is not None and not (isinstance(value, str) and value):
                    raise UsageError(f"config '{key}' must be a file path (a string) or null, "
                                     f"got {value!r}")
                setattr(cfg, key, value)
            elif key == "reference":
                cfg.reference = _reference_spec(value)
            elif key == "payload_events":
                cfg.payload_events = _payload_events(value)
            elif key == "reference_model":
                if value is not None:
                    if not isinstance(value, dict):
                        raise UsageError(f"config 'reference_model' must be an object or null, "
                                         f"got {value!r}")
                    try:
                        ReferenceModel(**value)
                    except TypeError:
                        raise UsageError(f"config 'reference_model' takes natural_frequency_"
                                         f"rad_s and damping_ratio, got {value!r}") from None
                cfg.reference_model = value
            elif key == "faults":
                cfg.faults = Faults.from_list(value)
        return cfg  # times against the duration: check_experiment (flags may change it)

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
        except (UserError, TypeError) as exc:
            raise UsageError(f"{path}: {exc}") from None


def _number(name: str, value, low: float, high: float) -> None:
    ok = isinstance(value, int | float) and not isinstance(value, bool) \
        and math.isfinite(value) and low <= value <= high
    if not ok:
        raise UsageError(f"config '{name}' must be a number in [{low:g}, {high:g}], got "
                         f"{value!r}")


def _pid_settings(value) -> dict:
    if not isinstance(value, dict):
        raise UsageError(f"config 'pid' must be an object with any of {', '.join(PID_KEYS)}, "
                         f"got {value!r}")
    unknown = sorted(set(value) - set(PID_KEYS))
    if unknown:
        raise UsageError(f"unknown pid key(s) {', '.join(unknown)}; allowed: "
                         f"{', '.join(PID_KEYS)}")
    for k, v in value.items():
        _number(f"pid.{k}", v, 0.0, 1e4 if k != "derivative_filter_s" else 10.0)
    return dict(value)


def _reference_spec(value) -> dict:
    """Check a reference description (the csv file itself is read by ``make_reference``)."""
    if not isinstance(value, dict):
        raise UsageError(f"config 'reference' must be an object with a 'kind', got {value!r}")
    kind = value.get("kind")
    if kind not in REFERENCE_FIELDS:
        raise UsageError(f"unknown reference kind {kind!r}; allowed: "
                         f"{', '.join(REFERENCE_FIELDS)}")
    unknown = sorted(set(value) - {"kind", *REFERENCE_FIELDS[kind]})
    if unknown:
        raise UsageError(f"unknown {kind} reference field(s) {', '.join(unknown)}; allowed: "
                         f"{', '.join(REFERENCE_FIELDS[kind])}")
    if kind == "csv":
        if not (isinstance(value.get("path"), str) and value["path"]):
            raise UsageError(f"a csv reference needs a 'path' (a string), got {value!r}")
    else:
        make_reference(value)  # checks every value
    return dict(value)


def _payload_events(value) -> list:
    form = "a list of [time_s, payload_kg] pairs"
    if not isinstance(value, list):
        raise UsageError(f"config 'payload_events' must be {form}, got {value!r}")
    events = []
    for e in value:
        if not (isinstance(e, list | tuple) and len(e) == 2):
            raise UsageError(f"config 'payload_events' must be {form}; bad entry {e!r}")
        _number("payload_events time_s", e[0], 0.0, 1e5)
        _number("payload_events payload_kg", e[1], 0.0, 100.0)
        events.append((float(e[0]), float(e[1])))
    return events


def make_reference(spec: dict):
    """A reference object from its description (``describe()`` output)."""
    spec = dict(spec)
    kind = spec.pop("kind", None)
    if kind in REFERENCE_FIELDS:
        unknown = sorted(set(spec) - set(REFERENCE_FIELDS[kind]) - {"rows"})
        if unknown:
            raise UsageError(f"unknown {kind} reference field(s) {', '.join(unknown)}; "
                             f"allowed: {', '.join(REFERENCE_FIELDS[kind])}")
    try:
        if kind == "step":
            return StepReference(**spec)
        if kind == "random_steps":
            return RandomStepsReference(**spec)
        if kind == "csv":
            return CsvReference(spec["path"])
    except (TypeError, KeyError) as exc:
        raise UsageError(f"bad {kind} reference settings: {exc}") from None
    raise UsageError(f"unknown reference kind {kind!r}; allowed: step, random_steps, csv")


def make_controller(cfg: ExperimentConfig) -> Controller:
    dt, vmax = cfg.sim.control_dt_s, cfg.motor.supply_voltage_v
    if cfg.controller == "pid":
        try:
            return PID(dt, vmax, **cfg.pid)
        except (TypeError, ValueError) as exc:
            raise UsageError(f"bad pid settings: {exc}") from None
    if cfg.controller == "voltage":
        try:
            return OpenLoopVoltage(dt, vmax, volts=cfg.volts)
        except ValueError as exc:
            raise UsageError(f"bad voltage settings: {exc}") from None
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


def model_path(cfg: ExperimentConfig) -> Path:
    return DEFAULT_XML if cfg.model_xml is None else Path(cfg.model_xml)


def check_experiment(cfg: ExperimentConfig) -> None:
    """Fail fast, before any output is written: the reference (a CSV is read), the controller
    (a checkpoint is loaded), the MJCF (parsed and its names checked), and that every payload
    event and fault lies inside the run.

    Raises:
        UserError: with a one-line message naming the file or setting and the problem.
    """
    make_reference(cfg.reference)
    make_controller(cfg)
    load_spec(model_path(cfg))
    cfg.faults.schedule(cfg.sim.n_steps, cfg.sim.physics_dt_s, cfg.sim.steps_per_control,
                        cfg.motor.supply_voltage_v)
    for t, _ in cfg.payload_events:
        if not 0 <= t < cfg.sim.duration_s:
            raise UsageError(f"payload change at {t:g} s is not inside the run "
                             f"[0, {cfg.sim.duration_s:g}) s")


def run_experiment(cfg: ExperimentConfig) -> Result:
    """Build the simulation and the controller, run, and measure."""
    sim = ArmSim(cfg.arm, cfg.motor, cfg.sensor, cfg.sim, xml_path=model_path(cfg))
    controller = make_controller(cfg)
    reference = make_reference(cfg.reference)
    traj = sim.run(controller, reference, cfg.payload_events, faults=cfg.faults)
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
        render_video(result.sim, result.trajectory, files[-1], fps, width, height,
                     label=result.controller.name.upper(), live_plot=live_plot)
    files.append(out / "manifest.json")
    atomic_write_json(files[-1], manifest(
        result.config.to_dict(), controller=result.controller.describe(),
        reference_model=reference_model_for(result.config, result.controller).to_dict(),
        derived=derived_values(result.sim),
        video={"enabled": video, "fps": fps, "width": width, "height": height,
               "live_plot": live_plot}))
    return files


def metrics_table(result: Result) -> str:
    return format_table({result.controller.name: result.metrics})


def base_config(config_path: Path | None = None, checkpoint: Path | None = None
                ) -> ExperimentConfig:
    """The starting configuration of a comparison script: the file's, or the defaults, with
    the ANN checkpoint set when given."""
    cfg = ExperimentConfig.from_file(config_path) if config_path else ExperimentConfig()
    if checkpoint:
        cfg.checkpoint = str(checkpoint)
    return cfg
