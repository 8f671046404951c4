"""The adaptive neural controller ``ann-adaptive``: ``ann``'s law plus a linear layer on its
network's hidden units whose weights adapt online from the tracking error (Neural-Fly's
structure, feedback-error learning with leakage and a projection). Modules: ``policy`` (the
law), ``checkpoint`` (its files). Run time is numpy and numba only; the training is
``armsim.training.ann_adaptive`` (``armsim train ann-adaptive``); docs/adaptive.md."""

from __future__ import annotations

from pathlib import Path

from controllers.ann_adaptive.checkpoint import controller_from_checkpoint
from controllers.ann_adaptive.policy import AdaptiveNeuralController
from controllers.checkpoint import CheckpointError

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "default.json"


def from_checkpoint(dt_s: float, voltage_limit_v: float, checkpoint: str | None = None,
                    adapt: bool = True, n_arms: int = 1) -> AdaptiveNeuralController:
    """The registry's factory: the controller of ``checkpoint`` (default: the shipped one);
    ``adapt=False`` runs ``ann``'s law (the weights frozen at zero, ``ann``'s payload law).

    Raises:
        CheckpointError: a missing, damaged or foreign checkpoint, or a control period other
            than the one it was tuned at.
    """
    return controller_from_checkpoint(DEFAULT_CHECKPOINT if checkpoint is None else checkpoint,
                                      dt_s, voltage_limit_v, n_arms, adapt)


__all__ = ["DEFAULT_CHECKPOINT", "AdaptiveNeuralController", "CheckpointError",
           "from_checkpoint"]
