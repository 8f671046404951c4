"""The neural-feedforward controller ``ann``: a PI on the reference model's error whose
feedforward is a neural inverse-dynamics model of arm and motor, linear in the payload, with an
online payload estimate and noise-scheduled gains. Modules: ``network`` (the network),
``policy`` (the control law), ``checkpoint`` (its files). Run time is numpy only; the training
is ``armsim.training.ann`` (``armsim train ann``)."""

from __future__ import annotations

from pathlib import Path

from controllers.ann.checkpoint import controller_from_checkpoint
from controllers.ann.policy import NeuralFeedforwardController
from controllers.checkpoint import CheckpointError

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "default.json"


def from_checkpoint(dt_s: float, voltage_limit_v: float, checkpoint: str | None = None,
                    n_arms: int = 1) -> NeuralFeedforwardController:
    """The registry's factory: the controller of ``checkpoint`` (default: the shipped one).

    Raises:
        CheckpointError: a missing, damaged or foreign checkpoint, or a control period other
            than the one it was tuned at.
    """
    return controller_from_checkpoint(DEFAULT_CHECKPOINT if checkpoint is None else checkpoint,
                                      dt_s, voltage_limit_v, n_arms)


__all__ = ["DEFAULT_CHECKPOINT", "CheckpointError", "NeuralFeedforwardController",
           "from_checkpoint"]
