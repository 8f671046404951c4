"""The configuration of one experiment: typed, frozen, checked in one place.

:class:`ExperimentConfig` holds the plant's parameter dataclasses (``armsim.params``), the
reference (a tagged union: ``{"kind": "step" | "random_steps" | "csv", ...}``), payload
events, faults (each a tagged fault dataclass of ``armsim.faults``), the controller's name and
its options. :func:`parse` turns JSON-shaped data into it by the type annotations of the
dataclasses, so every field is checked the same way and every error is one
:class:`ConfigError` whose message names the field (``motor.gear_ratio``, ``faults[1]``) and
what is allowed. Cross-field rules (every event inside the run, a sag within the supply) are
checked when the config is made, so an ``ExperimentConfig`` is always valid; change one with
``dataclasses.replace``.
"""

from __future__ import annotations

import math
import types
import typing
from dataclasses import MISSING, dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any

from armsim.errors import MAX_TEXT, UserError, cut, short  # noqa: F401 (the API)
from armsim.faults import Fault, Faults, PayloadChange
from armsim.io import MAX_JSON_BYTES
from armsim.io import read_json as _read_json
from armsim.params import (
    ArmParams,
    MotorParams,
    SensorParams,
    SimConfig,
    check_flexible_step,
)
from armsim.reference_model import ReferenceModel
from armsim.references import Reference, StepReference

MAX_CONFIG_BYTES = MAX_JSON_BYTES


class ConfigError(UserError):
    """A configuration value that is missing, of the wrong type or out of range; the message
    names the field."""


@dataclass(frozen=True)
class ExperimentConfig:
    """Everything that defines one run (``from_file`` reads a JSON object of this shape, any
    subset of keys; flags of the scripts override it).

    Attributes:
        controller: a registered name (``pid``, ``voltage``, ``ann``, ...) or an entry point
            ``"package.module:Class"`` / ``"file.py:Class"`` (``controllers.registry``; checked
            with its options where the controller is built).
        options: the controller's own settings, keyword arguments of its constructor
            (e.g. ``{"kp": 30.0}`` for pid, ``{"volts": 6}`` for voltage, ``{"checkpoint":
            "my.json"}`` for ann).
        arm, motor, sensor, sim: the plant and the time stepping (``armsim.params``).
        reference: the reference angle signal.
        payload_events: ``(time_s, payload_kg)`` pairs during the run.
        faults: plant faults (``armsim.faults``).
        reference_model: the model ReferenceModelMSE is measured against; None: the
            controller's own (the ANN's checkpoint), else wn = 3 rad/s, zeta = 1.
        model_xml: MJCF scene; None: arm_models/scene.xml.
    """

    controller: str = "pid"
    options: dict[str, Any] = field(default_factory=dict)
    arm: ArmParams = field(default_factory=ArmParams)
    motor: MotorParams = field(default_factory=MotorParams)
    sensor: SensorParams = field(default_factory=SensorParams)
    sim: SimConfig = field(default_factory=SimConfig)
    reference: Reference = field(default_factory=StepReference)
    payload_events: tuple[tuple[float, float], ...] = ()
    faults: tuple[Fault, ...] = ()
    reference_model: ReferenceModel | None = None
    model_xml: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "options", dict(self.options))
        object.__setattr__(self, "payload_events", tuple(
            (float(t), float(kg)) for t, kg in self.payload_events))
        object.__setattr__(self, "faults", tuple(self.faults))
        duration = self.sim.duration_s
        for t, kg in self.payload_events:
            PayloadChange(t, kg)  # checks the values
            if not t < duration:
                raise ConfigError(f"payload change at {t:g} s is not inside the run "
                                  f"[0, {duration:g}) s")
        ref = self.reference
        if isinstance(ref, StepReference) and not ref.time_s < duration:
            raise ConfigError(f"the reference step at {ref.time_s:g} s is not inside the run "
                              f"[0, {duration:g}) s: nothing would be measured")
        try:
            self.all_faults.schedule(2, duration / 2, 1, self.motor.supply_voltage_v)
        except UserError as exc:
            raise ConfigError(f"faults: {exc}") from None
        try:  # the plant's checks of the sensor delay and the flexible joint, named here
            self.sensor.delay_steps(self.sim.physics_dt_s)
            check_flexible_step(self.arm, self.motor, self.sim.physics_dt_s)
        except UserError as exc:
            raise ConfigError(str(exc)) from None

    @property
    def all_faults(self) -> Faults:
        """The faults with the payload events as payload changes (what the plant runs)."""
        return Faults(self.faults + tuple(PayloadChange(t, kg) for t, kg in self.payload_events))

    def with_(self, **changes) -> ExperimentConfig:
        """A copy with fields changed (checked again); nested dataclasses may be given as
        dicts of the fields to change, e.g. ``with_(sim={"duration_s": 5})``."""
        current = {f.name: getattr(self, f.name) for f in fields(self)}
        for key, value in changes.items():
            if key not in current:
                raise ConfigError(f"unknown config key {key!r}")
            if isinstance(value, dict) and is_dataclass(current[key]):
                value = replace(current[key], **value)
            current[key] = value
        try:
            return ExperimentConfig(**current)
        except (TypeError, ValueError) as exc:
            if isinstance(exc, ConfigError):
                raise
            raise ConfigError(str(exc)) from None

    def to_dict(self) -> dict:
        """The JSON form (``from_dict(to_dict())`` gives the same config)."""
        return {"controller": self.controller, "options": dict(self.options),
                "arm": self.arm.to_dict(), "motor": self.motor.to_dict(),
                "sensor": self.sensor.to_dict(), "sim": self.sim.to_dict(),
                "reference": self.reference.describe(),
                "payload_events": [list(e) for e in self.payload_events],
                "faults": Faults(self.faults).to_list(),
                "reference_model": None if self.reference_model is None
                else self.reference_model.to_dict(),
                "model_xml": self.model_xml}

    @classmethod
    def from_dict(cls, d) -> ExperimentConfig:
        """A config from JSON-shaped data (any subset of keys).

        Raises:
            ConfigError: an unknown key, a value of the wrong type or out of range.
        """
        return parse(cls, d)

    @classmethod
    def from_file(cls, path: Path | str) -> ExperimentConfig:
        """A config from a JSON file; duplicate keys, huge or deeply nested files refused, and
        a controller that names code (:func:`refuse_code`)."""
        data = read_json(path)
        try:
            if isinstance(data, dict) and isinstance(data.get("controller"), str):
                refuse_code(data["controller"], "\"controller\"")
            return cls.from_dict(data)
        except ConfigError as exc:
            raise ConfigError(f"{cut(path)}: {exc}") from None


COMPILED_PREFIX = "c:"  # c:NAME: a registered controller compiled from its generated C


def names_code(controller: str) -> bool:
    """Whether a controller choice names code to load: an entry point ``module:Attr`` or
    ``file.py:Attr`` (``c:NAME`` is the registered ``NAME`` compiled)."""
    name = controller[len(COMPILED_PREFIX):] if controller.startswith(COMPILED_PREFIX) \
        else controller
    return ":" in name


def refuse_code(controller: str, where: str) -> None:
    """The one check that a data file (a ``--config``, a gains file) names no code: a file a
    user downloads and shares is data; only the command line (or an installed entry point,
    registered under its name) loads code. Nothing is imported before it.

    Raises:
        ConfigError: ``controller`` names code, naming the flag that would load it.
    """
    if names_code(controller):
        raise ConfigError(f"{where} {short(controller)} names code to load; a data file may "
                          f"only name a registered controller (code loads from the command line "
                          f"only: --controller {cut(controller, 80)}, or --controllers in a "
                          f"comparison)")


def read_json(path: Path | str):
    """A JSON config file's value; every problem is one ConfigError naming the file
    (``armsim.io.read_json``: duplicate keys, huge or deeply nested files refused)."""
    return _read_json(path, ConfigError, what="config file")


# -- the one validator ------------------------------------------------------------------------
def _label(where: str) -> str:
    return f"'{where}'" if where else "the config"


def _join(where: str, key) -> str:
    return f"{where}.{key}" if where else str(key)


def parse(tp, value, where: str = ""):
    """``value`` (JSON-shaped) as the annotated type ``tp``; raises ConfigError naming the
    field ``where`` (a dotted path, empty for the whole config). Handles numbers, strings,
    booleans, None, tuples, dicts, dataclasses (by their fields' annotations, then their own
    checks) and tagged unions of dataclasses (by the ``kind`` key)."""
    if tp is Any:
        return value
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None:
            if type(None) in args:
                return None
            raise ConfigError(f"{_label(where)} must not be null")
        options = [a for a in args if a is not type(None)]
        tagged = [a for a in options if is_dataclass(a) and isinstance(getattr(a, "kind", None),
                                                                         str)]
        if tagged:
            return _tagged(tagged, value, where)
        if len(options) == 1:
            return parse(options[0], value, where)
        for a in options:
            try:
                return parse(a, value, where)
            except ConfigError:
                continue
        raise ConfigError(f"{_label(where)} must be one of {', '.join(_name(a) for a in options)}, "
                          f"got {short(value)}")
    if tp is float:
        if not (isinstance(value, int | float) and not isinstance(value, bool)):
            raise ConfigError(f"{_label(where)} must be a number, got {short(value)}")
        try:
            number = float(value)
        except OverflowError:
            number = math.inf
        if not math.isfinite(number):
            raise ConfigError(f"{_label(where)} must be a finite number, got {short(value)}")
        return number
    if tp is int:
        if not (isinstance(value, int) and not isinstance(value, bool)):
            raise ConfigError(f"{_label(where)} must be an integer, got {short(value)}")
        if abs(value) >= 2**63:
            raise ConfigError(f"{_label(where)} must be an integer below 2^63, got {short(value)}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{_label(where)} must be true or false, got {short(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{_label(where)} must be a string, got {short(value)}")
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{_label(where)} must be a list, got {short(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(parse(args[0], v, f"{where}[{k}]") for k, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{_label(where)} must be a list of {len(args)} values, got "
                              f"{short(value)}")
        return tuple(parse(a, v, f"{where}[{k}]") for k, (a, v) in enumerate(zip(args, value,
                                                                                 strict=True)))
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{_label(where)} must be an object, got {short(value)}")
        return {str(k): parse(args[1] if args else Any, v, _join(where, k))
                for k, v in value.items()}
    if is_dataclass(tp):
        return _dataclass(tp, value, where)
    raise TypeError(f"parse: unsupported annotation {tp!r} at {where}")


def _name(tp) -> str:
    return getattr(tp, "kind", None) or getattr(tp, "__name__", str(tp))


def _tagged(options: list, value, where: str):
    kinds = {a.kind: a for a in options}
    if not isinstance(value, dict):
        raise ConfigError(f"{_label(where)} must be an object with a 'kind' "
                          f"({', '.join(kinds)}), got {short(value)}")
    kind = value.get("kind")
    if kind not in kinds:
        raise ConfigError(f"{_label(where)}: unknown kind {short(kind)}; allowed: "
                          f"{', '.join(kinds)}")
    return _dataclass(kinds[kind], {k: v for k, v in value.items() if k != "kind"}, where)


def _dataclass(cls, value, where: str):
    if not isinstance(value, dict):
        raise ConfigError(f"{_label(where)} must be an object of fields, got {short(value)}")
    hints = typing.get_type_hints(cls)
    known = [f for f in fields(cls) if f.init]
    names = [f.name for f in known]
    unknown = [k for k in value if k not in names]
    if unknown:
        listed = ", ".join(short(k) for k in unknown)
        raise ConfigError(f"{_label(where)}: unknown key(s) {listed}; allowed: "
                          f"{', '.join(names)}")
    kwargs = {}
    for f in known:
        if f.name in value:
            kwargs[f.name] = parse(hints[f.name], value[f.name], _join(where, f.name))
        elif f.default is MISSING and f.default_factory is MISSING:
            raise ConfigError(f"{_label(where)}: missing {f.name!r}")
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (UserError, ValueError, TypeError) as exc:
        raise ConfigError(f"{_label(where)}: {exc}") from None
