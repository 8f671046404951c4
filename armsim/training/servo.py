"""Fit one plant to several records of a real servo, replayed in closed loop through the
rig's own control law, and score every record (training or validation) the same way.

**A servo record** (:class:`ServoRecord`, :func:`read_servo_record`): a CSV with the columns
``time_s``, ``angle_rad`` (the encoder's reading), ``goal_rad`` (the setpoint the rig was
given), ``voltage_v`` (the voltage the drive applied: PWM duty x supply), ``drive_enabled``
(1/0: torque on, or off and the servo coasting) and ``supply_v``. :func:`import_bam_log`
makes one from a log of the BAM project (Rhoban/bam, Apache-2.0).

**The rig's law** (:class:`RigLaw`): the servo's firmware position loop, a P law in volts,
V = clip(kp (goal - reading), -V_supply, V_supply), sampled every ``control_dt_s``; for a
Dynamixel, kp = supply x kp_firmware x (4096 / 2 pi) / (256 x 885) V/rad (the firmware's
gain, its counts per radian, its gain divisor and its PWM limit, from BAM's
``bam/dynamixel/actuator.py``). It is ``controllers.pid.PID`` with ki = kd = 0, compiled in
the plant's loop.

**The replay** (:func:`replay`): each record on a plant whose arms are the parameter sets
tried, from the record's first reading at rest, the goal interpolated to every physics step,
the drive on or off as recorded; the readings at the record's times.

**The fit** (:func:`fit_servo`): the free parameters (:data:`SERVO_PARAMETERS`) in log or
linear coordinates within bounds, searched by CMA-ES (the project's one population search,
``armsim.training.ann.cma_search``) on the RMS angle error over every training record, each
generation's population run as the arms of one plant per record. A gradient fit
(least_squares) stalls on these records: stick-slip makes the error a staircase in the
friction parameters. The fit reports each record's RMS error, the residual's ratio to the
encoder's quantisation noise (resolution / sqrt 12; well above it: the model's structure,
or a local minimum, said in one line) and every parameter at a bound.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from armsim.errors import DivergenceError, UserError, cut
from armsim.io import atomic_writer, input_file
from armsim.params import ArmParams, MotorParams, ParamError, SensorParams, SimConfig
from armsim.plant import Plant
from controllers.pid import PID

COLUMNS = ("time_s", "angle_rad", "goal_rad", "voltage_v", "drive_enabled", "supply_v")
MAX_RECORD_BYTES = 50_000_000
DYNAMIXEL_COUNTS = 4096
XL330_KP_DIVISOR, XL330_PWM_LIMIT = 256, 885  # BAM, bam/dynamixel/actuator.py


class ServoRecordError(UserError):
    """A servo record that cannot be read or replayed (one line naming the file)."""


@dataclass(frozen=True, eq=False)
class ServoRecord:
    """A servo's log: readings, setpoints, the applied voltage and the drive's state at
    ``time_s`` (s, from 0), and the rig's P gain ``kp_v_per_rad`` (V/rad)."""

    time_s: np.ndarray
    angle_rad: np.ndarray
    goal_rad: np.ndarray
    voltage_v: np.ndarray
    drive_enabled: np.ndarray
    supply_v: np.ndarray
    kp_v_per_rad: float
    source: str = ""
    label: str = ""

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1])

    def to_csv(self, path: Path | str) -> None:
        """Write the record (atomically); its gain goes in a ``# kp_v_per_rad=`` comment."""
        data = np.column_stack([getattr(self, c) for c in COLUMNS]).astype(float) + 0.0
        with atomic_writer(path, text=True) as fh:
            fh.write(f"# kp_v_per_rad={self.kp_v_per_rad!r} label={self.label}\n")
            fh.write(",".join(COLUMNS) + "\n")
            np.savetxt(fh, data, delimiter=",", fmt="%.10g")


def read_servo_record(path: Path | str) -> ServoRecord:
    """A servo record CSV (see the module docstring).

    Raises:
        ServoRecordError: unreadable, a missing column or gain, a non-number, times not
            increasing, fewer than 100 rows.
    """
    path = input_file(path, "servo record", ServoRecordError, MAX_RECORD_BYTES)
    shown = cut(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (UnicodeDecodeError, OSError) as exc:
        raise ServoRecordError(f"{shown}: not a readable UTF-8 CSV ({type(exc).__name__})"
                               ) from None
    meta = dict(kv.split("=", 1) for kv in lines[0].lstrip("# ").split() if "=" in kv) \
        if lines and lines[0].startswith("#") else {}
    body = [ln for ln in lines if ln and not ln.startswith("#")]
    if not body:
        raise ServoRecordError(f"{shown}: empty; expected a header {','.join(COLUMNS)}")
    rows = list(csv.reader(body))
    header = [h.strip() for h in rows[0]]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise ServoRecordError(f"{shown}: missing column(s) {', '.join(missing)}; a servo "
                               f"record has {', '.join(COLUMNS)}")
    try:
        kp = float(meta["kp_v_per_rad"])
    except (KeyError, ValueError):
        raise ServoRecordError(f"{shown}: the first line must give the rig's gain, "
                               f"'# kp_v_per_rad=<V/rad>'") from None
    try:
        data = np.array([[float(r[header.index(c)]) for c in COLUMNS] for r in rows[1:]])
    except (ValueError, IndexError):
        raise ServoRecordError(f"{shown}: a field is missing or not a number") from None
    if len(data) < 100 or not np.all(np.isfinite(data)) or not math.isfinite(kp) or kp <= 0:
        raise ServoRecordError(f"{shown}: needs at least 100 finite rows and kp_v_per_rad > 0")
    t = data[:, 0] - data[0, 0]
    if np.any(np.diff(t) <= 0):
        raise ServoRecordError(f"{shown}: times must strictly increase")
    cols = dict(zip(COLUMNS, data.T, strict=True))
    return ServoRecord(t, cols["angle_rad"], cols["goal_rad"], cols["voltage_v"],
                       cols["drive_enabled"] != 0, cols["supply_v"], kp, str(path),
                       meta.get("label", path.stem))


def dynamixel_kp_v_per_rad(kp_firmware: float, supply_v: float) -> float:
    """The XL330 firmware's P gain in V/rad (BAM's ``error_gain`` times kp and the supply)."""
    return supply_v * kp_firmware * (DYNAMIXEL_COUNTS / (2 * math.pi)) / (
        XL330_KP_DIVISOR * XL330_PWM_LIMIT)


def import_bam_log(path: Path | str) -> ServoRecord:
    """A BAM raw log (JSON: ``kp``, ``vin`` and ``entries`` of ``timestamp``, ``position``,
    ``goal_position``, ``load`` (Present PWM, uint16), ``input_volts``, ``torque_enable``).
    The applied voltage is int16(load) / 885 x input_volts (0 with the torque off).

    Raises:
        ServoRecordError: not such a log.
    """
    path = input_file(path, "BAM log", ServoRecordError, MAX_RECORD_BYTES)
    try:
        log = json.loads(path.read_text(encoding="utf-8"))
        entries = log["entries"]
        kp_fw, vin = float(log["kp"]), float(log["vin"])
        cols = {k: np.array([float(e[k]) for e in entries]) for k in
                ("timestamp", "position", "goal_position", "load", "input_volts",
                 "torque_enable")}
    except (ValueError, KeyError, TypeError, UnicodeDecodeError, RecursionError):
        raise ServoRecordError(f"{cut(path)}: not a BAM log (JSON with kp, vin and entries "
                               f"of timestamp, position, goal_position, load, input_volts, "
                               f"torque_enable)") from None
    load = cols["load"].astype(np.int64)
    duty = np.where(load > 32767, load - 65536, load) / XL330_PWM_LIMIT
    on = cols["torque_enable"] != 0
    t = cols["timestamp"] - cols["timestamp"][0]
    label = f"{log.get('trajectory', path.stem)}-kp{int(kp_fw)}"
    return ServoRecord(t, cols["position"], cols["goal_position"],
                       np.where(on, duty * cols["input_volts"], 0.0), on, cols["input_volts"],
                       dynamixel_kp_v_per_rad(kp_fw, vin), str(path), label)


# -- the plant of a servo, its law and the replay ----------------------------------------------
@dataclass(frozen=True)
class Servo:
    """A servo's twin: its motor, arm (the rig's pendulum), encoder and control period."""

    motor: MotorParams
    arm: ArmParams
    sensor: SensorParams
    control_dt_s: float = 1e-3
    physics_dt_s: float = 1e-3

    def to_config(self) -> dict:
        """The twin as an experiment config (``run_arm.py --config``)."""
        return {"motor": self.motor.to_dict(), "arm": self.arm.to_dict(),
                "sensor": self.sensor.to_dict(),
                "sim": {"physics_dt_s": self.physics_dt_s, "control_dt_s": self.control_dt_s}}


_PLANTS: dict[tuple, Plant] = {}  # (config, N) -> a plant built once, reparameterised after
_MAX_PLANTS = 32


def _plant(cfg: SimConfig, arms, motors, sensors) -> Plant:
    """A plant of these arms: one built before for this config and number of arms, given
    the new parameters (``Plant.set_parameters``: bit-identical to a new one, without
    recompiling the model: two thirds of a fit's time), else a new one."""
    key = (cfg, len(arms))
    plant = _PLANTS.pop(key, None)
    if plant is not None:
        try:
            plant.set_parameters(arms, motors, sensors)
        except ParamError:
            plant = None
    if plant is None:
        plant = Plant(arms, motors, sensors, cfg, n_arms=len(arms))
    _PLANTS[key] = plant  # the most recent last
    while len(_PLANTS) > _MAX_PLANTS:
        _PLANTS.pop(next(iter(_PLANTS)))
    return plant


def replay(record: ServoRecord, servos: Sequence[Servo]) -> np.ndarray:
    """The record's goal through the rig's law on one plant with an arm per servo: the
    readings at the record's times, (n_samples, N).

    Raises:
        DivergenceError: a servo whose run blows up.
    """
    s0 = servos[0]
    h = s0.physics_dt_s
    n_steps = int(math.floor(record.duration_s / h)) + 2
    cfg = SimConfig(physics_dt_s=h, control_dt_s=s0.control_dt_s, duration_s=n_steps * h)
    n = len(servos)
    plant = _plant(cfg, [s.arm for s in servos], [s.motor for s in servos],
                   [s.sensor for s in servos])
    steps_t = np.arange(n_steps) * h
    goal = np.interp(steps_t, record.time_s, record.goal_rad)
    idx = np.clip(np.searchsorted(record.time_s, steps_t, side="right") - 1, 0, None)
    on = record.drive_enabled[idx]
    supply = float(np.mean(record.supply_v))
    law = PID(h if s0.control_dt_s is None else s0.control_dt_s, supply,
              kp=record.kp_v_per_rad, ki=0.0, kd=0.0, n_arms=n)
    angle0 = np.array([record.angle_rad[0] - s.sensor.offset_rad for s in servos])
    traj = plant.run(law, goal, drive_enabled=None if on.all() else on,
                     angle_rad=angle0 if n > 1 else float(angle0[0]))
    reading = traj.columns["angle_rad"] + np.array([s.sensor.offset_rad for s in servos])
    k = np.clip((record.time_s / h).astype(int), 0, n_steps - 2)
    w = (record.time_s - k * h)[:, None] / h
    return reading[k] * (1 - w) + reading[k + 1] * w


# -- the parameters ----------------------------------------------------------------------------
@dataclass(frozen=True)
class ServoParameter:
    """A fittable parameter of a servo: where it lives (``motor``, ``arm``, ``sensor``), its
    unit, bounds and coordinate (``log``: positive, ranging over factors; ``linear``)."""

    name: str
    where: str
    unit: str
    low: float
    high: float
    scaling: str = "log"


SERVO_PARAMETERS = {p.name: p for p in (
    ServoParameter("resistance_ohm", "motor", "Ohm", 0.5, 20.0),
    ServoParameter("torque_constant_nm_per_a", "motor", "N*m/A", 1e-4, 1e-2),
    ServoParameter("rotor_inertia_kg_m2", "motor", "kg*m^2", 1e-9, 1e-7),
    ServoParameter("gear_efficiency", "motor", "1", 0.3, 1.0),
    ServoParameter("current_limit_a", "motor", "A", 0.2, 5.0),
    ServoParameter("gear_static_loss", "motor", "1", 0.0, 2.0, "linear"),
    ServoParameter("coulomb_friction_nm", "arm", "N*m", 0.0, 0.3, "linear"),
    ServoParameter("static_friction_nm", "arm", "N*m", 0.0, 0.3, "linear"),
    ServoParameter("stribeck_speed_rad_s", "arm", "rad/s", 0.01, 5.0),
    ServoParameter("viscous_damping_nm_s_per_rad", "arm", "N*m*s/rad", 0.0, 0.1, "linear"),
    ServoParameter("stribeck_exponent", "arm", "1", 0.5, 5.0),
    ServoParameter("friction_asymmetry", "arm", "1", -0.9, 0.9, "linear"),
    ServoParameter("offset_rad", "sensor", "rad", -0.1, 0.1, "linear"),
)}
FRICTION_MODELS = {  # the free parameters of each friction model (besides the motor's)
    "coulomb": ("coulomb_friction_nm", "viscous_damping_nm_s_per_rad"),
    "stribeck": ("coulomb_friction_nm", "static_friction_nm", "stribeck_speed_rad_s",
                 "viscous_damping_nm_s_per_rad"),
    "load": ("coulomb_friction_nm", "viscous_damping_nm_s_per_rad", "gear_efficiency"),
    "stribeck-load": ("coulomb_friction_nm", "static_friction_nm", "stribeck_speed_rad_s",
                      "viscous_damping_nm_s_per_rad", "gear_efficiency", "gear_static_loss"),
    "full": ("coulomb_friction_nm", "static_friction_nm", "stribeck_speed_rad_s",
             "stribeck_exponent", "viscous_damping_nm_s_per_rad", "gear_efficiency",
             "gear_static_loss", "friction_asymmetry"),
}
MOTOR_FREE = ("resistance_ohm", "torque_constant_nm_per_a", "rotor_inertia_kg_m2",
              "current_limit_a", "offset_rad")


def with_values(servo: Servo, values: dict[str, float]) -> Servo:
    """The servo with ``values`` set (Kt sets Ke too: equal in SI)."""
    parts = {"motor": {}, "arm": {}, "sensor": {}}
    for k, v in values.items():
        parts[SERVO_PARAMETERS[k].where][k] = float(v)
    if "torque_constant_nm_per_a" in parts["motor"]:
        parts["motor"]["back_emf_constant_v_s_per_rad"] = parts["motor"][
            "torque_constant_nm_per_a"]
    return replace(servo, motor=replace(servo.motor, **parts["motor"]),
                   arm=replace(servo.arm, **parts["arm"]),
                   sensor=replace(servo.sensor, **parts["sensor"]))


def value_of(servo: Servo, name: str) -> float:
    return float(getattr(getattr(servo, SERVO_PARAMETERS[name].where), name))


class _Coords:
    """Coordinates in [0, 1] of each free parameter over its bounds (log or linear)."""

    def __init__(self, names: Sequence[str]) -> None:
        self.names = tuple(names)
        self.specs = [SERVO_PARAMETERS[n] for n in self.names]
        self.log = np.array([s.scaling == "log" for s in self.specs])
        self.lo = np.array([math.log(s.low) if s.scaling == "log" else s.low
                            for s in self.specs])
        self.hi = np.array([math.log(s.high) if s.scaling == "log" else s.high
                            for s in self.specs])

    def values(self, u: np.ndarray) -> np.ndarray:
        z = self.lo + np.clip(u, 0.0, 1.0) * (self.hi - self.lo)
        return np.where(self.log, np.exp(np.where(self.log, z, 0.0)), z)

    def coords(self, values: np.ndarray) -> np.ndarray:
        z = np.where(self.log, np.log(np.maximum(values, 1e-300)), values)
        return np.clip((z - self.lo) / (self.hi - self.lo), 0.0, 1.0)


# -- the fit -----------------------------------------------------------------------------------
NOISE_RATIO_LIMIT = 3.0  # a residual beyond this many times the noise floor: "not at it"


@dataclass
class ServoFit:
    """What :func:`fit_servo` found: the twin, each record's RMS error (rad), the residual's
    ratio to the encoder's noise floor, the parameters at a bound, and its verdict."""

    servo: Servo
    free: tuple[str, ...]
    fitted: dict[str, float]
    at_bound: list[str]
    rms_rad: dict[str, float]
    noise_rad: float
    noise_ratio: float
    verdict: str
    evaluations: int
    wall_s: float


def rms(x: np.ndarray, axis=0) -> np.ndarray:
    """Root mean square along ``axis``."""
    return np.sqrt(np.mean(np.square(x), axis=axis))


def score(records: Sequence[ServoRecord], servos: Sequence[Servo]) -> np.ndarray:
    """RMS angle error (rad) of each servo on each record, (len(records), len(servos));
    inf where a run diverges."""
    out = np.empty((len(records), len(servos)))
    for r, rec in enumerate(records):
        try:
            out[r] = rms(replay(rec, servos) - rec.angle_rad[:, None])
        except DivergenceError:
            out[r] = math.inf
    return out


@dataclass(frozen=True)
class SearchConfig:
    """The fit's CMA-ES (``armsim.training.ann.cma_search``): initial step in the unit box,
    population (the arms of one plant per record), generations and seed."""

    step: float = 0.25
    popsize: int = 24
    generations: int = 120
    seed: int = 0


def fit_servo(records: Sequence[ServoRecord], start: Servo, free: Sequence[str],
              search: SearchConfig = SearchConfig(),
              log: Callable[[str], None] | None = print) -> ServoFit:
    """Fit ``free`` to every record at once (see the module docstring): CMA-ES on the RMS
    angle error over all records, each generation's population as the arms of one plant per
    record, from ``start`` (which also holds every fixed parameter).

    Raises:
        UserError: an unknown parameter, or none.
    """
    from armsim.training.ann import cma_search

    t0 = time.perf_counter()
    unknown = [f for f in free if f not in SERVO_PARAMETERS]
    if unknown or not free:
        raise UserError(f"cannot fit {', '.join(unknown) or 'nothing'}; the servo's "
                        f"parameters: {', '.join(SERVO_PARAMETERS)}")
    free = tuple(free)
    bounds = {f: (SERVO_PARAMETERS[f].low, SERVO_PARAMETERS[f].high,
                  SERVO_PARAMETERS[f].scaling == "log") for f in free}
    n_samples = sum(len(r.time_s) for r in records)
    runs = [0]

    def objective(values: np.ndarray) -> np.ndarray:
        servos = [with_values(start, dict(zip(free, v, strict=True))) for v in values]
        runs[0] += len(servos)
        err = score(records, servos)
        counts = np.array([len(r.time_s) for r in records])[:, None]
        return np.sqrt(np.sum(err**2 * counts, axis=0) / n_samples)

    begin = {f: float(np.clip(value_of(start, f), bounds[f][0], bounds[f][1])) for f in free}
    fitted, _ = cma_search(objective, free, bounds, begin, search,
                           log=(lambda m: log(m.replace("tuning:", "fit:"))) if log
                           else (lambda _: None))
    twin = with_values(start, fitted)
    rms = score(records, [twin])[:, 0]
    noise = start.sensor.resolution_rad / math.sqrt(12) or 1e-4
    total = float(np.sqrt(np.sum(rms**2 * [len(r.time_s) for r in records]) / n_samples))
    ratio = total / noise
    at_bound = [f for f in free
                if min(abs(fitted[f] - bounds[f][0]), abs(bounds[f][1] - fitted[f]))
                < 1e-3 * (bounds[f][1] - bounds[f][0])]
    verdict = "at the noise floor" if ratio <= NOISE_RATIO_LIMIT else (
        f"not at the noise floor: the residual is {ratio:.3g}x the encoder's quantisation "
        f"noise ({noise * 1e3:.2g} mrad); the model's structure (or a local minimum) limits "
        f"the fit, so no standard errors are given")
    return ServoFit(twin, free, fitted, at_bound,
                    {r.label: float(v) for r, v in zip(records, rms, strict=True)}, noise,
                    ratio, verdict, runs[0], time.perf_counter() - t0)
