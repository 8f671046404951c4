"""Fit the plant to a recorded run of a real motor: the record read and checked, its voltage
replayed through the project's own plant, the bench's physical parameters fitted by
``scipy.optimize.least_squares``, and what the record does and does not determine.

**The record** (:func:`read_record`): a CSV with a header naming ``time_s``, ``voltage_v``,
``angle_rad`` and, where the drive reports it, ``current_a`` (other columns are ignored); any
sample rate, even uneven; the voltage held from each sample to the next (zero-order hold);
times strictly increasing; at least :data:`MIN_SAMPLES` rows over :data:`MIN_DURATION_S`.
The record should start with the arm at rest: the twin starts at rest at the mean angle of
the samples before the voltage first changes (at most the first :data:`REST_WINDOW_S`).

**The replay** (:func:`simulate`): the record's voltage, averaged over each physics step (the
sample itself where samples and steps coincide), held by ``controllers.voltage.
OpenLoopVoltage`` (the project's open-loop law), through ``armsim.plant.Plant`` with many
parameter sets as the arms of one plant; angle and current read at the record's times.

**The fit** (:func:`fit`): free parameters (default :data:`DEFAULT_FREE`; ``link_mass_kg``,
``link_length_m``, ``rotor_inertia_kg_m2`` only when asked, since link mass, length, payload
and rotor inertia are not all separable from one record) in scaled coordinates and within
physical bounds (:class:`Parameter`, :data:`PARAMETERS`). The torque constant carries the
back-EMF constant with it (Ke = Kt in SI). Residuals: angle and (where recorded) current,
each divided by its noise level, first the channel's spread during the rest at the record's
start. Steps:

0. :func:`check_record`: the record's sanity against the start plant's physics (a rest at
   0 V, within half a turn of hanging, channels that move, no faster than the no-load speed
   allows, a current within V / R and with the voltage's sign, a start that could have made
   the record); one line and exit 2 where it fails.
1. :func:`screen`: the start and :data:`SCREEN_CANDIDATES` points around it, all as the arms
   of one plant run; the best :data:`N_STARTS` are refined on the first half of the record
   (:func:`refine_starts`, multi-start), and the best of them is the start of
2. ``least_squares``, whose Jacobian (central differences) runs its 2 n points as the arms of
   one plant, the residual at a trial point as a plant of one arm (each is faster at its own
   size: a batch of 12 arms costs about 6 single runs). A record longer than 2 x
   :data:`PREFIX_S` is fitted on its first :data:`PREFIX_S` s first (trf, loose), then on the
   whole (dogbox); where a channel's error after a round is out of proportion to its weight
   (:data:`MAX_WEIGHT_RATIO`), the channels are weighed by their errors (an estimate of their
   noise levels) and the fit repeated from there.

**What the record determines.** The covariance of the fitted coordinates is
s^2 (J^T J)^-1 (s^2 the residual variance, each channel's weight inflated for the lag-1
autocorrelation of its residual, sqrt((1 + rho)/(1 - rho)), so a coloured residual does not
give false precision); standard errors and the correlation matrix follow. A parameter whose
correlation with another exceeds :data:`CORRELATION_LIMIT` in magnitude, or whose relative
standard error exceeds :data:`REL_ERROR_LIMIT`, is reported as not separable, and the
combinations of :data:`COMBINATIONS` (Kt/R, the electrical damping, the mechanical time
constant, the gravity moment, ...) are reported with their own errors: what the record does
determine. All standard errors assume the plant's structure is right.

**The verdict.** The twin's RMS residual of each channel over its noise level measured apart
from the fit (the rest's spread, the angle's at least the encoder's quantisation noise
q / sqrt(12), or as given): a twin at the noise floor leaves a ratio within
1 + :data:`NOISE_RATIO_SIGMAS` / sqrt(2 n) (n the rest's samples: the noise level's own
relative standard error is 1 / sqrt(2 n)). Beyond it the fit is marked failed
(:attr:`FitResult.failed`): the model's structure or a local minimum, and no standard
errors. A parameter at a bound is named with what that means (:attr:`FitResult.bounds`)
and has no standard error either.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from armsim.errors import DivergenceError, UserError, cut
from armsim.io import atomic_writer, input_file
from armsim.model import DEFAULT_XML
from armsim.params import ArmParams, MotorParams, ParamError, SensorParams, SimConfig
from armsim.plant import MAX_PAYLOAD_KG, Plant
from controllers.voltage import OpenLoopVoltage

REQUIRED = ("time_s", "voltage_v", "angle_rad")
OPTIONAL = ("current_a",)
MIN_SAMPLES = 100  # rows of a record
MIN_DURATION_S = 1.0  # many mechanical time constants (about 20 ms) and a few swings
MAX_RECORD_BYTES = 500_000_000
MAX_ANGLE_RAD = 2 * math.pi * 1000  # a recorded angle beyond this is not an arm's
REST_WINDOW_S = 1.0  # the initial angle: mean of the samples before the voltage changes
MIN_REST_SAMPLES = 50  # a rest this long gives the channels' noise levels
CORRELATION_LIMIT = 0.95
REL_ERROR_LIMIT = 0.10
FD_STEP = 1e-3  # central-difference step in the scaled coordinates (0.1 % of a value, 1 g)


class RecordError(UserError):
    """A record file that cannot be fitted (the message names the file, the line and what is
    allowed)."""


# -- the record --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Record:
    """A recorded run: samples at ``time_s`` (s, from 0), the voltage applied from each
    sample to the next (V), the measured angle (rad) and, if recorded, the current (A)."""

    time_s: np.ndarray
    voltage_v: np.ndarray
    angle_rad: np.ndarray
    current_a: np.ndarray | None = None
    source: str = ""

    @property
    def has_current(self) -> bool:
        return self.current_a is not None

    @property
    def n_samples(self) -> int:
        return len(self.time_s)

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])

    def initial_angle_rad(self) -> float:
        """The arm's angle at rest before the excitation: the mean of the samples before the
        voltage first changes (within the first :data:`REST_WINDOW_S`), else the first."""
        return float(np.mean(self.angle_rad[:self.rest()]))

    def rest(self) -> int:
        """The samples before the voltage first changes, within :data:`REST_WINDOW_S`."""
        v, t = self.voltage_v, self.time_s - self.time_s[0]
        moved = np.nonzero(v != v[0])[0]
        end = int(moved[0]) if moved.size else len(v)
        return max(1, min(end, int(np.searchsorted(t, REST_WINDOW_S, side="right"))))

    def rest_noise(self) -> np.ndarray | None:
        """Each channel's standard deviation during the rest (angle, then current), or None
        where the rest is shorter than :data:`MIN_REST_SAMPLES` or its voltage not 0."""
        end = self.rest()
        if end < MIN_REST_SAMPLES or self.voltage_v[0] != 0.0:
            return None
        cols = [self.angle_rad] + ([self.current_a] if self.has_current else [])
        return np.array([float(np.std(c[:end])) for c in cols])

    def to_csv(self, path: Path | str) -> None:
        """Write the record (atomically) in the format :func:`read_record` reads."""
        cols = [self.time_s, self.voltage_v, self.angle_rad]
        names = list(REQUIRED)
        if self.has_current:
            cols.append(self.current_a)
            names.append("current_a")
        write_csv(path, names, cols)


def write_csv(path: Path | str, names: Sequence[str], columns: Sequence[np.ndarray]) -> None:
    """A CSV table with a header, written atomically (``armsim.io``)."""
    data = np.column_stack(columns) + 0.0  # no "-0" in the file
    with atomic_writer(path, text=True) as fh:
        fh.write(",".join(names) + "\n")
        np.savetxt(fh, data, delimiter=",", fmt="%.10g")


def read_record(path: Path | str) -> Record:
    """The record in a CSV file (see the module docstring).

    Raises:
        RecordError: one line naming the file and what is wrong: not a readable text file,
            a missing column (naming the columns found), a field that is not a number,
            NaN or inf, times not strictly increasing, too few samples or too short.
    """
    path = Path(path)
    shown = cut(path)

    def fail(msg: str) -> RecordError:
        return RecordError(f"{shown}: {msg}")

    input_file(path, "record file", RecordError, MAX_RECORD_BYTES)
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            rows = [r for r in csv.reader(fh) if r and any(c.strip() for c in r)]
    except UnicodeDecodeError:
        raise fail("not a text (UTF-8) CSV file; a record is a CSV table with a header "
                   "time_s,voltage_v,angle_rad[,current_a]") from None
    except OSError as exc:
        raise fail(f"cannot read: {exc.strerror or exc}") from None
    except csv.Error as exc:
        raise fail(f"not a CSV table: {cut(exc, 100)}") from None
    if not rows:
        raise fail("empty file; expected a header time_s,voltage_v,angle_rad[,current_a]")
    header = [h.strip() for h in rows[0]]
    found = cut(",".join(header), 100)
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise fail(f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; a "
                   f"record needs time_s, voltage_v, angle_rad (current_a optional); found: "
                   f"{found}")
    twice = sorted({h for h in header if header.count(h) > 1 and h in REQUIRED + OPTIONAL})
    if twice:
        raise fail(f"column {twice[0]} appears twice in the header ({found})")
    names = [c for c in REQUIRED + OPTIONAL if c in header]
    idx = [header.index(c) for c in names]
    data = np.empty((len(rows) - 1, len(names)))
    for r, row in enumerate(rows[1:]):
        line = r + 2  # header is line 1 (blank lines are not counted)
        try:
            data[r] = [float(row[i]) for i in idx]
        except IndexError:
            raise fail(f"line {line}: {len(row)} fields, the header has {len(header)}"
                       ) from None
        except ValueError:
            raise fail(f"line {line}: not a number: {cut(','.join(row), 80)}") from None
        if not np.all(np.isfinite(data[r])):
            raise fail(f"line {line}: NaN or infinite value: {cut(','.join(row), 80)}")
    cols = dict(zip(names, data.T, strict=True))
    t = cols["time_s"]
    if len(t) < MIN_SAMPLES:
        raise fail(f"{len(t)} samples; a record needs at least {MIN_SAMPLES}")
    step = np.diff(t)
    if np.any(step <= 0):
        k = int(np.argmax(step <= 0))
        kind = "repeated" if step[k] == 0 else "decreasing"
        raise fail(f"line {k + 3}: {kind} time {t[k + 1]:g} s after {t[k]:g} s; times must "
                   f"strictly increase")
    if t[-1] - t[0] < MIN_DURATION_S:
        raise fail(f"{t[-1] - t[0]:g} s long; too short to identify anything (at least "
                   f"{MIN_DURATION_S:g} s of excitation, e.g. scripts/excite.py)")
    if np.all(cols["voltage_v"] == cols["voltage_v"][0]):
        raise fail("the voltage never changes: nothing excites the motor")
    big = np.abs(cols["angle_rad"]) > MAX_ANGLE_RAD
    if np.any(big):
        k = int(np.argmax(big))
        raise fail(f"line {k + 2}: angle {cols['angle_rad'][k]:g} rad is not an arm's angle "
                   f"(radians expected, within +-{MAX_ANGLE_RAD:g})")
    return Record(t - t[0], cols["voltage_v"], cols["angle_rad"], cols.get("current_a"),
                  str(path))


# -- the record's sanity against the plant ---------------------------------------------------
SPEED_WINDOW_S = 0.02  # speeds and path lengths from angle changes over this time (the
#                        encoder's noise over 1 ms would read as metres per second)
NOISE_SIGMAS = 6.0  # a change within this many noise levels (or one encoder count) is noise
MAX_RANGE_RAD = 2 * math.pi  # the open-loop replay follows at most one turn (see check_record)


def _channels_at_rest(record: Record, quantum_rad: float) -> tuple[float, float]:
    """The angle's and the current's noise levels at rest (the angle's at least the encoder's
    quantisation noise, quantum / sqrt(12))."""
    noise = record.rest_noise()
    angle = max(float(noise[0]), quantum_rad / math.sqrt(12.0))
    return angle, float(noise[1]) if record.has_current else 0.0


def _windowed(record: Record) -> tuple[np.ndarray, np.ndarray]:
    """Times and angles every :data:`SPEED_WINDOW_S` (at least one sample apart)."""
    t = record.time_s
    k = np.unique(np.searchsorted(t, np.arange(0.0, t[-1], SPEED_WINDOW_S)))
    return t[k], record.angle_rad[k]


def check_record(record: Record, arm: ArmParams, motor: MotorParams, sensor: SensorParams,
                 physics_dt_s: float) -> None:
    """Refuse a record the fit would fit silently wrong, from the physics of the start plant.

    In order: a rest at 0 V at the start; the arm resting within half a turn of hanging (the
    zero is where gravity hangs it); channels that move beyond their noise; the angle no
    faster than the motor and gravity can turn the arm (the supply's no-load speed
    V / (Ke N) of the start's motor, plus the free swing from upright, 2 sqrt(G / M)); at
    most a turn of range; a current within what the drive and V / R allow, with the sign of
    the voltage; the start's R and Ke N within the fit's reach of
    what the record's electrical balance v = R i + Ke N w says; a start whose motor can
    move its arm as far as the record's did; a physics step no coarser than the samples.

    Raises:
        RecordError: the record is not what a fit of this plant can use (one line).
        UserError: the start plant cannot be the record's (one line).
    """
    shown = cut(record.source or "the record")

    def fail(msg: str) -> RecordError:
        return RecordError(f"{shown}: {msg}")

    v, angle = record.voltage_v, record.angle_rad
    rest = record.rest()
    if rest < MIN_REST_SAMPLES or v[0] != 0.0:
        raise fail(f"no rest at the start: {rest} sample(s) at {v[0]:g} V before the voltage "
                   f"changes; a fit needs the arm at rest at 0 V for at least "
                   f"{MIN_REST_SAMPLES} samples first (its start angle and noise levels)")
    quantum = 2 * math.pi / sensor.counts_per_rev if sensor.counts_per_rev else 0.0
    sigma_a, sigma_i = _channels_at_rest(record, quantum)
    still = angle[:rest]
    drift = float(np.std(still)) - 3.0 * (float(np.std(np.diff(still))) / math.sqrt(2.0)
                                          + quantum)
    if drift > 0:
        raise fail(f"no rest at the start: the angle moves during the first {rest} samples at "
                   f"0 V (spread {np.std(still):.3g} rad, far beyond its sample-to-sample "
                   f"noise); start the record with the arm at rest")
    a0 = record.initial_angle_rad()
    if abs(a0) > math.pi:
        turns = round(a0 / (2 * math.pi))
        raise fail(f"the arm rests at {a0:.6g} rad, {turns} whole turn(s) from hanging "
                   f"(0 rad, where gravity holds it at 0 V); subtract {2 * math.pi * turns:.6g}"
                   f" rad: angle_rad is 0 with the arm hanging straight down")
    span_a = float(np.max(np.abs(angle - a0)))
    if span_a <= max(NOISE_SIGMAS * sigma_a, quantum):
        what = (f" while the current reaches {np.max(np.abs(record.current_a)):.3g} A"
                if record.has_current else "")
        raise fail(f"angle_rad never moves beyond its noise ({span_a:.3g} rad){what}, the "
                   f"voltage reaching {np.max(np.abs(v)):.3g} V: an encoder frozen or not "
                   f"connected; a fit needs the arm to move")
    ke_n = motor.back_emf_constant_v_s_per_rad * motor.gear_ratio
    inertia = _inertia(arm, motor)
    top_speed = motor.supply_voltage_v / ke_n + 2 * math.sqrt(arm.gravity_moment_nm()
                                                             / inertia)
    tw, aw = _windowed(record)
    speed = (np.abs(np.diff(aw)) - 2 * NOISE_SIGMAS * sigma_a) / np.diff(tw)
    if speed.size and float(np.max(speed)) > top_speed:
        raise fail(f"angle_rad turns at up to {np.max(speed):.4g} rad/s, faster than this "
                   f"motor and gravity can turn the arm (at most {top_speed:.3g} rad/s: the "
                   f"no-load speed {motor.supply_voltage_v:g} V / (Ke N) and a free swing "
                   f"from upright); is the angle in milliradians or degrees? radians "
                   f"expected")
    turned = float(np.ptp(angle))
    if turned > MAX_RANGE_RAD:
        raise fail(f"the angle covers {turned / (2 * math.pi):.3g} turns; the open-loop "
                   f"replay cannot follow an arm over the top for long (it is unstable "
                   f"there: the twin's error grows faster than a fit can correct), so a "
                   f"record stays within one turn (2 pi rad), e.g. excite.py's angle limit")
    peak_v = float(np.max(np.abs(v)))
    if record.has_current:
        i = record.current_a
        span_i = float(np.max(np.abs(i - np.mean(i[:rest]))))
        if span_i <= NOISE_SIGMAS * sigma_i:
            raise fail(f"current_a never leaves its noise ({np.min(i):g} to {np.max(i):g} A)"
                       f" while the voltage reaches {peak_v:.3g} V, which drives current "
                       f"through any motor: a current sensor unplugged? drop the column to fit "
                       f"the angle alone")
        r_low = motor.resistance_ohm / PARAMETERS["resistance_ohm"].span
        w_peak = float(np.max(np.abs(np.diff(aw)) / np.diff(tw)))
        i_top = min(motor.current_limit_a, (peak_v + ke_n * w_peak) / r_low) \
            + NOISE_SIGMAS * sigma_i
        if float(np.max(np.abs(i))) > i_top:
            raise fail(f"current_a reaches {np.max(np.abs(i)):.4g} A, more than this drive "
                       f"passes (at most {i_top:.3g} A: its limit "
                       f"{motor.current_limit_a:g} A, motor.current_limit_a, and (V + Ke N w) "
                       f"/ R); is the current in milliamps? amperes expected")
        _check_electrical(record, motor, fail, tw, aw)
    _check_start(record, arm, motor, physics_dt_s, aw)


def _check_electrical(record: Record, motor: MotorParams, fail: Callable[[str], RecordError],
                      tw: np.ndarray, aw: np.ndarray) -> None:
    """The record's own electrical balance, v = R i + Ke N w (the inductance's L di/dt is
    small at the window's scale), fitted by least squares over the samples below the
    current limit: i with the voltage's sign, and R and Ke N within the fit's reach of the
    start's."""
    w = np.interp(record.time_s, 0.5 * (tw[1:] + tw[:-1]), np.diff(aw) / np.diff(tw))
    i, v = record.current_a, record.voltage_v
    use = np.abs(i) < 0.95 * motor.current_limit_a
    if np.count_nonzero(use) < MIN_SAMPLES:
        return
    a = np.column_stack([i[use], w[use]])
    (r, ke_n), *_ = np.linalg.lstsq(a, v[use], rcond=None)
    if r <= 0:
        raise fail(f"current_a runs against the voltage (v = R i + Ke N w fits R = {r:.3g} "
                   f"Ohm < 0): its sign is flipped; current_a is positive where a positive "
                   f"voltage drives it")
    for name, found, start in (("resistance_ohm", r, motor.resistance_ohm),
                               ("torque_constant_nm_per_a", ke_n / motor.gear_ratio,
                                motor.back_emf_constant_v_s_per_rad)):
        span = PARAMETERS[name].span
        if not start / span <= found <= start * span:
            raise UserError(f"{cut(record.source)}: the record's v = R i + Ke N w says "
                            f"{name} is about {found:.3g}; the start's {start:.3g} is beyond "
                            f"the fit's reach (x/{span:g}): give a start near the bench's in "
                            f"--config")


def _check_start(record: Record, arm: ArmParams, motor: MotorParams, physics_dt_s: float,
                 aw: np.ndarray) -> None:
    """A start plant that could have made the record: its motor's most torque at the joint,
    N Kt min(I_max, V/R), beyond its Coulomb friction (else its arm never moves) and, over
    the record's path, giving at least the potential energy G (1 - cos a) of the highest
    angle reached; a physics step no coarser than the record's samples."""
    shown = cut(record.source or "the record")
    step = float(np.median(np.diff(record.time_s)))
    if physics_dt_s > step * (1 + 1e-9):
        raise UserError(f"physics step {physics_dt_s:g} s (sim.physics_dt_s) is coarser than "
                        f"{shown}'s samples ({step:g} s): the replay would average the record "
                        f"away; give at most {step:g} s")
    torque = motor.gear_ratio * motor.torque_constant_nm_per_a * min(
        motor.current_limit_a, motor.supply_voltage_v / motor.resistance_ohm)
    if arm.coulomb_friction_nm >= torque:
        raise UserError(f"the start's Coulomb friction {arm.coulomb_friction_nm:g} N*m is at "
                        f"least the most torque its motor gives at the joint ({torque:.3g} N*m"
                        f" = N Kt min(I_max, V/R)): its arm never moves, the record's does; "
                        f"give a start near the bench's in --config")
    path = float(np.sum(np.abs(np.diff(aw))))  # with its noise: never less than the arm's
    lift = arm.gravity_moment_nm() * (1 - math.cos(min(float(np.max(np.abs(
        record.angle_rad - record.initial_angle_rad()))), math.pi)))
    if lift > torque * path:
        raise UserError(f"the start's arm (gravity moment {arm.gravity_moment_nm():.4g} N*m) "
                        f"needs {lift:.3g} J to reach the record's highest angle, more than its"
                        f" motor gives over the record's whole path ({torque:.3g} N*m x "
                        f"{path:.3g} rad); give a start near the bench's in --config")


# -- the replay --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Replay:
    """How a record is replayed on a physics grid of step ``dt_s``: the voltage of every
    step, the initial angle, and the interpolation of the plant's rows at the record's times."""

    record: Record
    dt_s: float
    volts: np.ndarray = field(init=False, repr=False)
    rows: int = field(init=False)
    _at: tuple = field(init=False, repr=False)

    def __post_init__(self) -> None:
        rec, h = self.record, self.dt_s
        t = rec.time_s
        last = int(math.floor(t[-1] / h + 1e-9))
        rows = last + 2
        # the zero-order-hold voltage averaged over each step [j h, (j+1) h): its integral,
        # piecewise linear between the samples, differenced at the step edges
        edges = np.arange(rows + 1) * h
        charge = np.concatenate([[0.0], np.cumsum(rec.voltage_v[:-1] * np.diff(t))])
        far = edges[-1] + h  # past the last sample the last voltage holds
        integral = np.interp(edges, np.append(t, far),
                             np.append(charge, charge[-1] + rec.voltage_v[-1] * (far - t[-1])))
        volts = np.diff(integral) / h
        k = np.clip(np.searchsorted(edges[:rows], t, side="right") - 1, 0, rows - 2)
        w = (t - k * h) / h
        w[np.abs(w) < 1e-9] = 0.0
        object.__setattr__(self, "volts", volts)
        object.__setattr__(self, "rows", rows)
        object.__setattr__(self, "_at", (k, w[:, None]))

    def at_samples(self, column: np.ndarray) -> np.ndarray:
        """A trajectory column (rows, N) at the record's times, (n_samples, N)."""
        k, w = self._at
        return column[k] * (1.0 - w) + column[k + 1] * w

    def driver(self, voltage_limit_v: float) -> OpenLoopVoltage:
        """The voltage of every step as an open-loop profile (each change at the middle of
        the step before, so that floating-point time never picks the neighbour's value)."""
        v = self.volts
        change = np.concatenate([[0], np.nonzero(np.diff(v))[0] + 1])
        profile = np.column_stack([(change - 0.5) * self.dt_s, v[change]])
        return OpenLoopVoltage(self.dt_s, voltage_limit_v, profile=profile)


def simulate(replay: Replay, arms: Sequence[ArmParams], motors: Sequence[MotorParams],
             xml_path: Path | str = DEFAULT_XML, plants: dict[int, Plant] | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
    """The record's voltage through one plant with an arm per parameter set (the arms
    start at rest at the record's initial angle): angle (rad) and current (A) at the
    record's times, each (n_samples, N).

    ``plants`` (a dict kept by the caller for this replay and ``xml_path``): the plant of N
    arms built before is given the new parameters (``Plant.set_parameters``, bit-identical
    to a new plant, without compiling the model again), else a new one is built and kept.

    Raises:
        DivergenceError: a parameter set whose run blows up.
    """
    h = replay.dt_s
    n = len(arms)
    arm_s, motor_s = (list(arms), list(motors)) if n > 1 else (arms[0], motors[0])
    plant = None if plants is None else plants.get(n)
    if plant is not None:
        try:
            plant.set_parameters(arm_s, motor_s)
        except ParamError:  # a change of what the model holds (the link, masses): build anew
            plant = None
    if plant is None:
        sim = SimConfig(physics_dt_s=h, control_dt_s=h, duration_s=replay.rows * h,
                        initial_angle_rad=float(np.clip(replay.record.initial_angle_rad(),
                                                        -math.pi, math.pi)))
        plant = Plant(arm_s, motor_s, SensorParams(counts_per_rev=0), sim, xml_path)
        if plants is not None:
            plants[n] = plant
    supply = max(m.supply_voltage_v for m in motors)
    traj = plant.run(replay.driver(supply), np.zeros(replay.rows))
    angle = traj.columns["angle_rad"]
    current = traj.columns["current_a"]
    return replay.at_samples(angle), replay.at_samples(current)


# -- parameters --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Parameter:
    """A fittable parameter: where it lives, its symbol and unit, its coordinate and bounds.

    Coordinates (``scaling``): ``"log"``, ln(value / start) (a positive parameter that ranges
    over factors: R, Kt, efficiency, link mass and length, rotor inertia); ``"relative"``,
    value / start - 1 (a friction, which may be 0: the bound is reached in one step, not by
    halving); ``"kg"``, value - start in kg (the payload, 0 allowed). Bounds: [start / span,
    start * span] (``"relative"``: [low, start * span]) within [low, high]."""

    name: str
    group: str  # "motor" or "arm"
    symbol: str
    unit: str
    scaling: str = "log"
    span: float = 10.0
    low: float = 0.0
    high: float = math.inf

    def screen_box(self, start: float, lower: float, upper: float) -> tuple[float, float]:
        """The coordinates :func:`screen` spreads its candidates over: a factor 2 either side
        (``log``), 1/3 to 3 times (``relative``), 0 to 2 x start + 1 kg (``kg``), within
        the bounds."""
        if self.scaling == "log":
            lo, hi = math.log(0.5), math.log(2.0)
        elif self.scaling == "relative":
            lo, hi = -2.0 / 3.0, 2.0
        else:
            lo, hi = -start, start + 1.0
        return max(lo, lower), min(hi, upper)


PARAMETERS = {p.name: p for p in (
    Parameter("resistance_ohm", "motor", "R", "Ohm"),
    Parameter("torque_constant_nm_per_a", "motor", "Kt = Ke", "N*m/A", span=5.0),
    Parameter("gear_efficiency", "motor", "eta", "1", span=5.0, low=0.2, high=1.0),
    Parameter("coulomb_friction_nm", "arm", "F0", "N*m", "relative", span=100.0, high=1e3),
    Parameter("viscous_damping_nm_s_per_rad", "arm", "b", "N*m*s/rad", "relative",
              span=100.0, high=1e3),
    Parameter("payload_kg", "arm", "m_p", "kg", "kg", high=MAX_PAYLOAD_KG),
    Parameter("link_mass_kg", "arm", "m_l", "kg", span=5.0, high=100.0),
    Parameter("link_length_m", "arm", "l", "m", span=3.0, high=10.0),
    Parameter("rotor_inertia_kg_m2", "motor", "J_r", "kg*m^2"),
)}
INERTIA_PARAMETERS = ("payload_kg", "link_mass_kg", "link_length_m", "rotor_inertia_kg_m2")
DEFAULT_FREE = ("resistance_ohm", "torque_constant_nm_per_a", "gear_efficiency",
                "coulomb_friction_nm", "viscous_damping_nm_s_per_rad", "payload_kg")
DATASHEET = {**MotorParams().to_dict(), **ArmParams().to_dict()}


def check_free(names: Sequence[str]) -> tuple[str, ...]:
    """The free parameters' names, checked (each once, each in :data:`PARAMETERS`)."""
    names = tuple(names)
    unknown = [n for n in names if n not in PARAMETERS]
    if unknown:
        raise UserError(f"cannot fit {', '.join(map(repr, unknown))}; the parameters that can "
                        f"be fitted: {', '.join(PARAMETERS)}")
    if not names:
        raise UserError("nothing to fit: name at least one parameter")
    if len(set(names)) != len(names):
        raise UserError(f"a parameter is named twice: {', '.join(names)}")
    return names


def value_of(arm: ArmParams, motor: MotorParams, name: str) -> float:
    return float(getattr(motor if PARAMETERS[name].group == "motor" else arm, name))


def with_values(arm: ArmParams, motor: MotorParams, values: dict[str, float]
                ) -> tuple[ArmParams, MotorParams]:
    """The arm and motor with ``values`` set (the torque constant sets the back-EMF
    constant too: Ke = Kt in SI)."""
    a = {k: float(v) for k, v in values.items() if PARAMETERS[k].group == "arm"}
    m = {k: float(v) for k, v in values.items() if PARAMETERS[k].group == "motor"}
    if "torque_constant_nm_per_a" in m:
        m["back_emf_constant_v_s_per_rad"] = m["torque_constant_nm_per_a"]
    return replace(arm, **a), replace(motor, **m)


class Coordinates:
    """The scaled coordinates x of the free parameters around a start point (x = 0)."""

    def __init__(self, names: Sequence[str], arm: ArmParams, motor: MotorParams) -> None:
        self.names = tuple(names)
        self.specs = [PARAMETERS[n] for n in self.names]
        start = []
        for s in self.specs:
            v = value_of(arm, motor, s.name)
            if s.scaling != "kg" and v <= 0:  # no friction given: start at the datasheet's
                v = DATASHEET[s.name]
            start.append(v)
        for s, v in zip(self.specs, start, strict=True):
            if not s.low <= v <= s.high:
                unit = "" if s.unit == "1" else f" {s.unit}"
                raise UserError(f"the start's {s.name} {v:g}{unit} is outside what the fit "
                                f"allows ({s.low:g} to {s.high:g}); give a start within")
        self.start = np.array(start)
        # d value / d x at x = 0 for the linear coordinates
        self._unit = np.array([v if s.scaling == "relative" else 1.0
                               for s, v in zip(self.specs, self.start, strict=True)])
        lo, hi = [], []
        for s, v, u in zip(self.specs, self.start, self._unit, strict=True):
            if s.scaling == "log":
                lo.append(math.log(max(v / s.span, s.low) / v))
                hi.append(math.log(min(v * s.span, s.high) / v))
            else:
                top = v * s.span if s.scaling == "relative" else s.high
                lo.append((s.low - v) / u)
                hi.append((min(top, s.high) - v) / u)
        self.lower, self.upper = np.array(lo), np.array(hi)
        self._log = np.array([s.scaling == "log" for s in self.specs])

    def values(self, x: np.ndarray) -> np.ndarray:
        x = np.clip(x, self.lower, self.upper)
        out = np.where(self._log, self.start * np.exp(np.where(self._log, x, 0.0)),
                       self.start + self._unit * x)
        return np.clip(out, [s.low for s in self.specs], [s.high for s in self.specs])

    def dvalue_dx(self, x: np.ndarray) -> np.ndarray:
        """d value / d x of each coordinate (for standard errors)."""
        return np.where(self._log, self.values(x), self._unit)

    def x0(self) -> np.ndarray:
        return np.zeros(len(self.names))


# -- identifiable combinations -----------------------------------------------------------------
def _inertia(a: ArmParams, m: MotorParams) -> float:
    return a.link_inertia_about_joint_kg_m2() + m.reflected_inertia_kg_m2


def _damping(a: ArmParams, m: MotorParams) -> float:
    return (m.gear_ratio**2 * m.gear_efficiency * m.torque_constant_nm_per_a
            * m.back_emf_constant_v_s_per_rad / m.resistance_ohm)


COMBINATIONS: dict[str, tuple[str, str, Callable[[ArmParams, MotorParams], float]]] = {
    "Kt/R": ("N*m/V", "torque constant over resistance: motor torque per volt at stall",
             lambda a, m: m.torque_constant_nm_per_a / m.resistance_ohm),
    "eta N Kt/R": ("N*m/V", "joint torque per volt at stall, motor driving",
                   lambda a, m: m.gear_efficiency * m.gear_ratio * m.torque_constant_nm_per_a
                   / m.resistance_ohm),
    "Ke N": ("V*s/rad", "back-EMF per joint speed",
             lambda a, m: m.back_emf_constant_v_s_per_rad * m.gear_ratio),
    "eta N^2 Kt Ke/R": ("N*m*s/rad", "electrical damping at the joint, motor driving",
                        _damping),
    "tau_m": ("s", "mechanical time constant M R/(eta N^2 Kt Ke)",
              lambda a, m: _inertia(a, m) / _damping(a, m)),
    "M": ("kg*m^2", "total joint inertia (link, payload, N^2 J_rotor)", _inertia),
    "G": ("N*m", "gravity moment m g l_c (the holding torque, arm horizontal)",
          lambda a, m: a.gravity_moment_nm()),
    "G/M": ("1/s^2", "gravity moment over inertia (the pendulum's stiffness per inertia)",
            lambda a, m: a.gravity_moment_nm() / _inertia(a, m)),
}


# -- the fit -----------------------------------------------------------------------------------
@dataclass
class FitResult:
    """What :func:`fit` found (see the module docstring). Values are in the parameters' SI
    units; ``stderr`` and ``corr`` are of the free parameters, in ``free`` order."""

    free: tuple[str, ...]
    start: dict[str, float]
    fitted: dict[str, float]
    stderr: dict[str, float]
    corr: np.ndarray
    at_bound: list[str]
    not_separable: dict[str, str]
    combinations: list[dict]
    arm: ArmParams
    motor: MotorParams
    start_arm: ArmParams
    start_motor: MotorParams
    noise: dict[str, float]
    rms_pct: dict[str, float]
    start_rms_pct: dict[str, float]
    converged: bool  # the last round ended by a tolerance, not by max_evaluations
    rounds: int
    evaluations: int  # of the residual, by least_squares (all rounds)
    plant_runs: int
    wall_s: float
    record: Record
    twin: dict[str, np.ndarray]
    datasheet: dict[str, np.ndarray] | None
    message: str
    physics_dt_s: float
    noise_floor: dict[str, float] = field(default_factory=dict)  # measured apart from the fit
    noise_ratio: dict[str, float] = field(default_factory=dict)  # RMS residual / noise_floor
    noise_limit: float = math.inf  # the ratio a fit at the noise floor stays within
    failed: bool = False  # not at the noise floor, or not converged: see ``verdict``
    verdict: str = ""
    bounds: dict[str, str] = field(default_factory=dict)  # at a bound: what that means
    warnings: list[str] = field(default_factory=list)

    def rel_error(self, name: str) -> float:
        """Standard error over the value (for the payload, over max(value, 0.05 kg): a
        payload near 0 is judged by its error in kg)."""
        v = abs(self.fitted[name])
        if name == "payload_kg":
            v = max(v, 0.05)
        return self.stderr[name] / v if v > 0 else math.inf


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def _lag1(r: np.ndarray) -> float:
    r = r - r.mean()
    d = float(np.dot(r, r))
    return float(np.dot(r[1:], r[:-1]) / d) if d > 0 else 0.0


class _Problem:
    """The residuals of one record (or a prefix of it) as functions of the coordinates: the
    point alone in a one-arm plant (a trial step of least_squares), its 2 n central-difference
    neighbours in one batched plant (the Jacobian, asked for at accepted points only)."""

    def __init__(self, record: Record, coords: Coordinates, arm: ArmParams,
                 motor: MotorParams, physics_dt_s: float, xml_path) -> None:
        self.record, self.coords, self.arm, self.motor = record, coords, arm, motor
        self.replay = Replay(record, physics_dt_s)
        self.xml_path = xml_path
        self.plants: dict[int, Plant] = {}  # by number of arms, reparameterised per run
        self.data = [record.angle_rad] + ([record.current_a] if record.has_current else [])
        self.sigma = np.ones(len(self.data))
        self.runs = 0
        self._point: dict[bytes, list | None] = {}
        self._jac: dict[bytes, np.ndarray] = {}

    def params(self, x: np.ndarray) -> tuple[ArmParams, MotorParams]:
        return with_values(self.arm, self.motor,
                           dict(zip(self.coords.names, self.coords.values(x), strict=True)))

    def _run(self, xs: list[np.ndarray]) -> list[np.ndarray] | None:
        """Errors (model - record) of each channel, (n_samples, len(xs)); None: diverged."""
        params = [self.params(x) for x in xs]
        self.runs += 1
        try:
            out = simulate(self.replay, [p[0] for p in params], [p[1] for p in params],
                           self.xml_path, self.plants)
        except DivergenceError:
            return None
        return [o - d[:, None] for o, d in zip(out, self.data, strict=False)]

    def errors(self, x: np.ndarray) -> list[np.ndarray] | None:
        """Each channel's error at x (model - record), or None where the plant diverges."""
        key = x.tobytes()
        if key not in self._point:
            if len(self._point) > 4:
                self._point.clear()
            out = self._run([x])
            self._point[key] = None if out is None else [e[:, 0] for e in out]
        return self._point[key]

    def residual(self, x: np.ndarray) -> np.ndarray:
        errs = self.errors(x)
        if errs is None:  # least_squares shrinks its step at a non-finite residual
            return np.full(len(self.data) * self.record.n_samples, np.inf)
        return np.concatenate([e / s for e, s in zip(errs, self.sigma, strict=True)])

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        key = x.tobytes()
        if key not in self._jac:
            c = self.coords
            lo, hi = np.maximum(x - FD_STEP, c.lower), np.minimum(x + FD_STEP, c.upper)
            pts = []
            for j in range(len(x)):
                a, b = x.copy(), x.copy()
                a[j], b[j] = lo[j], hi[j]
                pts += [a, b]
            out = self._run(pts)
            if out is None:
                raise DivergenceError("the plant diverged next to a point the fit accepted; "
                                      "give a start closer to the bench in --config")
            self._jac.clear()
            self._jac[key] = np.column_stack([
                np.concatenate([(e[:, 2 * j + 1] - e[:, 2 * j]) / (hi[j] - lo[j])
                                for e in out]) for j in range(len(x))])
        scale = np.repeat(1.0 / self.sigma, self.record.n_samples)
        return self._jac[key] * scale[:, None]

    def channel_rms(self, x: np.ndarray) -> np.ndarray:
        return np.array([_rms(e) for e in self.errors(x)])


SCREEN_CANDIDATES = 24  # start points tried in one plant run before the fit
N_STARTS = 3  # the best of the screen refined on a short record, the best of them fitted
REFINE_EVALUATIONS = 5  # residual evaluations per refined start


def screen(problem: _Problem, sigma: np.ndarray, n_candidates: int, seed: int,
           say: Callable[[str], None], n_best: int = 1) -> list[np.ndarray]:
    """The best ``n_best`` (best first) of the start and ``n_candidates`` points spread over
    a box around it (scrambled Halton, from ``seed``; each coordinate per
    :meth:`Parameter.screen_box`), all in one plant run: starts near the record's basin, so
    least_squares need not crawl along a valley the record barely determines (R against
    the payload without current). The start alone where the run diverges or no candidate
    is asked for."""
    from scipy.stats import qmc

    c = problem.coords
    x0 = c.x0()
    if n_candidates < 1:
        return [x0]
    box = np.array([s.screen_box(v, lo, hi) for s, v, lo, hi in
                    zip(c.specs, c.start, c.lower, c.upper, strict=True)])
    u = qmc.Halton(len(x0), scramble=True, seed=seed).random(n_candidates)
    xs = [x0] + list(box[:, 0] + u * (box[:, 1] - box[:, 0]))
    errs = problem._run(xs)
    if errs is None:
        say("screening: a candidate diverged; the fit starts at the given plant")
        return [x0]
    cost = sum(np.sum((e / s) ** 2, axis=0) for e, s in zip(errs, sigma, strict=True))
    order = [int(k) for k in np.argsort(cost)[:n_best]]
    best = order[0]
    if best:
        say(f"screening: candidate {best} of {n_candidates} fits {cost[0] / cost[best]:.3g}x "
            f"better than the given plant; the fit starts there: "
            + " ".join(f"{PARAMETERS[k].symbol.split(' ')[0]}={v:.4g}"
                       for k, v in zip(c.names, c.values(xs[best]), strict=True)))
    return [xs[k] for k in order]


def refine_starts(problem: _Problem, starts: list[np.ndarray], say: Callable[[str], None]
                  ) -> np.ndarray:
    """Multi-start: each start refined by a short least_squares (trf, loose, at most
    :data:`REFINE_EVALUATIONS` evaluations) on ``problem`` (a short stretch of the record);
    the refined point of least cost."""
    from scipy.optimize import least_squares

    if len(starts) == 1:
        return starts[0]
    c = problem.coords
    found = []
    for x in starts:
        r = least_squares(problem.residual, x, jac=problem.jacobian, bounds=(c.lower, c.upper),
                          method="trf", x_scale=1.0, ftol=1e-3, xtol=1e-3,
                          max_nfev=REFINE_EVALUATIONS)
        found.append((float(r.cost), r.x))
    k = int(np.argmin([f[0] for f in found]))
    say(f"multi-start: {len(starts)} starts refined on the first "
        f"{problem.record.duration_s:g} s; start {k + 1} ends best (cost "
        + ", ".join(f"{f[0]:.4g}" for f in found) + ")")
    return found[k][1]


def _prefix(record: Record, duration_s: float) -> Record:
    k = int(np.searchsorted(record.time_s, duration_s, side="right"))
    return Record(record.time_s[:k], record.voltage_v[:k], record.angle_rad[:k],
                  None if record.current_a is None else record.current_a[:k], record.source)


def _progress(problem: _Problem, coords: Coordinates, names, units, say, t0: float):
    """least_squares' callback: a line per iteration (scipy passes ``intermediate_result``
    to a callback whose only parameter has that name)."""
    step = [0]

    def progress(intermediate_result) -> None:
        step[0] += 1
        xs = intermediate_result.x
        errs = problem.errors(xs)
        rms = [_rms(e) for e in errs] if errs is not None else [math.nan] * len(names)
        say(f"  iteration {step[0]}: cost {intermediate_result.cost:.6g}, RMS error "
            + ", ".join(f"{c} {r:.3g} {units[c]}" for c, r in zip(names, rms, strict=True))
            + "; " + " ".join(f"{PARAMETERS[k].symbol.split(' ')[0]}={v:.4g}"
                              for k, v in zip(coords.names, coords.values(xs), strict=True))
            + f" ({time.perf_counter() - t0:.0f} s)")

    return progress


MAX_WEIGHT_RATIO = 1.5  # channels' errors over their weights: refit beyond this ratio
# the noise floor's verdict: the rest's n samples estimate a noise level to a relative
# standard error of 1 / sqrt(2 n); a twin at the floor leaves a residual within
# NOISE_RATIO_SIGMAS of those errors of it (n = 500: 1.095 x the noise level)
NOISE_RATIO_SIGMAS = 3.0
PREFIX_S = 6.0  # round 1 fits the first PREFIX_S s of a record longer than twice this
HORIZON_S = 1.0  # a fit not at the noise floor is repeated on 1, 2, 4, ... s, then the whole


def fit(record: Record, arm: ArmParams | None = None, motor: MotorParams | None = None,
        free: Sequence[str] = DEFAULT_FREE, *, physics_dt_s: float = 1e-3,
        xml_path: Path | str = DEFAULT_XML, noise: dict[str, float] | None = None,
        max_evaluations: int = 60, n_candidates: int = SCREEN_CANDIDATES, seed: int = 0,
        sensor: SensorParams | None = None, log: Callable[[str], None] | None = print
        ) -> FitResult:
    """Fit the free parameters to the record, starting from ``arm`` and ``motor`` (default
    the datasheet plant), everything else held at their values.

    Rounds of ``least_squares`` as the module docstring says.

    Args:
        record: the record (:func:`read_record`).
        arm, motor: the start point and the fixed parameters.
        free: names of :data:`PARAMETERS` to fit.
        physics_dt_s: the plant's step for the replay (s).
        noise: the channels' noise levels ``{"angle": rad, "current": A}`` (default:
            estimated, see the module docstring).
        max_evaluations: residual evaluations per round, at most.
        n_candidates, seed: the start points :func:`screen` tries first (0: none), the
            best :data:`N_STARTS` of them refined (multi-start).
        sensor: the encoder (its quantisation bounds the angle's noise level from below).
        log: a line per iteration (None: quiet).

    Returns:
        The result, with its verdict (:attr:`FitResult.failed`, :attr:`FitResult.verdict`):
        a fit whose residual stays above the noise floor, or that did not converge, is
        marked failed and reports no standard errors.

    Raises:
        RecordError, UserError: a record or start the fit cannot use
            (:func:`check_record`), a voltage beyond the supply, an unknown parameter, a
            start outside its bounds, or a start plant that diverges on the record.
    """
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    arm, motor = arm or ArmParams(), motor or MotorParams()
    free = check_free(free)
    vmax = float(np.max(np.abs(record.voltage_v)))
    if vmax > motor.supply_voltage_v * (1 + 1e-9):
        raise UserError(f"{cut(record.source)}: the voltage reaches {vmax:g} V, beyond the "
                        f"supply ({motor.supply_voltage_v:g} V, motor.supply_voltage_v); give "
                        f"the bench's supply in --config")
    if noise is not None:
        for c in ("angle",) + (("current",) if record.has_current else ()):
            if not (c in noise and float(noise[c]) > 0):
                raise UserError(f"the {c} noise level must be given and > 0, got "
                                f"{noise.get(c)!r}")

    def say(text: str) -> None:
        if log:
            log(text)

    coords = Coordinates(free, arm, motor)
    check_record(record, arm, motor, sensor or SensorParams(), physics_dt_s)
    warnings = []
    inertial = [k for k in free if k in INERTIA_PARAMETERS]
    if len(inertial) > 2:
        warnings.append(f"{', '.join(inertial)} are free: a record sets only two numbers of "
                        f"them, the inertia M and the gravity moment G; their values are one "
                        f"of many that give the same M and G (read M and G below)")
        say(f"warning: {warnings[-1]}")
    n = len(free)
    names = ["angle"] + (["current"] if record.has_current else [])
    units = {"angle": "rad", "current": "A"}
    whole = _Problem(record, coords, arm, motor, physics_dt_s, xml_path)
    short = record.duration_s > 2 * PREFIX_S
    first = _Problem(_prefix(record, PREFIX_S), coords, arm, motor, physics_dt_s,
                     xml_path) if short else whole
    x = coords.x0()
    if first.errors(x) is None:
        raise UserError(f"{cut(record.source)}: the start plant diverges on this record; "
                        f"give a start closer to the bench in --config")
    signal_rms = np.array([_rms(d) for d in whole.data])
    say(f"fitting {', '.join(free)} to {record.n_samples} samples over {record.duration_s:g} s "
        f"({' and '.join(names)}); each Jacobian: {2 * n} parameter sets in one plant run")
    floor = 1e-9 * np.maximum(signal_rms, 1e-9)
    if noise is not None:
        sigma, source = np.array([float(noise[c]) for c in names]), "given"
    else:
        sigma, source = record.rest_noise(), "the rest before the excitation"
    sigma = np.maximum(sigma, floor)
    sigma0, source0 = sigma, source
    starts = screen(first, sigma, n_candidates, seed, say, N_STARTS)
    if len(starts) > 1:
        probe = _Problem(_prefix(record, min(PREFIX_S, record.duration_s / 2)), coords, arm,
                         motor, physics_dt_s, xml_path)
        probe.sigma = sigma
        x = refine_starts(probe, starts, say)
        extra_runs = probe.runs
    else:
        x, extra_runs = starts[0], 0

    def descend(x, stages, sigma, source):
        """Rounds of least_squares: on each of ``stages`` (stretches from the start, trf,
        loose: a start for the next), then on the whole record (dogbox), repeated where a
        channel's errors are out of proportion to its weight."""
        evaluations, rnd, result = 0, 0, None
        queue = list(stages) + [whole]
        while queue:
            problem = queue.pop(0)
            rnd += 1
            problem.sigma = sigma
            what = (f"the first {problem.record.duration_s:g} s" if problem is not whole
                    else "the whole record")
            say(f"round {rnd} on {what}, channels weighed by their noise levels ({source}): "
                + ", ".join(f"{c} {s:.3g} {units[c]}"
                            for c, s in zip(names, sigma, strict=True)))
            loose = problem is not whole
            # a stretch: a start for the next, by trf (it copes with a nearly
            # rank-deficient Jacobian, as without current); the whole record: dogbox (fewer
            # evaluations near the minimum in the measurements behind PREFIX_S)
            result = least_squares(problem.residual, x, jac=problem.jacobian,
                                   bounds=(coords.lower, coords.upper),
                                   method="trf" if loose else "dogbox", x_scale=1.0,
                                   ftol=1e-4 if loose else 1e-6, xtol=1e-4 if loose else 1e-6,
                                   gtol=1e-8, max_nfev=max_evaluations // 2 if loose
                                   else max_evaluations,
                                   callback=_progress(problem, coords, names, units, say, t0))
            evaluations += int(result.nfev)
            x = result.x
            # another round: channels whose errors (an estimate of their noise levels) are
            # out of proportion to the weights used
            ratio = whole.channel_rms(x) / sigma
            if (not queue and noise is None and rnd < len(stages) + 3
                    and ratio.max() > MAX_WEIGHT_RATIO * ratio.min()):
                queue.append(whole)
            if noise is None:
                sigma, source = np.maximum(whole.channel_rms(x), floor), "the fit's errors"
        return x, sigma, source, rnd, evaluations, result.status > 0, result

    def floor_cost(xx) -> float:
        """The whole record's cost with each channel over its measured noise level."""
        return float(sum(np.sum((e / m) ** 2)
                         for e, m in zip(whole.errors(xx), measured, strict=True)))

    sensor = sensor or SensorParams()
    quantum = 2 * math.pi / sensor.counts_per_rev if sensor.counts_per_rev else 0.0
    measured = (np.array([float(noise[c]) for c in names]) if noise is not None
                else np.array(_channels_at_rest(record, quantum)[:len(names)]))
    measured = np.maximum(measured, floor)
    limit = 1.0 + NOISE_RATIO_SIGMAS * math.sqrt(0.5 / record.rest() + 0.5 / record.n_samples)
    x_start = x
    x, sigma, source, rnd, evaluations, converged, result = descend(
        x, [first] if short else [], sigma, source)
    above = max(whole.channel_rms(x) / measured) > limit
    horizons = [HORIZON_S * 2**k for k in range(12) if HORIZON_S * 2**k < record.duration_s]
    if above and horizons:
        # continuation: a fit over growing stretches of the record follows a trajectory
        # that the whole record's fit lost (an arm over the top, a chaotic swing)
        say("not at the noise floor: fitting again over growing stretches of the record "
            f"({', '.join(f'{h:g}' for h in horizons)} s, then the whole)")
        stages = [_Problem(_prefix(record, h), coords, arm, motor, physics_dt_s, xml_path)
                  for h in horizons]
        for st in stages:
            st.sigma = sigma0
        x2 = screen(stages[0], sigma0, n_candidates, seed, say)[0] if n_candidates else x_start
        alt = descend(x2, stages, sigma0, source0)
        extra_runs += sum(st.runs for st in stages)
        evaluations += alt[4]
        if floor_cost(alt[0]) < floor_cost(x):
            say("the continuation fits better; its result is kept")
            x, sigma, source, rnd, _, converged, result = alt
        else:
            say("the first fit stays: the continuation fits no better")
    whole.sigma = sigma
    # covariance at the solution, each channel's weight for its residual's colour
    errs = whole.errors(x)
    rho = [min(max(_lag1(e), 0.0), 0.99) for e in errs]
    inflate = np.array([math.sqrt((1 + r) / (1 - r)) for r in rho])
    row = np.repeat(1.0 / inflate, record.n_samples)
    jw = whole.jacobian(x) * row[:, None]
    rw = whole.residual(x) * row
    s2 = float(rw @ rw) / max(len(rw) - n, 1)
    _, sv, vt = np.linalg.svd(jw, full_matrices=False)
    null = sv <= 1e-9 * sv[0]  # directions the record does not change at all
    cov_x = s2 * (vt.T * np.where(null, 0.0, 1.0 / np.maximum(sv, 1e-300) ** 2)) @ vt
    dv = coords.dvalue_dx(x)
    cov = cov_x * np.outer(dv, dv)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    se[np.any(np.abs(vt[null]) > 1e-6, axis=0)] = math.inf
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.nan_to_num(cov / np.outer(se, se))
    np.fill_diagonal(corr, 1.0)
    fitted = dict(zip(free, coords.values(x).tolist(), strict=True))
    fit_arm, fit_motor = with_values(arm, motor, fitted)
    at_bound = [k for j, k in enumerate(free)
                if min(x[j] - coords.lower[j], coords.upper[j] - x[j]) < 1e-6]
    combos = []
    for name, (unit, meaning, f) in COMBINATIONS.items():
        def c_of(xx, f=f):
            return f(*whole.params(xx))

        g = np.empty(n)
        for j in range(n):
            hi, lo = x.copy(), x.copy()
            hi[j], lo[j] = min(x[j] + 1e-6, coords.upper[j]), max(x[j] - 1e-6, coords.lower[j])
            g[j] = (c_of(hi) - c_of(lo)) / (hi[j] - lo[j])
        combos.append({"name": name, "unit": unit, "meaning": meaning, "value": c_of(x),
                       "stderr": math.sqrt(max(float(g @ cov_x @ g), 0.0)),
                       "start": f(arm, motor), "determined": bool(np.any(g != 0))})
    twin = {"angle_rad": errs[0] + record.angle_rad}
    if record.has_current:
        twin["current_a"] = errs[1] + record.current_a
    start_errs = whole.errors(coords.x0())
    datasheet = None
    if start_errs is not None:
        datasheet = {"angle_rad": start_errs[0] + record.angle_rad}
        if record.has_current:
            datasheet["current_a"] = start_errs[1] + record.current_a
    rms = {c: 100 * _rms(e) / s for c, e, s in zip(names, errs, signal_rms, strict=True)}
    start_rms = {c: 100 * _rms(e) / s for c, e, s in
                 zip(names, start_errs or [np.full(1, math.nan)] * len(names), signal_rms,
                     strict=True)}
    # the verdict: the residual against the noise floor measured apart from the fit
    ratio = {c: _rms(e) / m for c, e, m in zip(names, errs, measured, strict=True)}
    above = [c for c in names if ratio[c] > limit]
    shown = ", ".join(f"{c} {ratio[c]:.3g}x" for c in names)
    if above:
        verdict = (f"failed: not at the noise floor: RMS residual {shown} the noise level (at "
                   f"most {limit:.3g}x): the model's structure or a local minimum; the values "
                   f"are not measurements and have no standard errors")
    else:
        verdict = (f"at the noise floor: RMS residual {shown} the noise level (at most "
                   f"{limit:.3g}x)" + ("" if converged else "; not converged"))
    failed = bool(above)
    bounds = {}
    for k in at_bound:
        jj = free.index(k)
        spec, value = coords.specs[jj], fitted[k]
        side = "lower" if x[jj] - coords.lower[jj] < coords.upper[jj] - x[jj] else "upper"
        if value in (spec.low, spec.high):
            bounds[k] = (f"at its {side} bound {value:g} {spec.unit}, the physical limit: the "
                         f"record pushes it beyond what is physical (a friction or loss the "
                         f"model lacks), unless the bench's value is truly {value:g}")
        else:
            bounds[k] = (f"at its {side} bound {value:g} {spec.unit}, the edge of the fit's "
                         f"reach from the start: the start is too far from the bench; give a "
                         f"start nearer in --config")
    if failed:
        se[:] = math.nan
        for c in combos:
            c["stderr"] = math.nan
    for k in at_bound:
        se[free.index(k)] = math.nan  # a bound, not the record, holds it: no error to give
    res = FitResult(free, dict(zip(free, coords.start.tolist(), strict=True)), fitted,
                    dict(zip(free, se.tolist(), strict=True)), corr, at_bound, {}, combos,
                    fit_arm, fit_motor, arm, motor,
                    {c: float(s * f) for c, s, f in zip(names, whole.sigma, inflate,
                                                        strict=True)},
                    rms, start_rms, converged, rnd, evaluations,
                    first.runs + (whole.runs if short else 0) + extra_runs, 0.0, record, twin,
                    datasheet,
                    str(result.message), physics_dt_s,
                    dict(zip(names, measured.tolist(), strict=True)), ratio, limit, failed,
                    verdict, bounds, warnings)
    for j, k in enumerate(free):
        worst = max(((abs(corr[j, i]), free[i]) for i in range(n) if i != j),
                    default=(0.0, ""))
        reasons = []
        if worst[0] > CORRELATION_LIMIT:
            reasons.append(f"|rho| = {worst[0]:.3f} with {worst[1]}")
        if res.rel_error(k) > REL_ERROR_LIMIT:
            reasons.append(f"relative standard error {100 * res.rel_error(k):.2g} %")
        if k in at_bound:
            reasons.append("at its bound")
        if reasons:
            res.not_separable[k] = "; ".join(reasons)
    res.wall_s = time.perf_counter() - t0
    if not converged:
        say(f"warning: least_squares stopped at its limit of {max_evaluations} evaluations "
            f"before converging; the values and errors are those of the last point")
    say(f"done in {res.wall_s:.1f} s ({res.plant_runs} plant runs): RMS angle error "
        f"{rms['angle']:.3g} % of the record's RMS"
        + (f", current {rms['current']:.3g} %" if record.has_current else "")
        + (f"; not separable: {', '.join(res.not_separable)}" if res.not_separable else ""))
    say(f"verdict: {verdict}")
    return res


# -- the report --------------------------------------------------------------------------------
def _g(x: float, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}g}"


def parameter_table(result: FitResult, start_label: str = "datasheet") -> str:
    """The fitted parameters as a markdown table."""
    r = result
    lines = [f"| parameter | symbol | fitted | unit | standard error | relative error | "
             f"{start_label} | separable |", "|---|---|---|---|---|---|---|---|"]
    for k in r.free:
        p = PARAMETERS[k]
        rel = 100 * r.rel_error(k)
        separable = ("no: " + r.not_separable[k] if k in r.not_separable
                     else "not judged: the fit failed" if r.failed else "yes")
        lines.append(f"| {k} | {p.symbol} | {_g(r.fitted[k], 5)} | {p.unit} | "
                     f"{_g(r.stderr[k], 2)} | {_g(rel, 2) + ' %' if math.isfinite(rel) else '-'}"
                     f" | {_g(r.start[k], 4)} | {separable} |")
    return "\n".join(lines)


def report(result: FitResult, start_label: str = "datasheet") -> str:
    """``fit.md``: the parameters, the correlations where parameters are not separable, the
    identifiable combinations and the residuals (tables)."""
    r = result
    channels = "angle and current" if r.record.has_current else \
        "angle only (no current_a column)"
    lines = ["# Plant fitted to a record", "",
             f"Record: {r.record.source or '(in memory)'}: {r.record.n_samples} samples, "
             f"{r.record.duration_s:g} s, {channels}; replayed at "
             f"{r.physics_dt_s * 1e3:g} ms physics steps.", "",
             "## Verdict", "", f"**{r.verdict}**."]
    if r.failed:
        lines += ["", "The fit failed: its twin leaves more than the noise in the residual, so "
                  "either the plant's structure cannot follow this record (a drive, friction "
                  "or limit it lacks, an arm over the top) or the fit stopped in a local "
                  "minimum. The values below are where it stopped, not measurements; "
                  "standard errors would assume a twin at the noise floor and are not "
                  "given."]
    lines += [f"- {k}: {why}" for k, why in r.bounds.items()]
    lines += [f"- warning: {w}" for w in r.warnings]
    lines += ["", "## Parameters", "", parameter_table(r, start_label)]
    if not r.converged:
        lines += ["", "**Not converged**: least_squares stopped at its evaluation limit; the "
                  "values and errors below are those of its last point, not of a minimum."]
    lines += ["", "Standard errors: s^2 (J^T J)^-1 at the solution, each channel's weight "
              "inflated for its residual's lag-1 autocorrelation; they assume the plant's "
              "structure is right. Not separable: |rho| > "
              f"{CORRELATION_LIMIT:g} with another parameter, relative error > "
              f"{100 * REL_ERROR_LIMIT:g} %, or at a bound."]
    if not r.record.has_current:
        lines += ["", "No current in the record: R and Kt reach the angle only through "
                  "Kt/R (torque per volt) and Ke N (back-EMF, Ke = Kt), the viscous b only "
                  "beside the far larger electrical damping; the correlations say which of "
                  "them this record separates."]
    if r.not_separable:
        lines += ["", "## Correlation matrix", "",
                  "| | " + " | ".join(PARAMETERS[k].symbol for k in r.free) + " |",
                  "|---|" + "---|" * len(r.free)]
        for j, k in enumerate(r.free):
            lines.append(f"| {PARAMETERS[k].symbol} | "
                         + " | ".join(f"{r.corr[j, i]:+.3f}" for i in range(len(r.free)))
                         + " |")
    lines += ["", "## Combinations the record determines", "",
              f"| combination | meaning | fitted | unit | standard error | relative error | "
              f"{start_label} |", "|---|---|---|---|---|---|---|"]
    for c in r.combinations:
        if not c["determined"]:
            continue
        rel = c["stderr"] / abs(c["value"]) if c["value"] else math.inf
        lines.append(f"| {c['name']} | {c['meaning']} | {_g(c['value'], 5)} | {c['unit']} | "
                     f"{_g(c['stderr'], 2)} | "
                     f"{_g(100 * rel, 2) + ' %' if math.isfinite(rel) else '-'} | "
                     f"{_g(c['start'], 4)} |")
    lines += ["", "## Residuals", "",
              "| channel | noise level measured | RMS residual / noise level | noise level "
              f"used as weight | RMS residual, fitted twin | RMS residual, {start_label} plant |",
              "|---|---|---|---|---|---|"]
    for c, unit in (("angle", "rad"), ("current", "A")):
        if c in r.rms_pct:
            lines.append(f"| {c} | {_g(r.noise_floor.get(c), 3)} {unit} | "
                         f"{_g(r.noise_ratio.get(c), 3)} | {_g(r.noise[c], 3)} {unit} | "
                         f"{_g(r.rms_pct[c], 3)} % | {_g(r.start_rms_pct[c], 3)} % |")
    lines += ["", "RMS residual in % of the record's RMS of that channel; the twin replays "
              "the record's voltage open loop from rest. The noise level measured: the "
              "channel's spread in the rest before the excitation (the angle's at least the "
              "encoder's quantisation noise), or as given; a twin at the noise floor leaves "
              f"at most {_g(r.noise_limit, 3)} x it (the rest's samples estimate it to "
              "1/sqrt(2 n)).", "",
              f"least_squares: {r.evaluations} evaluations in {r.rounds} round(s), "
              f"{r.plant_runs} plant "
              f"runs, {r.wall_s:.1f} s; {r.message}", ""]
    return "\n".join(lines)


def plot(result: FitResult, path: Path | str, start_label: str = "datasheet") -> None:
    """``fit.png``: the record, the fitted twin and the start plant; the residuals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from armsim.io import atomic_savefig

    r, rec = result, result.record
    t = rec.time_s
    rows = 4 if rec.has_current else 2
    fig, axes = plt.subplots(rows, 1, figsize=(10, 2.3 * rows + 0.6), sharex=True)
    signals = [("angle_rad", "angle", "rad")] + ([("current_a", "current", "A")]
                                                 if rec.has_current else [])
    for k, (key, name, unit) in enumerate(signals):
        measured, ax = getattr(rec, key), axes[2 * k]
        ax.plot(t, measured, color="0.5", lw=1.2, label="record")
        ax.plot(t, r.twin[key], "C0", lw=0.8, label="fitted twin")
        if r.datasheet is not None:
            ax.plot(t, r.datasheet[key], "C3--", lw=0.8, label=f"{start_label} plant")
        ax.set_ylabel(f"{name} ({unit})")
        axes[2 * k + 1].plot(t, measured - r.twin[key], "C0", lw=0.6, label="record - twin")
        axes[2 * k + 1].set_ylabel(f"{name} residual ({unit})")
        for a in axes[2 * k:2 * k + 2]:
            a.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(f"fit to {Path(rec.source).name or 'record'}: RMS angle residual "
                      f"{r.rms_pct['angle']:.2g} % of the record's"
                      + (" (FAILED: not at the noise floor)" if r.failed else ""))
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=100)
    plt.close(fig)
