"""``ann-structural``: ``ann``'s law and network with its scalars tuned on the training
structures under a margin (``python scripts/train_ann.py --base ... --cases robust --max-ms 2``;
the command is in its checkpoint)."""

from __future__ import annotations

from pathlib import Path

from controllers.ann.checkpoint import controller_from_checkpoint
from controllers.ann.policy import NeuralFeedforwardController

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "structural.json"


def from_checkpoint(dt_s: float, voltage_limit_v: float, n_arms: int = 1
                    ) -> NeuralFeedforwardController:
    """The registry's factory for ``ann-structural``.

    Raises:
        CheckpointError: a missing or damaged checkpoint, or another control period.
    """
    return controller_from_checkpoint(DEFAULT_CHECKPOINT, dt_s, voltage_limit_v, n_arms)
