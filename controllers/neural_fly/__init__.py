"""Neural-Fly for the arm (``neural-fly``): ``ctff-adaptive``'s feedback around the datasheet
model plus a residual phi(x) . a, phi meta-learned across training plants (DAIML), a adapted
online by the composite law with a gain matrix. Modules: ``policy`` (the law), ``checkpoint``
(its files). Run time is numpy and numba only; the training is ``armsim.training.neural_fly``
(``armsim train neural-fly``); docs/neural-fly.md."""

from __future__ import annotations

from pathlib import Path

from controllers.checkpoint import CheckpointError
from controllers.neural_fly.checkpoint import controller_from_checkpoint
from controllers.neural_fly.policy import NeuralFlyController

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "default.json"


def from_checkpoint(dt_s: float, voltage_limit_v: float, checkpoint: str | None = None,
                    adapt: bool = True, n_arms: int = 1) -> NeuralFlyController:
    """The registry's factory: the controller of ``checkpoint`` (default: the shipped one);
    ``adapt=False`` keeps the coefficients at their prior a0.

    Raises:
        CheckpointError: a missing, damaged or foreign checkpoint, or another control period.
    """
    return controller_from_checkpoint(DEFAULT_CHECKPOINT if checkpoint is None else checkpoint,
                                      dt_s, voltage_limit_v, n_arms, adapt)


__all__ = ["DEFAULT_CHECKPOINT", "CheckpointError", "NeuralFlyController", "from_checkpoint"]
