"""The checkpoint format of ``neural-fly`` (its :data:`SCHEMA` for ``controllers.checkpoint``):
the feature network's layers and the prior coefficients a0 in the npz (no pickles), and in the
JSON the law's settings, the feedback's options, the model's arm and motor, the control
period, how it was made and the npz's SHA-256. Loading needs numpy only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from armsim.errors import cut, short
from armsim.params import ArmParams, MotorParams, ParamError
from controllers import checkpoint as ckpt
from controllers.neural_fly.policy import LAW, Features, NeuralFlyController, check_law

MAX_LAYERS = 16


def layer_arrays(features: Features) -> dict[str, np.ndarray]:
    """The npz arrays of a feature network: W0, b0, W1, b1, ..."""
    out = {}
    for j, (w, b) in enumerate(features.layers):
        out[f"W{j}"], out[f"b{j}"] = w, b
    return out


def model_of(meta: dict, fail: ckpt.Fail) -> tuple[ArmParams, MotorParams]:
    """The checkpoint's model (arm, motor), or raises ``fail(message)``."""
    model = meta["model"]
    try:
        return ArmParams.from_dict(model["arm"]), MotorParams.from_dict(model["motor"])
    except (KeyError, TypeError, ParamError) as exc:
        raise fail(f"bad model: {cut(exc, 200)}") from None


def _check(meta: dict, arrays: dict, fail: ckpt.Fail) -> tuple[Features, np.ndarray]:
    n = meta["features"].get("layers") if isinstance(meta["features"], dict) else None
    if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= MAX_LAYERS or any(
            f"{x}{j}" not in arrays for j in range(n) for x in "Wb"):
        raise fail(f"features {short(meta['features'])} do not match the weights")
    try:
        features = Features([(arrays[f"W{j}"], arrays[f"b{j}"]) for j in range(n)])
    except ValueError as exc:
        raise fail(str(exc)) from None
    a0 = arrays.get("a0")
    if a0 is None or np.shape(a0) != (features.size,) or not np.all(np.isfinite(a0)):
        raise fail(f"a0 must be {features.size} finite numbers")
    ckpt.check_numbers(meta, "law", check_law, fail)
    if not isinstance(meta["feedback"], dict):
        raise fail(f"feedback must be an object, got {short(meta['feedback'])}")
    model_of(meta, fail)
    dt = meta["control_dt_s"]
    if isinstance(dt, bool) or not isinstance(dt, int | float) or not 0 < dt < 1:
        raise fail(f"control_dt_s must be a number in (0, 1) s, got {short(dt)}")
    return features, np.asarray(a0, dtype=float)


SCHEMA = ckpt.Schema(
    format="armsim-neural-fly-controller", version=1, default_name="controller",
    required=("features", "law", "feedback", "model", "control_dt_s"),
    summary=("created_utc", "git_commit", "control_dt_s", "law", "feedback", "weights_sha256",
             "command", "seed"),
    period_key="control_dt_s", period_noun="control period", period_binds="equal",
    period_why="its state filter, reference model and rates are sampled at", check=_check)
FORMAT = SCHEMA.format


def save_checkpoint(path: Path | str, features: Features, a0: np.ndarray, law: dict,
                    feedback: dict, arm: ArmParams, motor: MotorParams, control_dt_s: float,
                    meta: dict) -> Path:
    """Write a checkpoint; returns the JSON path (``path``: see ``controllers.checkpoint.paths``;
    ``meta``: training configuration, history, provenance)."""
    check_law(law)
    a0 = np.asarray(a0, dtype=float)
    if a0.shape != (features.size,) or not np.all(np.isfinite(a0)):
        raise ValueError(f"a0 must be {features.size} finite numbers")
    body = {"features": {"layers": len(features.layers), "size": features.size,
                         "inputs": "controllers.neural_fly.policy.inputs_of"},
            "law": {k: float(law[k]) for k in LAW}, "feedback": dict(feedback),
            "model": {"arm": arm.to_dict(), "motor": motor.to_dict()},
            "control_dt_s": float(control_dt_s)}
    body = {**body, **{k: v for k, v in meta.items() if k not in body}}
    return ckpt.save(SCHEMA, path, {**layer_arrays(features), "a0": a0}, body)


def read_checkpoint(path: Path | str) -> tuple[dict, Features, np.ndarray, Path]:
    """Read and validate a checkpoint: (metadata, features, a0, json path).

    Raises:
        CheckpointError: missing or damaged files, not one of ours, another format version,
            layers of the wrong shapes or with NaN, a bad law, model or control period.
    """
    ck = ckpt.load(SCHEMA, path)
    return ck.meta, *ck.built, ck.json_path


def controller_from_checkpoint(path: Path | str, dt_s: float, voltage_limit_v: float,
                               n_arms: int = 1, adapt: bool = True) -> NeuralFlyController:
    """The controller of a checkpoint, called every ``dt_s`` (the control period it was made
    at).

    Raises:
        CheckpointError: as :func:`read_checkpoint`, or another control period.
    """
    ck = ckpt.load(SCHEMA, path)
    ckpt.check_period(ck, dt_s)
    meta, (features, a0) = ck.meta, ck.built
    arm, motor = model_of(meta, ck.fail)
    info = {"checkpoint": str(ck.json_path), "checkpoint_meta": ckpt.summary(SCHEMA, meta)}
    try:
        return NeuralFlyController(features, a0, meta["law"], meta["feedback"], dt_s,
                                   voltage_limit_v, n_arms, arm, motor, adapt, info)
    except (TypeError, ValueError) as exc:
        raise ck.fail(cut(exc, 200)) from None
