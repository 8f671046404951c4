"""Checkpoints of the study's controller: ``NAME.npz`` weights beside ``NAME.json`` metadata
(files and shared checks: ``controllers.checkpoint_files``). The JSON says what the weights are
(architecture, delays, input scaling, sample time, reference model) and how they were made
(training configuration, dataset hash, versions). Loading needs numpy only (no torch)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from armsim.errors import UserError, cut, short
from armsim.reference_model import ReferenceModel
from controllers import checkpoint_files as files
from controllers.ann_mrc.policy import ACTIVATIONS, NeuralModelReferenceController

FORMAT = "armsim-ann-controller"
FORMAT_VERSION = 1
DEFAULT_NAME = "controller"
CONTROLLER_ARRAYS = ("controller.w1", "controller.b1", "controller.w2", "controller.b2")
TRAINING_PHYSICS_DT_S = 1e-3  # the physics step of the identification data (data.py)


class CheckpointError(UserError):
    """A checkpoint that cannot be used; the one-line message names the file and the problem."""


def checkpoint_paths(path: Path | str) -> tuple[Path, Path]:
    """(json, npz) of a checkpoint given as ``NAME.json``, ``NAME.npz``, ``NAME`` or a folder
    (then ``folder/controller.*``)."""
    return files.checkpoint_paths(path, DEFAULT_NAME)


def save_checkpoint(path: Path | str, arrays: dict[str, np.ndarray], meta: dict) -> Path:
    """Write ``arrays`` (name -> float64 array, at least ``CONTROLLER_ARRAYS``) and then
    ``meta`` (JSON-serialisable; the format and weights keys are set here) at ``path`` (see
    :func:`checkpoint_paths`); returns the JSON path."""
    json_path, npz_path = checkpoint_paths(path)
    return files.write_checkpoint(json_path, npz_path, arrays, meta, FORMAT, FORMAT_VERSION)


def read_checkpoint(path: Path | str) -> tuple[dict, dict[str, np.ndarray], Path]:
    """Read and validate a checkpoint; returns (metadata, arrays, json path).

    Raises:
        CheckpointError: what ``checkpoint_files`` refuses, or metadata and weights that do
            not describe a network this controller runs.
    """
    json_path, _ = checkpoint_paths(path)

    def fail(msg: str, where: Path = json_path) -> CheckpointError:
        return CheckpointError(f"{cut(where)}: {msg}")

    meta, arrays = files.read_checkpoint_files(
        json_path, FORMAT, FORMAT_VERSION,
        ("controller", "sample_time_s", "reference_model"), CheckpointError)
    _check_controller(meta, arrays, fail)
    return meta, arrays, json_path


def _check_controller(meta: dict, arrays: dict, fail) -> None:
    c = meta["controller"]
    if not isinstance(c, dict):
        raise fail("'controller' must be an object")

    def integer(value, name: str) -> int:
        if not (isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= 10**6):
            raise fail(f"'{name}' must be an integer in [0, 1e6], got {short(value)}")
        return value

    try:
        hidden = integer(c["hidden"], "controller.hidden")
        if not isinstance(c["delays"], dict):
            raise TypeError("'delays' must be an object")
        delays = tuple(integer(c["delays"][k], f"controller.delays.{k}")
                       for k in ("reference", "output", "control"))
        activation = c["activation"]
        supply = c["supply_voltage_v"]
        if not (isinstance(supply, int | float) and not isinstance(supply, bool)):
            raise fail(f"'controller.supply_voltage_v' must be a number, got {short(supply)}")
        m = np.asarray(c["input_matrix"], dtype=float)
    except (KeyError, TypeError, ValueError, OverflowError) as exc:
        if isinstance(exc, CheckpointError):
            raise
        raise fail(f"controller metadata is incomplete or malformed ({cut(repr(exc), 100)})"
                   ) from None
    if not np.all(np.isfinite(m)):
        raise fail("'controller.input_matrix' holds NaN or infinite values")
    n = sum(delays)
    if not (isinstance(activation, str) and activation in ACTIVATIONS):
        raise fail(f"activation {short(activation)} is not one of {', '.join(ACTIVATIONS)}")
    if hidden < 1 or delays[0] < 1 or delays[1] < 1:  # delays are >= 0 already
        raise fail(f"bad architecture: hidden {hidden}, delays {delays}")
    if not (math.isfinite(supply) and supply > 0):
        raise fail(f"bad supply_voltage_v {supply!r}")
    ts = meta["sample_time_s"]
    if not (isinstance(ts, int | float) and not isinstance(ts, bool) and math.isfinite(ts)
            and 0 < ts <= 10):
        raise fail(f"bad sample_time_s {short(ts)}: a number of seconds in (0, 10]")
    ratio = ts / TRAINING_PHYSICS_DT_S
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise fail(f"sample_time_s {ts:g} s is not a whole multiple of the "
                   f"{TRAINING_PHYSICS_DT_S:g} s physics step the network was trained at")
    files.check_reference_model(meta["reference_model"], fail)
    expect = {"controller.w1": (hidden, n), "controller.b1": (hidden,),
              "controller.w2": (1, hidden), "controller.b2": (1,)}
    if m.shape != (n, n):
        raise fail(f"input_matrix has shape {m.shape}, expected {(n, n)} for delays {delays}")
    for name, shape in expect.items():
        if name not in arrays:
            raise fail(f"weights lack '{name}' (another architecture?)")
        if arrays[name].shape != shape:
            raise fail(f"'{name}' has shape {arrays[name].shape}, but the metadata "
                       f"(hidden {hidden}, {n} inputs) needs {shape}")
        if not np.all(np.isfinite(arrays[name])):
            raise fail(f"'{name}' holds NaN or infinite values")


def summary(meta: dict) -> dict:
    """The few metadata fields a run manifest needs."""
    keys = ("created_utc", "git_commit", "sample_time_s", "reference_model", "dataset_sha256",
            "payload_range_kg", "seed", "weights_sha256")
    out = {k: meta[k] for k in keys if k in meta}
    c = meta["controller"]
    out["controller"] = {k: c[k] for k in ("hidden", "activation", "delays") if k in c}
    if "final_losses" in meta:
        out["final_losses"] = meta["final_losses"]
    return out


def controller_from_checkpoint(path: Path | str, voltage_limit_v: float | None = None,
                               dt_s: float | None = None, n_arms: int = 1
                               ) -> NeuralModelReferenceController:
    """A :class:`NeuralModelReferenceController` with the checkpoint's weights (see
    ``load_controller``)."""
    meta, arrays, json_path = read_checkpoint(path)
    c = meta["controller"]
    ts = float(meta["sample_time_s"])
    if dt_s is not None and abs(dt_s - ts) > 1e-9:
        raise CheckpointError(f"{json_path}: trained at a sample time of {ts} s; its weights do "
                              f"not fit dt_s = {dt_s} s (the simulation may call it more often: "
                              f"it holds its output between samples)")
    m = np.asarray(c["input_matrix"], dtype=float)
    w1 = arrays["controller.w1"] @ m
    delays = tuple(int(c["delays"][k]) for k in ("reference", "output", "control"))
    info = {"checkpoint": str(json_path), "checkpoint_meta": summary(meta)}
    return NeuralModelReferenceController(w1, arrays["controller.b1"], arrays["controller.w2"][0],
                         float(arrays["controller.b2"][0]), delays, c["activation"], ts,
                         float(c["supply_voltage_v"]), voltage_limit_v,
                         ReferenceModel(**meta["reference_model"]), info, n_arms=n_arms)
