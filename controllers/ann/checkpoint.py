"""Checkpoints of the neural-feedforward controller: the network's arrays in an npz (no
pickles) beside a JSON file holding the tuned scalars, the control period, the reference
model, how it was made and the npz's SHA-256 (files and their shared checks:
``controllers.checkpoint_files``).

Loading needs numpy only (no torch).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from armsim.errors import UserError, cut, short
from armsim.reference_model import ReferenceModel
from controllers import checkpoint_files as files
from controllers.ann.network import ARRAYS, FEATURES, FRICTION_SPEED_RAD_S, InverseDynamicsNet
from controllers.ann.policy import FIXED, TUNED, NeuralFeedforwardController, check_scalars

FORMAT = "armsim-ann-ff-controller"
FORMAT_VERSION = 1
DEFAULT_NAME = "controller"
SAMPLE_EPS_S = 1e-9


class CheckpointError(UserError):
    """A checkpoint that cannot be used; the one-line message names the file and the problem."""


def checkpoint_paths(path: Path | str) -> tuple[Path, Path]:
    """(json, npz) of ``NAME.json``, ``NAME.npz``, ``NAME`` or a folder (``folder/controller``)."""
    return files.checkpoint_paths(path, DEFAULT_NAME)


def save_checkpoint(path: Path | str, arrays: dict[str, np.ndarray], scalars: dict,
                    control_dt_s: float, reference_model: ReferenceModel, meta: dict) -> Path:
    """Write a checkpoint; returns the JSON path.

    Args:
        path: see :func:`checkpoint_paths`.
        arrays: the network's arrays (``controllers.ann.network.ARRAYS``).
        scalars: the law's scalars (every name of ``TUNED`` and ``FIXED``, plain floats).
        control_dt_s: the control period the scalars were tuned at (s).
        reference_model: the model the controller follows.
        meta: more metadata (training configuration, history, provenance).
    """
    net = InverseDynamicsNet(arrays)  # checks the arrays
    check_scalars(scalars)
    json_path, npz_path = checkpoint_paths(path)
    body = {"network": {"hidden": net.hidden, "features": list(FEATURES),
                        "friction_speed_rad_s": FRICTION_SPEED_RAD_S},
            "scalars": {k: float(scalars[k]) for k in (*TUNED, *FIXED)},
            "control_dt_s": float(control_dt_s),
            "reference_model": reference_model.to_dict()}
    body = {**body, **{k: v for k, v in meta.items() if k not in body}}
    return files.write_checkpoint(json_path, npz_path, {k: arrays[k] for k in ARRAYS}, body,
                                  FORMAT, FORMAT_VERSION)


def network_of(meta: dict, arrays: dict, fail) -> InverseDynamicsNet:
    """The network of a checkpoint's metadata and arrays, checked (``fail(msg)`` makes the
    error to raise); ``controllers.ann_adaptive`` reads its network so too."""
    net_meta = meta["network"]
    if not (isinstance(net_meta, dict) and net_meta.get("features") == list(FEATURES)
            and net_meta.get("friction_speed_rad_s") == FRICTION_SPEED_RAD_S):
        raise fail(f"network inputs {short(net_meta)} are not this version's "
                   f"({', '.join(FEATURES)})")
    try:
        net = InverseDynamicsNet(arrays)
    except ValueError as exc:
        raise fail(str(exc)) from None
    if net_meta.get("hidden") != net.hidden:
        raise fail(f"network.hidden {short(net_meta.get('hidden'))} does not match the "
                   f"weights ({net.hidden} hidden units)")
    return net


def check_timing(meta: dict, fail) -> None:
    """A checkpoint's control period (s, in (0, 1]) and reference model, checked."""
    dt = meta["control_dt_s"]
    if not (isinstance(dt, int | float) and not isinstance(dt, bool) and math.isfinite(dt)
            and 0 < dt <= 1.0):
        raise fail(f"bad control_dt_s {short(dt)}: a number of seconds in (0, 1]")
    files.check_reference_model(meta["reference_model"], fail)


def read_checkpoint(path: Path | str) -> tuple[dict, InverseDynamicsNet, Path]:
    """Read and validate a checkpoint: (metadata, network, json path).

    Raises:
        CheckpointError: missing or damaged files, not one of ours, another format version,
            arrays of the wrong shapes or with NaN, scalars missing or out of range, a bad
            control period or reference model.
    """
    json_path, _ = checkpoint_paths(path)

    def fail(msg: str) -> CheckpointError:
        return CheckpointError(f"{cut(json_path)}: {msg}")

    meta, arrays = files.read_checkpoint_files(
        json_path, FORMAT, FORMAT_VERSION, ("network", "scalars", "control_dt_s",
                                            "reference_model"), CheckpointError)
    net = network_of(meta, arrays, fail)
    scalars = meta["scalars"]
    if not isinstance(scalars, dict) or any(isinstance(v, bool) or not isinstance(v, int | float)
                                            for v in scalars.values()):
        raise fail(f"scalars must be an object of numbers, got {short(scalars)}")
    try:
        check_scalars(scalars)
    except ValueError as exc:
        raise fail(str(exc)) from None
    check_timing(meta, fail)
    return meta, net, json_path


def summary(meta: dict) -> dict:
    """The metadata a run manifest needs."""
    keys = ("created_utc", "git_commit", "control_dt_s", "reference_model", "scalars",
            "weights_sha256", "command", "seed")
    return {k: meta[k] for k in keys if k in meta}


def controller_from_checkpoint(path: Path | str, dt_s: float, voltage_limit_v: float,
                               n_arms: int = 1) -> NeuralFeedforwardController:
    """The controller of a checkpoint, called every ``dt_s``, which must be the control
    period its scalars were tuned at (its noise estimate and reference model are sampled at
    that period).

    Raises:
        CheckpointError: as :func:`read_checkpoint`, or another control period.
    """
    meta, net, json_path = read_checkpoint(path)
    tuned_dt = float(meta["control_dt_s"])
    if abs(dt_s - tuned_dt) > SAMPLE_EPS_S:
        raise CheckpointError(f"{cut(json_path)}: tuned at a control period of {tuned_dt:g} "
                              f"s; it cannot run at {dt_s:g} s (its noise estimate and "
                              f"reference model are sampled at {tuned_dt:g} s)")
    info = {"checkpoint": str(json_path), "checkpoint_meta": summary(meta)}
    return NeuralFeedforwardController(net, meta["scalars"], dt_s, voltage_limit_v,
                                       ReferenceModel(**meta["reference_model"]), info, n_arms)
