"""Checkpoint files shared by the trained controllers: weights in an npz (no pickles) beside a
JSON file of metadata that names its format and holds the npz's SHA-256.

A checkpoint named ``NAME`` is the pair ``NAME.json`` + ``NAME.npz``. Both are written
atomically, the weights first and the JSON last, so a JSON always describes a complete weights
file; on reading, a truncated or swapped weights file is caught by its hash, and the arrays
are loaded with ``allow_pickle=False``. What the arrays and the metadata must hold is each
controller's own check (``controllers.ann_mrc.checkpoint``, ``controllers.ann.checkpoint``).
"""

from __future__ import annotations

import hashlib
import io
from pathlib import Path

import numpy as np

from armsim.errors import cut, short
from armsim.io import atomic_write_bytes, atomic_write_json, input_file, npz_problem, read_json
from armsim.params import ParamError
from armsim.reference_model import ReferenceModel

MAX_WEIGHTS_BYTES = 500_000_000
MAX_ARRAYS_BYTES = 100_000_000  # the arrays expanded (the shipped networks take kilobytes)
RESERVED = ("format", "format_version", "weights_file", "weights_sha256")


def checkpoint_paths(path: Path | str, default_name: str) -> tuple[Path, Path]:
    """(json, npz) of a checkpoint given as ``NAME.json``, ``NAME.npz``, ``NAME`` or a folder
    (then ``folder/DEFAULT_NAME.*``)."""
    path = Path(path)
    try:
        if path.is_dir():
            path = path / default_name
    except (OSError, ValueError):  # a name too long, a NUL byte: reading it will say so
        pass
    if path.suffix in (".json", ".npz"):
        path = path.with_suffix("")
    return Path(f"{path}.json"), Path(f"{path}.npz")


def write_checkpoint(json_path: Path, npz_path: Path, arrays: dict[str, np.ndarray],
                     meta: dict, fmt: str, version: int) -> Path:
    """Write the weights (float64) and then the metadata; returns the JSON path. The
    ``RESERVED`` keys are set here (any such keys in ``meta`` are replaced)."""
    json_path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v, dtype=np.float64) for k, v in arrays.items()})
    blob = buf.getvalue()
    atomic_write_bytes(npz_path, blob)
    meta = {"format": fmt, "format_version": version,
            **{k: v for k, v in meta.items() if k not in RESERVED},
            "weights_file": npz_path.name, "weights_sha256": hashlib.sha256(blob).hexdigest()}
    atomic_write_json(json_path, meta)
    return json_path


def read_checkpoint_files(json_path: Path, fmt: str, version: int, required: tuple[str, ...],
                          error: type[Exception]) -> tuple[dict, dict[str, np.ndarray]]:
    """Read a checkpoint's metadata and weights and check what all checkpoints share: the
    ``format`` ``fmt`` and ``format_version`` ``version``, the ``required`` metadata keys, the
    weights' name and hash.

    Raises:
        error: (the controller's one-line UserError) a missing file, bad JSON, another format
            or version, missing keys, weights that are missing, truncated, altered or no npz.
    """
    def fail(msg: str, where: Path = json_path) -> Exception:
        return error(f"{cut(where)}: {msg}")

    try:
        json_path.stat()
    except FileNotFoundError:
        raise fail("checkpoint not found (expected this JSON beside its .npz weights)"
                   ) from None
    except (OSError, ValueError):
        pass  # read_json names the problem
    meta = read_json(json_path, error, what="checkpoint", invalid="bad JSON")
    if not isinstance(meta, dict) or meta.get("format") != fmt:
        raise fail(f"not a checkpoint (no \"format\": \"{fmt}\")")
    if meta.get("format_version") != version:
        raise fail(f"format_version {meta.get('format_version')!r} is not supported "
                   f"(this version reads {version})")
    for key in ("weights_file", "weights_sha256", *required):
        if key not in meta:
            raise fail(f"metadata lacks '{key}'")
    name = meta["weights_file"]
    if not (isinstance(name, str) and name and Path(name).name == name):
        raise fail(f"weights_file must be a file name beside the JSON, got {short(name)}")
    npz_path = json_path.parent / name
    try:
        input_file(npz_path, "weights file", error, MAX_WEIGHTS_BYTES)
        blob = npz_path.read_bytes()
    except error:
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
    return meta, arrays


def check_reference_model(value, fail) -> None:
    """A checkpoint's ``reference_model`` entry must build a ReferenceModel; else raises
    ``fail(message)``."""
    if not isinstance(value, dict):
        raise fail(f"bad reference_model: an object, got {short(value)}")
    try:
        ReferenceModel(**value)
    except (TypeError, ParamError) as exc:
        raise fail(f"bad reference_model: {cut(exc, 200)}") from None
