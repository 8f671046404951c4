"""Reference angle signals: a step, seeded random steps, and a CSV file.

Each is a frozen dataclass tagged by its ``kind`` (the config's ``"reference": {"kind":
"step", ...}``), with ``sample(t_s)`` giving the angle (rad) at each time and ``describe()``
its settings.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np

from armsim.errors import UserError, cut
from armsim.io import input_file
from armsim.params import ParamError, _check

MAX_CSV_BYTES = 200_000_000  # a reference of 1e7 rows is about 200 MB


class ReferenceFileError(UserError):
    """A reference CSV that cannot be used (the message names the file and the problem)."""


@dataclass(frozen=True)
class StepReference:
    """``initial_rad`` until ``time_s``, then ``final_rad``."""

    initial_rad: float = 0.0
    final_rad: float = 0.5
    time_s: float = 0.5
    kind: ClassVar[str] = "step"

    def __post_init__(self) -> None:
        for name in ("initial_rad", "final_rad"):
            _check(name, getattr(self, name), low=-math.pi, low_open=False, high=math.pi)
        _check("step time_s", self.time_s, low_open=False, high=1e5)

    def sample(self, t_s: np.ndarray) -> np.ndarray:
        return np.where(np.asarray(t_s) >= self.time_s, self.final_rad, self.initial_rad)

    def describe(self) -> dict:
        return {"kind": "step", "initial_rad": self.initial_rad, "final_rad": self.final_rad,
                "time_s": self.time_s}


@dataclass(frozen=True)
class RandomStepsReference:
    """Random levels, uniform in [low_rad, high_rad], each held for a random interval.

    Like the study's (and MATLAB's model-reference example's) random steps held for 0.1-2 s;
    here held for [min_hold_s, max_hold_s]. The first level is ``initial_rad`` for the first
    hold. The same seed gives the same signal. The defaults, levels in +-0.7 rad held 1-3 s,
    are the project's random steps: the scoreboard's and the tuner's
    (``armsim.training.cases.suite_reference``), the eval commands' and the Gymnasium task's.
    """

    seed: int = 0
    low_rad: float = -0.7
    high_rad: float = 0.7
    min_hold_s: float = 1.0
    max_hold_s: float = 3.0
    initial_rad: float = 0.0
    kind: ClassVar[str] = "random_steps"

    def __post_init__(self) -> None:
        if not (isinstance(self.seed, int) and not isinstance(self.seed, bool)
                and 0 <= self.seed < 2**63):
            raise ParamError(f"random steps seed must be an integer >= 0, got {self.seed!r}")
        for name in ("low_rad", "high_rad", "initial_rad"):
            _check(name, getattr(self, name), low=-math.pi, low_open=False, high=math.pi)
        if self.low_rad >= self.high_rad:
            raise ParamError(f"random steps need low_rad < high_rad, got {self.low_rad} and "
                             f"{self.high_rad}")
        _check("min_hold_s", self.min_hold_s, high=1e4)
        _check("max_hold_s", self.max_hold_s, low=self.min_hold_s, low_open=False, high=1e4)

    def levels(self, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Switching times (s, starting at 0) and the level held from each."""
        rng = np.random.default_rng(self.seed)
        times, values, t = [0.0], [self.initial_rad], 0.0
        while True:
            t += rng.uniform(self.min_hold_s, self.max_hold_s)
            if t >= duration_s:
                break
            times.append(t)
            values.append(rng.uniform(self.low_rad, self.high_rad))
        return np.array(times), np.array(values)

    def sample(self, t_s: np.ndarray) -> np.ndarray:
        t_s = np.asarray(t_s, dtype=float)
        end = float(t_s.max()) + 1e-9 if t_s.size else 0.0
        times, values = self.levels(end)
        return values[np.searchsorted(times, t_s, side="right") - 1]

    def describe(self) -> dict:
        return {"kind": "random_steps", "seed": self.seed, "low_rad": self.low_rad,
                "high_rad": self.high_rad, "min_hold_s": self.min_hold_s,
                "max_hold_s": self.max_hold_s, "initial_rad": self.initial_rad}


@dataclass(frozen=True)
class CsvReference:
    """Reference from a CSV with columns ``time_s,reference_rad`` (linear in between, held
    at the ends). Times must be finite and strictly increasing; angles finite, within +-pi.
    The file is read (and checked) when the object is made.
    """

    path: str
    times_s: np.ndarray = field(init=False, repr=False, compare=False)
    values_rad: np.ndarray = field(init=False, repr=False, compare=False)
    kind: ClassVar[str] = "csv"

    def __post_init__(self) -> None:
        if not (isinstance(self.path, str | Path) and str(self.path)):
            raise ParamError(f"a csv reference needs a 'path' (a string), got {self.path!r}")
        times, values = self._read(Path(self.path))
        object.__setattr__(self, "times_s", times)
        object.__setattr__(self, "values_rad", values)

    @staticmethod
    def _read(path: Path) -> tuple[np.ndarray, np.ndarray]:
        def fail(msg: str) -> ReferenceFileError:
            return ReferenceFileError(f"{cut(path)}: {msg}")

        input_file(path, "reference file", ReferenceFileError, MAX_CSV_BYTES)
        try:  # utf-8-sig: a byte-order mark (spreadsheets write one) is not part of the header
            with path.open(newline="", encoding="utf-8-sig") as fh:
                rows = list(csv.reader(fh))
        except (OSError, UnicodeDecodeError) as exc:
            raise fail(f"cannot read: {getattr(exc, 'strerror', None) or exc}") from None
        except csv.Error as exc:  # e.g. a field longer than the csv module's limit
            raise fail(f"not a CSV table: {cut(exc, 100)}") from None
        if not rows:
            raise fail("empty file; expected a header 'time_s,reference_rad'")
        header = [h.strip() for h in rows[0]]
        for col in ("time_s", "reference_rad"):
            if col not in header:
                raise fail(f"missing column '{col}'; the header must name time_s and "
                           f"reference_rad (found: {cut(','.join(header), 100)})")
        it, ir = header.index("time_s"), header.index("reference_rad")
        t, r = [], []
        for line_no, row in enumerate(rows[1:], start=2):
            if not row or all(not c.strip() for c in row):
                continue
            try:
                tv, rv = float(row[it]), float(row[ir])
            except (ValueError, IndexError):
                raise fail(f"line {line_no}: not a number: {cut(','.join(row), 100)}") from None
            if not (math.isfinite(tv) and math.isfinite(rv)):
                raise fail(f"line {line_no}: NaN or infinite value: {cut(','.join(row), 100)}")
            if abs(rv) > math.pi:
                raise fail(f"line {line_no}: reference {rv} rad is outside [-pi, pi]")
            t.append(tv)
            r.append(rv)
        if not t:
            raise fail("no data rows")
        times = np.array(t)
        if np.any(np.diff(times) <= 0):
            k = int(np.argmax(np.diff(times) <= 0))
            kind = "duplicate" if times[k + 1] == times[k] else "unsorted"
            raise fail(f"{kind} time {times[k + 1]} s after {times[k]} s; times must strictly "
                       f"increase")
        return times, np.array(r)

    def sample(self, t_s: np.ndarray) -> np.ndarray:
        return np.interp(np.asarray(t_s, dtype=float), self.times_s, self.values_rad)

    def describe(self) -> dict:
        return {"kind": "csv", "path": str(self.path)}


Reference = StepReference | RandomStepsReference | CsvReference
REFERENCE_TYPES = {c.kind: c for c in (StepReference, RandomStepsReference, CsvReference)}
