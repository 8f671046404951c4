"""``ann-adaptive-structural``: ``ann-adaptive``'s law on ``ann-structural``'s network and
scalars, its rates tuned on the training structures under a margin
(``python scripts/train_ann_adaptive.py --base ... --cases robust --max-ms 2``; the command
is in its checkpoint)."""

from __future__ import annotations

from pathlib import Path

from controllers.ann_adaptive.checkpoint import controller_from_checkpoint
from controllers.ann_adaptive.policy import AdaptiveNeuralController

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "structural.json"


def from_checkpoint(dt_s: float, voltage_limit_v: float, adapt: bool = True, n_arms: int = 1
                    ) -> AdaptiveNeuralController:
    """The registry's factory for ``ann-adaptive-structural`` (``adapt=False``: the weights
    frozen, ``ann-structural``'s law).

    Raises:
        CheckpointError: a missing or damaged checkpoint, or another control period.
    """
    return controller_from_checkpoint(DEFAULT_CHECKPOINT, dt_s, voltage_limit_v, n_arms, adapt)
