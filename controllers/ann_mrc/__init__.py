"""The study's neural model-reference controller ``ann-mrc`` (MATLAB's "model reference
control"), at run time: ``policy`` (the network on its tapped delays, numpy only) and
``checkpoint`` (its files). The training is ``armsim.training.ann_mrc`` (``armsim train
ann-mrc``)."""

from __future__ import annotations

from pathlib import Path

from controllers.ann_mrc.checkpoint import controller_from_checkpoint
from controllers.ann_mrc.policy import NeuralModelReferenceController
from controllers.checkpoint import CheckpointError

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "default.json"


def load_controller(path: Path | str | None = None, dt_s: float | None = None,
                    voltage_limit_v: float | None = None, n_arms: int = 1
                    ) -> NeuralModelReferenceController:
    """The neural controller of a checkpoint (default: the shipped one, 15 hidden units).

    Args:
        path: ``NAME.json``, ``NAME.npz``, ``NAME`` or a folder holding ``controller.json``;
            None for :data:`DEFAULT_CHECKPOINT`.
        dt_s: the sample time expected (s); None takes the checkpoint's.
        voltage_limit_v: output clip (V); None for the supply it was trained with.
        n_arms: arms driven at once (one delay line each).

    Raises:
        CheckpointError: the checkpoint is missing, damaged or not one of ours (the message
            names the file and the problem), or was trained at another sample time.
    """
    return controller_from_checkpoint(DEFAULT_CHECKPOINT if path is None else path,
                                      voltage_limit_v=voltage_limit_v, dt_s=dt_s,
                                      n_arms=n_arms)


def from_checkpoint(dt_s: float, voltage_limit_v: float, checkpoint: str | None = None,
                    n_arms: int = 1) -> NeuralModelReferenceController:
    """The registry's factory: the controller of ``checkpoint`` (default: the shipped one),
    called by the plant every ``dt_s``, which must divide the network's sample time (it
    holds its output between samples).

    Raises:
        CheckpointError: as :func:`load_controller`, or a call period that does not divide
            the sample time (the network would run at the wrong rate).
    """
    return controller_from_checkpoint(DEFAULT_CHECKPOINT if checkpoint is None else checkpoint,
                                      voltage_limit_v, dt_s, n_arms, binds="divides")


__all__ = ["NeuralModelReferenceController", "CheckpointError", "DEFAULT_CHECKPOINT",
           "from_checkpoint", "load_controller"]
