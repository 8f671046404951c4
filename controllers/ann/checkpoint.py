"""The checkpoint format of the neural-feedforward controller (its :data:`SCHEMA` for
``controllers.checkpoint``): the network's arrays in the npz, and in the JSON the tuned
scalars, the control period, the reference model, how it was made and the npz's SHA-256.

Loading needs numpy only (no torch).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from armsim.errors import short
from armsim.reference_model import ReferenceModel
from controllers import checkpoint as ckpt
from controllers.ann.network import ARRAYS, FEATURES, FRICTION_SPEED_RAD_S, InverseDynamicsNet
from controllers.ann.policy import FIXED, TUNED, NeuralFeedforwardController, check_scalars


def network_of(meta: dict, arrays: dict, fail: ckpt.Fail) -> InverseDynamicsNet:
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


def check_timing(meta: dict, fail: ckpt.Fail) -> None:
    """A checkpoint's control period (s, in (0, 1]) and reference model, checked."""
    ckpt.check_number(meta, "control_dt_s", 1.0, fail)
    ckpt.check_reference_model(meta["reference_model"], fail)


def _check(meta: dict, arrays: dict, fail: ckpt.Fail) -> InverseDynamicsNet:
    net = network_of(meta, arrays, fail)
    ckpt.check_numbers(meta, "scalars", check_scalars, fail)
    check_timing(meta, fail)
    return net


SCHEMA = ckpt.Schema(
    format="armsim-ann-ff-controller", version=1, default_name="controller",
    required=("network", "scalars", "control_dt_s", "reference_model"),
    summary=("created_utc", "git_commit", "control_dt_s", "reference_model", "scalars",
             "weights_sha256", "command", "seed"),
    period_key="control_dt_s", period_noun="control period", period_binds="equal",
    period_why="its noise estimate and reference model are sampled at", check=_check)
FORMAT = SCHEMA.format


def save_checkpoint(path: Path | str, arrays: dict[str, np.ndarray], scalars: dict,
                    control_dt_s: float, reference_model: ReferenceModel, meta: dict) -> Path:
    """Write a checkpoint; returns the JSON path.

    Args:
        path: see ``controllers.checkpoint.paths``.
        arrays: the network's arrays (``controllers.ann.network.ARRAYS``).
        scalars: the law's scalars (every name of ``TUNED`` and ``FIXED``, plain floats).
        control_dt_s: the control period the scalars were tuned at (s).
        reference_model: the model the controller follows.
        meta: more metadata (training configuration, history, provenance).
    """
    net = InverseDynamicsNet(arrays)  # checks the arrays
    check_scalars(scalars)
    body = {"network": {"hidden": net.hidden, "features": list(FEATURES),
                        "friction_speed_rad_s": FRICTION_SPEED_RAD_S},
            "scalars": {k: float(scalars[k]) for k in (*TUNED, *FIXED)},
            "control_dt_s": float(control_dt_s),
            "reference_model": reference_model.to_dict()}
    body = {**body, **{k: v for k, v in meta.items() if k not in body}}
    return ckpt.save(SCHEMA, path, {k: arrays[k] for k in ARRAYS}, body)


def read_checkpoint(path: Path | str) -> tuple[dict, InverseDynamicsNet, Path]:
    """Read and validate a checkpoint: (metadata, network, json path).

    Raises:
        CheckpointError: missing or damaged files, not one of ours, another format version,
            arrays of the wrong shapes or with NaN, scalars missing or out of range, a bad
            control period or reference model.
    """
    ck = ckpt.load(SCHEMA, path)
    return ck.meta, ck.built, ck.json_path


def controller_from_checkpoint(path: Path | str, dt_s: float, voltage_limit_v: float,
                               n_arms: int = 1) -> NeuralFeedforwardController:
    """The controller of a checkpoint, called every ``dt_s``, which must be the control
    period its scalars were tuned at (its noise estimate and reference model are sampled at
    that period).

    Raises:
        CheckpointError: as :func:`read_checkpoint`, or another control period.
    """
    ck = ckpt.load(SCHEMA, path)
    ckpt.check_period(ck, dt_s)
    meta = ck.meta
    info = {"checkpoint": str(ck.json_path), "checkpoint_meta": ckpt.summary(SCHEMA, meta)}
    return NeuralFeedforwardController(ck.built, meta["scalars"], dt_s, voltage_limit_v,
                                       ReferenceModel(**meta["reference_model"]), info, n_arms)
