"""The checkpoint format of the study's controller (its :data:`SCHEMA` for
``controllers.checkpoint``): the weights in the npz, and in the JSON what they are
(architecture, delays, input scaling, sample time, reference model) and how they were made
(training configuration, dataset hash, versions). Loading needs numpy only (no torch)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from armsim.errors import cut, short
from armsim.reference_model import ReferenceModel
from controllers import checkpoint as ckpt
from controllers.ann_mrc.policy import ACTIVATIONS, NeuralModelReferenceController
from controllers.checkpoint import CheckpointError

CONTROLLER_ARRAYS = ("controller.w1", "controller.b1", "controller.w2", "controller.b2")
TRAINING_PHYSICS_DT_S = 1e-3  # the physics step of the identification data (data.py)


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
    ts = ckpt.check_number(meta, "sample_time_s", 10.0, fail)
    ratio = ts / TRAINING_PHYSICS_DT_S
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise fail(f"sample_time_s {ts:g} s is not a whole multiple of the "
                   f"{TRAINING_PHYSICS_DT_S:g} s physics step the network was trained at")
    ckpt.check_reference_model(meta["reference_model"], fail)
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


SCHEMA = ckpt.Schema(
    format="armsim-ann-controller", version=1, default_name="controller",
    required=("controller", "sample_time_s", "reference_model"),
    summary=("created_utc", "git_commit", "sample_time_s", "reference_model", "dataset_sha256",
             "payload_range_kg", "seed", "weights_sha256",
             ("controller", ("hidden", "activation", "delays")), "final_losses"),
    period_key="sample_time_s", period_noun="sample time", period_binds="divides",
    period_why="its weights and delays are sampled at", check=_check_controller)
FORMAT = SCHEMA.format


def save_checkpoint(path: Path | str, arrays: dict[str, np.ndarray], meta: dict) -> Path:
    """Write ``arrays`` (name -> float64 array, at least ``CONTROLLER_ARRAYS``) and then
    ``meta`` (JSON-serialisable; the format and weights keys are set here) at ``path`` (see
    ``controllers.checkpoint.paths``); returns the JSON path."""
    return ckpt.save(SCHEMA, path, arrays, meta)


def read_checkpoint(path: Path | str) -> tuple[dict, dict[str, np.ndarray], Path]:
    """Read and validate a checkpoint; returns (metadata, arrays, json path).

    Raises:
        CheckpointError: what ``controllers.checkpoint`` refuses, or metadata and weights
            that do not describe a network this controller runs.
    """
    ck = ckpt.load(SCHEMA, path)
    return ck.meta, ck.arrays, ck.json_path


def controller_from_checkpoint(path: Path | str, voltage_limit_v: float | None = None,
                               dt_s: float | None = None, n_arms: int = 1,
                               binds: str = "equal") -> NeuralModelReferenceController:
    """A :class:`NeuralModelReferenceController` with the checkpoint's weights (see
    ``load_controller``); ``dt_s`` (None: not checked) must equal its sample time, or divide
    it for ``binds`` "divides"."""
    ck = ckpt.load(SCHEMA, path)
    if dt_s is not None:
        ckpt.check_period(ck, dt_s, binds)
    meta, arrays = ck.meta, ck.arrays
    c = meta["controller"]
    m = np.asarray(c["input_matrix"], dtype=float)
    w1 = arrays["controller.w1"] @ m
    delays = tuple(int(c["delays"][k]) for k in ("reference", "output", "control"))
    info = {"checkpoint": str(ck.json_path), "checkpoint_meta": ckpt.summary(SCHEMA, meta)}
    return NeuralModelReferenceController(w1, arrays["controller.b1"], arrays["controller.w2"][0],
                         float(arrays["controller.b2"][0]), delays, c["activation"],
                         ck.period_s, float(c["supply_voltage_v"]), voltage_limit_v,
                         ReferenceModel(**meta["reference_model"]), info, n_arms=n_arms)
