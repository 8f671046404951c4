"""The checkpoint format of the adaptive neural controller (its :data:`SCHEMA` for
``controllers.checkpoint``): ``ann``'s network arrays and the prior weights ``theta0`` in the
npz, and in the JSON ``ann``'s scalars, the adaptive layer's scalars, the control period, the
reference model, how it was made and the npz's SHA-256.

Loading needs numpy only (no torch).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from armsim.errors import short
from armsim.reference_model import ReferenceModel
from controllers import checkpoint as ckpt
from controllers.ann.checkpoint import check_timing, network_of
from controllers.ann.network import ARRAYS, FEATURES, FRICTION_SPEED_RAD_S, InverseDynamicsNet
from controllers.ann.policy import FIXED, TUNED, check_scalars
from controllers.ann_adaptive.policy import (
    ADAPTIVE,
    ADAPTIVE_FIXED,
    AdaptiveNeuralController,
    basis_size,
    check_adaptive,
)

BASIS = "the network's hidden units and a bias, split by the sign of the model's speed"


def _check(meta: dict, arrays: dict, fail: ckpt.Fail) -> tuple[InverseDynamicsNet, np.ndarray]:
    net = network_of(meta, arrays, fail)
    k = basis_size(net.hidden)
    theta0 = arrays.get("theta0")
    if theta0 is None or np.shape(theta0) != (k,) or not np.all(np.isfinite(theta0)):
        got = "none" if theta0 is None else f"shape {np.shape(theta0)}"
        raise fail(f"weights need theta0: {k} finite numbers (the basis of {net.hidden} "
                   f"hidden units per part), got {got}")
    if not (isinstance(meta["basis"], dict) and meta["basis"].get("size") == k):
        raise fail(f"basis {short(meta['basis'])} does not match the weights (size {k})")
    ckpt.check_numbers(meta, "scalars", check_scalars, fail)
    ckpt.check_numbers(meta, "adaptive", check_adaptive, fail)
    check_timing(meta, fail)
    return net, np.asarray(theta0, dtype=float)


SCHEMA = ckpt.Schema(
    format="armsim-ann-adaptive-controller", version=1, default_name="controller",
    required=("network", "basis", "scalars", "adaptive", "control_dt_s", "reference_model"),
    summary=("created_utc", "git_commit", "control_dt_s", "reference_model", "scalars",
             "adaptive", "weights_sha256", "command", "seed", "base"),
    period_key="control_dt_s", period_noun="control period", period_binds="equal",
    period_why="its noise estimate, reference model and rates are sampled at", check=_check)
FORMAT = SCHEMA.format


def save_checkpoint(path: Path | str, arrays: dict[str, np.ndarray], theta0: np.ndarray,
                    scalars: dict, adaptive: dict, control_dt_s: float,
                    reference_model: ReferenceModel, meta: dict) -> Path:
    """Write a checkpoint; returns the JSON path.

    Args:
        path: see ``controllers.checkpoint.paths``.
        arrays: the network's arrays (``controllers.ann.network.ARRAYS``).
        theta0: the prior weights (K,).
        scalars: ``ann``'s scalars; adaptive: the adaptive layer's (plain floats).
        control_dt_s: the control period they were tuned at (s).
        reference_model: the model the controller follows.
        meta: more metadata (training configuration, history, provenance).
    """
    net = InverseDynamicsNet(arrays)  # checks the arrays
    check_scalars(scalars)
    check_adaptive(adaptive)
    theta0 = np.asarray(theta0, dtype=float)
    if theta0.shape != (basis_size(net.hidden),) or not np.all(np.isfinite(theta0)):
        raise ValueError(f"theta0 must be {basis_size(net.hidden)} finite numbers")
    body = {"network": {"hidden": net.hidden, "features": list(FEATURES),
                        "friction_speed_rad_s": FRICTION_SPEED_RAD_S},
            "basis": {"size": int(theta0.size), "what": BASIS},
            "scalars": {k: float(scalars[k]) for k in (*TUNED, *FIXED)},
            "adaptive": {k: float(adaptive[k]) for k in (*ADAPTIVE, *ADAPTIVE_FIXED)},
            "control_dt_s": float(control_dt_s),
            "reference_model": reference_model.to_dict()}
    body = {**body, **{k: v for k, v in meta.items() if k not in body}}
    return ckpt.save(SCHEMA, path, {**{k: arrays[k] for k in ARRAYS}, "theta0": theta0}, body)


def read_checkpoint(path: Path | str) -> tuple[dict, InverseDynamicsNet, np.ndarray, Path]:
    """Read and validate a checkpoint: (metadata, network, theta0, json path).

    Raises:
        CheckpointError: missing or damaged files, not one of ours, another format version,
            arrays of the wrong shapes or with NaN, scalars missing or out of range, a bad
            control period or reference model.
    """
    ck = ckpt.load(SCHEMA, path)
    return ck.meta, *ck.built, ck.json_path


def controller_from_checkpoint(path: Path | str, dt_s: float, voltage_limit_v: float,
                               n_arms: int = 1, adapt: bool = True) -> AdaptiveNeuralController:
    """The controller of a checkpoint, called every ``dt_s`` (the control period its scalars
    were tuned at); ``adapt=False``: ``ann``'s law on the same network and scalars.

    Raises:
        CheckpointError: as :func:`read_checkpoint`, or another control period.
    """
    ck = ckpt.load(SCHEMA, path)
    ckpt.check_period(ck, dt_s)
    meta, (net, theta0) = ck.meta, ck.built
    info = {"checkpoint": str(ck.json_path), "checkpoint_meta": ckpt.summary(SCHEMA, meta)}
    return AdaptiveNeuralController(net, meta["scalars"], meta["adaptive"], theta0, dt_s,
                                    voltage_limit_v, ReferenceModel(**meta["reference_model"]),
                                    info, n_arms, adapt)
