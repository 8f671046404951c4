"""The one checkpoint module of the trained controllers (``ann``, ``ann-adaptive``,
``ann-mrc``, ``rl``), in the manner of stable-baselines3's ``save``/``load``: weights in an npz
(no pickles) beside a JSON file of metadata that names its format and holds the npz's SHA-256.

A checkpoint named ``NAME`` is the pair ``NAME.json`` + ``NAME.npz``. Both are written
atomically, the weights first and the JSON last, so a JSON always describes a complete weights
file; on reading, a truncated or swapped weights file is caught by its hash, and the arrays
are loaded with ``allow_pickle=False``.

Each format is one :class:`Schema` (declared beside its controller: its name, version, the
metadata it requires, what a run manifest keeps of it, its control period and how that period
binds, and its own check of arrays and metadata). Here, once for all formats: reading and
writing (:func:`save`, :func:`load`), the one error type (:class:`CheckpointError`), the
summary a run manifest keeps (:func:`summary`) and the check of the period a controller is
called at (:func:`check_period`).
"""

from __future__ import annotations

import hashlib
import io
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from armsim.errors import UserError, cut, short
from armsim.io import atomic_write_bytes, atomic_write_json, input_file, npz_problem, read_json
from armsim.params import ParamError
from armsim.reference_model import ReferenceModel

MAX_WEIGHTS_BYTES = 500_000_000
MAX_ARRAYS_BYTES = 100_000_000  # the arrays expanded (the shipped networks take kilobytes)
RESERVED = ("format", "format_version", "weights_file", "weights_sha256")
PERIOD_EPS_S = 1e-9  # two periods closer than this are the same


class CheckpointError(UserError):
    """A checkpoint (or policy file) that cannot be used; the one-line message names the file
    and the problem."""


Fail = Callable[[str], CheckpointError]


@dataclass(frozen=True)
class Schema:
    """One checkpoint format: its ``format`` and ``version``, the file stem read from a folder,
    the metadata keys it requires, what a run manifest keeps (``summary``: a key, or (key,
    subkeys)), the period its weights were made for (``period_key``, dotted for one inside an
    object; named ``period_noun``; ``period_binds`` "equal" or "divides", because
    ``period_why``), and ``check(meta, arrays, fail)``, its own check, which returns what the
    format's reader builds (a network, a policy) or raises ``fail(message)``."""

    format: str
    version: int
    default_name: str
    required: tuple[str, ...]
    summary: tuple
    period_key: str
    period_noun: str
    period_binds: str
    period_why: str
    check: Callable[[dict, dict, Fail], object]


@dataclass(frozen=True)
class Checkpoint:
    """A checkpoint read and checked: its metadata, arrays, JSON path and what its schema's
    check built from them."""

    schema: Schema
    meta: dict
    arrays: dict[str, np.ndarray]
    json_path: Path
    built: object

    @property
    def period_s(self) -> float:
        value = self.meta
        for key in self.schema.period_key.split("."):
            value = value[key]
        return float(value)

    def fail(self, msg: str) -> CheckpointError:
        return CheckpointError(f"{cut(self.json_path)}: {msg}")


def paths(schema: Schema | str, path: Path | str) -> tuple[Path, Path]:
    """(json, npz) of a checkpoint given as ``NAME.json``, ``NAME.npz``, ``NAME`` or a folder
    (then ``folder/DEFAULT_NAME.*``, the schema's or the name given)."""
    path = Path(path)
    try:
        if path.is_dir():
            path = path / getattr(schema, "default_name", schema)
    except (OSError, ValueError):  # a name too long, a NUL byte: reading it will say so
        pass
    if path.suffix in (".json", ".npz"):
        path = path.with_suffix("")
    return Path(f"{path}.json"), Path(f"{path}.npz")


def declared_format(path: Path | str, default_name: str = "controller") -> str | None:
    """The ``"format"`` a checkpoint's JSON declares (found as :func:`paths` finds it), or
    None when it cannot be read (then the format's own reader says why)."""
    import json

    try:
        p = paths(default_name, path)[0]
        if not p.is_file() or p.stat().st_size > 10_000_000:
            return None
        data = json.loads(p.read_text(encoding="utf-8-sig"))
    except (OSError, ValueError):  # a name too long, a NUL byte, not JSON or not UTF-8
        return None
    fmt = data.get("format") if isinstance(data, dict) else None
    return fmt if isinstance(fmt, str) else None


def save(schema: Schema, path: Path | str, arrays: dict[str, np.ndarray], meta: dict) -> Path:
    """Write the weights (float64) and then the metadata at ``path`` (see :func:`paths`);
    returns the JSON path. The ``RESERVED`` keys are set here (any such keys in ``meta`` are
    replaced)."""
    json_path, npz_path = paths(schema, path)
    json_path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v, dtype=np.float64) for k, v in arrays.items()})
    blob = buf.getvalue()
    atomic_write_bytes(npz_path, blob)
    meta = {"format": schema.format, "format_version": schema.version,
            **{k: v for k, v in meta.items() if k not in RESERVED},
            "weights_file": npz_path.name, "weights_sha256": hashlib.sha256(blob).hexdigest()}
    atomic_write_json(json_path, meta)
    return json_path


def load(schema: Schema, path: Path | str) -> Checkpoint:
    """Read a checkpoint and check it: the format and version, the required metadata keys,
    the weights' name and hash, then the schema's own check.

    Raises:
        CheckpointError: a missing file, bad JSON, another format or version, missing keys,
            weights that are missing, truncated, altered or no npz, or what the schema's check
            refuses.
    """
    json_path, _ = paths(schema, path)

    def fail(msg: str, where: Path = json_path) -> CheckpointError:
        return CheckpointError(f"{cut(where)}: {msg}")

    try:
        json_path.stat()
    except FileNotFoundError:
        raise fail("checkpoint not found (expected this JSON beside its .npz weights)"
                   ) from None
    except (OSError, ValueError):
        pass  # read_json names the problem
    meta = read_json(json_path, CheckpointError, what="checkpoint", invalid="bad JSON")
    if not isinstance(meta, dict) or meta.get("format") != schema.format:
        raise fail(f"not a checkpoint (no \"format\": \"{schema.format}\")")
    if meta.get("format_version") != schema.version:
        raise fail(f"format_version {meta.get('format_version')!r} is not supported "
                   f"(this version reads {schema.version})")
    for key in ("weights_file", "weights_sha256", *schema.required):
        if key not in meta:
            raise fail(f"metadata lacks '{key}'")
    name = meta["weights_file"]
    if not (isinstance(name, str) and name and Path(name).name == name):
        raise fail(f"weights_file must be a file name beside the JSON, got {short(name)}")
    npz_path = json_path.parent / name
    try:
        input_file(npz_path, "weights file", CheckpointError, MAX_WEIGHTS_BYTES)
        blob = npz_path.read_bytes()
    except CheckpointError:
        raise fail("weights file not found or not readable", npz_path) from None
    except OSError as exc:
        raise fail(f"cannot read: {exc.strerror or exc}", npz_path) from None
    if hashlib.sha256(blob).hexdigest() != meta["weights_sha256"]:
        raise fail(f"weights do not match the SHA-256 in {json_path.name} (truncated or "
                   f"replaced; {len(blob)} bytes)", npz_path)
    problem = npz_problem(io.BytesIO(blob), MAX_ARRAYS_BYTES)
    if problem:
        raise fail(problem, npz_path)
    try:
        with np.load(io.BytesIO(blob), allow_pickle=False) as z:
            arrays = {k: np.array(z[k]) for k in z.files}
    except Exception as exc:  # zipfile/numpy raise several types for a damaged archive
        raise fail(f"not a readable npz ({type(exc).__name__})", npz_path) from None
    built = schema.check(meta, arrays, fail)
    return Checkpoint(schema, meta, arrays, json_path, built)


def summary(schema: Schema, meta: dict) -> dict:
    """What a run manifest keeps of a checkpoint's metadata (``schema.summary``)."""
    out = {}
    for entry in schema.summary:
        key, sub = (entry, None) if isinstance(entry, str) else entry
        if key in meta:
            out[key] = meta[key] if sub is None else {k: meta[key][k] for k in sub
                                                      if k in meta[key]}
    return out


def check_period(ck: Checkpoint, dt_s: float, binds: str | None = None) -> None:
    """Refuse a controller called every ``dt_s`` that its weights do not fit: for
    ``binds`` "equal" (the schema's default when None) another period, for "divides" one
    that does not divide the checkpoint's period.

    Raises:
        CheckpointError: one line naming the file, both periods and what would do.
    """
    s, period = ck.schema, ck.period_s
    if (binds or s.period_binds) == "equal":
        if abs(dt_s - period) > PERIOD_EPS_S:
            raise ck.fail(f"tuned at a {s.period_noun} of {period:g} s; it cannot run at "
                          f"{dt_s:g} s ({s.period_why} {period:g} s)")
        return
    ratio = period / dt_s
    if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) * dt_s > 1e-6:
        raise ck.fail(f"the control period {dt_s:g} s does not divide the {s.period_noun} "
                      f"{period:g} s it was made for; use {period:g} s or a divisor of it")


def check_number(meta: dict, key: str, high: float, fail: Fail) -> float:
    """``meta[key]``, a finite number of seconds in (0, ``high``]; else raises ``fail``."""
    v = meta[key]
    if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            and 0 < v <= high):
        raise fail(f"bad {key} {short(v)}: a number of seconds in (0, {high:g}]")
    return float(v)


def check_numbers(meta: dict, key: str, check, fail: Fail) -> None:
    """``meta[key]``, an object of numbers, passed to ``check`` (a ValueError fails)."""
    d = meta[key]
    if not isinstance(d, dict) or any(isinstance(v, bool) or not isinstance(v, int | float)
                                      for v in d.values()):
        raise fail(f"{key} must be an object of numbers, got {short(d)}")
    try:
        check(d)
    except ValueError as exc:
        raise fail(str(exc)) from None


def check_reference_model(value, fail: Fail) -> None:
    """A checkpoint's ``reference_model`` entry must build a ReferenceModel; else raises
    ``fail(message)``."""
    if not isinstance(value, dict):
        raise fail(f"bad reference_model: an object, got {short(value)}")
    try:
        ReferenceModel(**value)
    except (TypeError, ParamError) as exc:
        raise fail(f"bad reference_model: {cut(exc, 200)}") from None
