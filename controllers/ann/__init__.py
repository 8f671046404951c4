"""The supervised neural controller (MATLAB-style model reference control).

Run time (numpy only, no torch): :func:`load_controller` reads a checkpoint and returns an
:class:`ANNController` for ``ArmSim.run``. Training (torch) lives in ``controllers.ann.train``;
the command line is ``scripts/train_ann.py``.

Modules: ``data`` (identification data from ArmSim), ``plant`` (NARX plant model),
``train`` (controller network and BPTT through the frozen plant model), ``policy`` (the
run-time controller), ``checkpoint`` (save, load, validate).
"""

from __future__ import annotations

from pathlib import Path

from controllers.ann.checkpoint import CheckpointError, controller_from_checkpoint
from controllers.ann.policy import ANNController

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "default.json"


def load_controller(path: Path | str | None = None, dt_s: float | None = None,
                    voltage_limit_v: float | None = None) -> ANNController:
    """The neural controller of a checkpoint (default: the shipped one, 15 hidden units).

    Args:
        path: ``NAME.json``, ``NAME.npz``, ``NAME`` or a folder holding ``controller.json``;
            None for :data:`DEFAULT_CHECKPOINT`.
        dt_s: the sample time expected (s); None takes the checkpoint's. The simulation may
            call the controller at any period dividing it (it holds its output in between).
        voltage_limit_v: output clip (V); None for the supply it was trained with.

    Raises:
        CheckpointError: the checkpoint is missing, damaged or not one of ours (the message
            names the file and the problem), or was trained at another sample time.
    """
    return controller_from_checkpoint(DEFAULT_CHECKPOINT if path is None else path,
                                      voltage_limit_v=voltage_limit_v, dt_s=dt_s)


__all__ = ["ANNController", "CheckpointError", "DEFAULT_CHECKPOINT", "load_controller"]
