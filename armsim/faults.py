"""Plant fault scenarios: sensor noise bursts, encoder dropouts, supply sags, torque impulses
and sudden payload changes, switched on for one episode by ``Plant.reset(faults=...)`` or
``Plant.run(..., faults=...)``.

Each fault is a small frozen dataclass with SI units in its field names, validated on
construction; :class:`Faults` holds a list of them. Windows are half-open, ``[start_s,
start_s + duration_s)``, and take effect at the first physics step (or control sample, for
the sensor faults) at or after their start, like payload events. Before the run the faults
are turned into per-step arrays (:meth:`Faults.schedule`), so the simulation loop only
indexes arrays and the loop without faults is untouched.

=================== ============================================ ==============================
fault (``kind``)    what changes                                 fields (SI units)
=================== ============================================ ==============================
``sensor_noise``    extra Gaussian noise on the measured angle   start_s, duration_s, std_rad
``encoder_dropout`` readings dropped: the controller sees the    start_s, duration_s,
                    last good one, or a frozen ``stuck_at_rad``  stuck_at_rad (optional)
``supply_sag``      the drive's supply drops to ``voltage_v``    start_s, duration_s, voltage_v
``torque_impulse``  external joint torque (``qfrc_applied``)     start_s, duration_s, torque_nm
``payload_change``  the tip mass becomes ``payload_kg``          time_s, payload_kg
=================== ============================================ ==============================

Overlapping windows combine: noise adds, dropouts join (the later one's stuck value wins),
the lowest sag wins, torques add.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import ClassVar

import numpy as np

from armsim.params import ParamError, _check
from armsim.quantity import PAYLOAD_MASS

MAX_TIME_S = 1e5  # as SimConfig.duration_s


def _window(kind: str, start_s: float, duration_s: float) -> None:
    _check(f"{kind} start_s", start_s, low_open=False, high=MAX_TIME_S)
    _check(f"{kind} duration_s", duration_s, high=MAX_TIME_S)


@dataclass(frozen=True)
class SensorNoise:
    """Extra zero-mean Gaussian noise (std ``std_rad``) on the measured angle in the window."""

    start_s: float
    duration_s: float
    std_rad: float
    kind: ClassVar[str] = "sensor_noise"

    def __post_init__(self) -> None:
        _window(self.kind, self.start_s, self.duration_s)
        _check("sensor_noise std_rad", self.std_rad, high=1.0)


@dataclass(frozen=True)
class EncoderDropout:
    """Readings dropped in the window: the controller sees the last reading before it (a
    dropout from t = 0 holds the first reading), or ``stuck_at_rad`` if given (a frozen
    counter reporting a fixed angle)."""

    start_s: float
    duration_s: float
    stuck_at_rad: float | None = None
    kind: ClassVar[str] = "encoder_dropout"

    def __post_init__(self) -> None:
        _window(self.kind, self.start_s, self.duration_s)
        if self.stuck_at_rad is not None:
            _check("encoder_dropout stuck_at_rad", self.stuck_at_rad, low=-math.pi,
                   low_open=False, high=math.pi)


@dataclass(frozen=True)
class SupplySag:
    """The supply drops to ``voltage_v`` (0 allowed: a dead supply) in the window."""

    start_s: float
    duration_s: float
    voltage_v: float
    kind: ClassVar[str] = "supply_sag"

    def __post_init__(self) -> None:
        _window(self.kind, self.start_s, self.duration_s)
        _check("supply_sag voltage_v", self.voltage_v, low_open=False, high=1000.0)


@dataclass(frozen=True)
class TorqueImpulse:
    """An external torque ``torque_nm`` about the hinge (positive raises the arm) in the
    window; its angular impulse is ``torque_nm * duration_s``. It acts on the link: with a
    flexible joint, on the link side of the spring (both hinges' ``qfrc_applied``)."""

    start_s: float
    duration_s: float
    torque_nm: float
    kind: ClassVar[str] = "torque_impulse"

    def __post_init__(self) -> None:
        _window(self.kind, self.start_s, self.duration_s)
        _check("torque_impulse torque_nm", self.torque_nm, low=-1e4, low_open=False, high=1e4)


@dataclass(frozen=True)
class PayloadChange:
    """The payload becomes ``payload_kg`` at ``time_s`` (as ``Plant.run``'s payload_events)."""

    time_s: float
    payload_kg: float
    kind: ClassVar[str] = "payload_change"

    def __post_init__(self) -> None:
        _check("payload_change time_s", self.time_s, low_open=False, high=MAX_TIME_S)
        _check("payload_change payload_kg", self.payload_kg, low_open=False,
               high=PAYLOAD_MASS.high)


FAULT_TYPES = {c.kind: c for c in (SensorNoise, EncoderDropout, SupplySag, TorqueImpulse,
                                   PayloadChange)}
Fault = SensorNoise | EncoderDropout | SupplySag | TorqueImpulse | PayloadChange


def fault_from_dict(d: dict) -> Fault:
    """A fault from ``{"kind": ..., field: value, ...}`` (the form :meth:`Faults.to_list`
    writes and config files use)."""
    if not isinstance(d, dict):
        raise ParamError(f"a fault must be an object with a 'kind', got {d!r}")
    d = dict(d)
    kind = d.pop("kind", None)
    cls = FAULT_TYPES.get(kind)  # type: ignore[arg-type]
    if cls is None:
        raise ParamError(f"unknown fault kind {kind!r}; allowed: {', '.join(FAULT_TYPES)}")
    names = [f.name for f in fields(cls)]
    unknown = sorted(set(d) - set(names))
    missing = [n for n in names if n not in d and n != "stuck_at_rad"]
    problems = ([f"unknown field(s) {', '.join(unknown)}"] if unknown else []) + \
        ([f"missing field(s) {', '.join(missing)}"] if missing else [])
    if problems:
        raise ParamError(f"fault {kind}: {'; '.join(problems)}; fields: {', '.join(names)}")
    return cls(**d)


@dataclass(frozen=True)
class FaultSchedule:
    """Per-step arrays for one run (built by :meth:`Faults.schedule`).

    Attributes:
        noise_rad: extra measurement noise per control sample (rad).
        fresh: per control sample, False where the reading is dropped.
        stuck_rad: per control sample, the frozen reading where dropped (NaN: hold the last).
        supply_v: supply voltage per physics step (V).
        torque_nm: external joint torque per physics step (N*m).
        payload_events: ``(time_s, payload_kg)`` of the payload changes.
    """

    noise_rad: np.ndarray
    fresh: np.ndarray
    stuck_rad: np.ndarray
    supply_v: np.ndarray
    torque_nm: np.ndarray
    payload_events: tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class Faults:
    """The faults of one run (empty: none). ``Faults.from_list`` reads a config's list."""

    events: tuple[Fault, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "events", tuple(self.events))
        for e in self.events:
            if not isinstance(e, tuple(FAULT_TYPES.values())):
                raise ParamError(f"not a fault: {e!r}; allowed kinds: {', '.join(FAULT_TYPES)}")

    def __bool__(self) -> bool:
        return bool(self.events)

    def __add__(self, other: Faults) -> Faults:
        return Faults(self.events + other.events)

    @classmethod
    def from_list(cls, items) -> Faults:
        if isinstance(items, Faults):
            return items
        if not isinstance(items, list | tuple):
            raise ParamError(f"faults must be a list of fault objects, got {items!r}")
        return cls(tuple(fault_from_dict(d) for d in items))

    def to_list(self) -> list[dict]:
        return [{"kind": e.kind, **asdict(e)} for e in self.events]

    def check_within(self, duration_s: float) -> None:
        """Every fault must start inside the run ``[0, duration_s)``."""
        for e in self.events:
            t = e.time_s if isinstance(e, PayloadChange) else e.start_s
            if not t < duration_s:
                raise ParamError(f"{e.kind} at {t:g} s starts after the run ends "
                                 f"({duration_s:g} s)")

    def window(self) -> tuple[float, float] | None:
        """(first start, last end) of all faults, s; None without faults."""
        if not self.events:
            return None
        starts = [getattr(e, "start_s", getattr(e, "time_s", 0.0)) for e in self.events]
        ends = [e.time_s if isinstance(e, PayloadChange) else e.start_s + e.duration_s
                for e in self.events]
        return min(starts), max(ends)

    def schedule(self, n_steps: int, physics_dt_s: float, steps_per_control: int,
                 supply_voltage_v: float, seed: int = 0) -> FaultSchedule:
        """Per-step arrays for a run of ``n_steps`` physics steps.

        Raises:
            ParamError: a fault starts after the run, or a sag above the nominal supply.
        """
        dt, spc = physics_dt_s, steps_per_control
        self.check_within(n_steps * dt)
        # control samples at steps 0, spc, 2 spc, ... and one at the end (the last state)
        n_ctrl = (n_steps + spc - 1) // spc + 1
        sample_step = np.minimum(np.arange(n_ctrl) * spc, n_steps)
        noise = np.zeros(n_ctrl)
        fresh = np.ones(n_ctrl, dtype=bool)
        stuck = np.full(n_ctrl, math.nan)
        supply = np.full(n_steps, float(supply_voltage_v))
        torque = np.zeros(n_steps)
        payload = []
        # its own stream, so a fault never changes the baseline sensor noise of the same seed
        rng = np.random.default_rng([seed, 0xFA17])

        def steps(e) -> tuple[int, int]:
            return round(e.start_s / dt), round((e.start_s + e.duration_s) / dt)

        for e in self.events:
            if isinstance(e, PayloadChange):
                payload.append((e.time_s, e.payload_kg))
                continue
            a, b = steps(e)
            if isinstance(e, SupplySag):
                if e.voltage_v > supply_voltage_v:
                    raise ParamError(f"supply_sag voltage_v {e.voltage_v:g} V is above the "
                                     f"supply ({supply_voltage_v:g} V); a sag must be in "
                                     f"[0, {supply_voltage_v:g}] V")
                supply[a:b] = np.minimum(supply[a:b], e.voltage_v)
            elif isinstance(e, TorqueImpulse):
                torque[a:b] += e.torque_nm
            else:
                sel = (sample_step >= a) & (sample_step < b)
                if isinstance(e, SensorNoise):
                    noise[sel] += rng.normal(0.0, e.std_rad, int(sel.sum()))
                else:
                    fresh[sel] = False
                    stuck[sel] = math.nan if e.stuck_at_rad is None else e.stuck_at_rad
        return FaultSchedule(noise, fresh, stuck, supply, torque, tuple(payload))


def parse_fault_flag(kind: str, text: str) -> Fault:
    """A fault from its command-line form (see :data:`FLAG_FORMS`); raises ParamError."""
    form, names = FLAG_FORMS[kind]
    parts = text.split(":")
    if kind == "encoder_dropout" and len(parts) == 2:
        names = names[:2]
    if len(parts) != len(names):
        raise ParamError(f"expected {form}, got {text!r}")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ParamError(f"expected {form} (numbers), got {text!r}") from None
    return FAULT_TYPES[kind](**dict(zip(names, values, strict=True)))


# command-line forms: the flag value and the fields it fills, in order
FLAG_FORMS = {
    "sensor_noise": ("T:DUR:STD (s, s, rad)", ("start_s", "duration_s", "std_rad")),
    "encoder_dropout": ("T:DUR or T:DUR:RAD (s, s, stuck reading in rad)",
                        ("start_s", "duration_s", "stuck_at_rad")),
    "supply_sag": ("T:DUR:V (s, s, volts)", ("start_s", "duration_s", "voltage_v")),
    "torque_impulse": ("T:DUR:NM (s, s, N*m)", ("start_s", "duration_s", "torque_nm")),
}
