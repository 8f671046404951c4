"""Every configurable quantity declared once: its help, unit and bounds in the metadata of
its dataclass field (:func:`declare`), or as a shared :class:`Quantity` (the payload, a
seed). From that one declaration come the dataclass's own range check (:func:`check`, called
in ``__post_init__``), the command-line flags (``armsim.experiments.cli.add_flag``) and the
generated docs tables (:func:`table`).

    @dataclass(frozen=True)
    class TrainConfig:
        epochs: int = declare(100, help="Adam epochs", bounds=(0, 100_000))

        def __post_init__(self):
            check(self, "neural training")
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field, fields, replace

from armsim.errors import UserError, short


@dataclass(frozen=True)
class Quantity:
    """A configurable number: what it is, its SI unit ("" for a count or a ratio) and its
    bounds (``low`` excluded when ``low_open``); ``integer``: whole numbers only. A tuple
    value is checked element by element."""

    help: str
    unit: str = ""
    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    integer: bool = False

    @property
    def bounds_text(self) -> str:
        def fmt(v):
            return str(int(v)) if self.integer and math.isfinite(v) else f"{v:g}"

        return f"{'(' if self.low_open else '['}{fmt(self.low)}, {fmt(self.high)}]"

    def problem(self, value) -> str | None:
        """Why ``value`` is not this quantity (one element of a tuple), or None."""
        if self.integer:
            ok = isinstance(value, int) and not isinstance(value, bool)
        else:
            try:
                ok = isinstance(value, int | float) and not isinstance(value, bool) \
                    and math.isfinite(value)
            except OverflowError:
                ok = False
        if ok:
            ok = (value > self.low if self.low_open else value >= self.low) \
                and value <= self.high
        if ok:
            return None
        what = "an integer" if self.integer else "a number"
        return f"must be {what} in {self.bounds_text}, got {short(value)}"

    def with_(self, **changes) -> Quantity:
        return replace(self, **changes)


SEED = Quantity("seed", integer=True, low=0, high=2**32 - 1)
# The heaviest tip payload any part of the project takes (plant, configs, faults, flags).
PAYLOAD_MASS = Quantity("tip payload", "kg", 0.0, 100.0)


def declare(default=MISSING, *, help: str = "", unit: str = "", bounds=(-math.inf, math.inf),
            low_open: bool = False, integer: bool | None = None, quantity: Quantity | None = None,
            default_factory=MISSING):
    """A dataclass field with its :class:`Quantity` in ``metadata["quantity"]`` (given, or
    made from ``help``, ``unit``, ``bounds``, ``low_open``; ``integer`` defaults to whether
    the default, or its first element, is an int)."""
    if quantity is None:
        if integer is None:
            sample = default[0] if isinstance(default, tuple) and default else default
            integer = isinstance(sample, int) and not isinstance(sample, bool)
        quantity = Quantity(help, unit, float(bounds[0]), float(bounds[1]), low_open, integer)
    return field(default=default, default_factory=default_factory,
                 metadata={"quantity": quantity})


def declared(cls) -> dict[str, Quantity]:
    """The declared fields of a dataclass (or of an instance's class), in order."""
    return {f.name: f.metadata["quantity"] for f in fields(cls) if "quantity" in f.metadata}


def quantity_of(cls, name: str) -> Quantity:
    return declared(cls)[name]


def default_of(cls, name: str):
    f = next(f for f in fields(cls) if f.name == name)
    return f.default_factory() if f.default is MISSING else f.default


def check(obj, what: str = "", error: type[UserError] | None = None,
          coerce: bool = False) -> None:
    """Each declared field of ``obj`` within its bounds (a tuple's elements each); else
    ``error`` (default ``ParamError``): ``WHAT: NAME must be ... in [LO, HI], got V``.
    ``coerce``: store a non-integer number as a float."""
    if error is None:
        from armsim.params import ParamError as error
    prefix = f"{what}: " if what else ""
    for name, q in declared(obj).items():
        value = getattr(obj, name)
        items = value if isinstance(value, tuple | list) else (value,)
        for v in items:
            problem = q.problem(v)
            if problem:
                raise error(f"{prefix}{name} {problem}")
        if coerce and not q.integer and not isinstance(value, tuple | list):
            object.__setattr__(obj, name, float(value))


def table(cls, names=None) -> str:
    """A markdown table of the declared fields of ``cls`` (``names``: these, in this order):
    name, default, unit, allowed, meaning."""
    qs = declared(cls)
    rows = ["| option | default | unit | allowed | meaning |", "|---|---|---|---|---|"]
    for name in names or qs:
        q, d = qs[name], default_of(cls, name)
        shown = ", ".join(f"{v:g}" for v in d) if isinstance(d, tuple) else (
            str(d) if isinstance(d, bool | int) else f"{d:g}")
        rows.append(f"| `{name}` | {shown} | {q.unit or '-'} | {q.bounds_text} | {q.help} |")
    return "\n".join(rows)
