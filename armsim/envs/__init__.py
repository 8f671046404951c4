"""Gymnasium environments of the arm (the ``rl`` extra: ``pip install -e ".[rl]"``).

``import armsim`` registers ``armsim/ArmPosition-v0`` when gymnasium is installed, so
``gymnasium.make("armsim/ArmPosition-v0", payload_kg=0.5)`` and
``gymnasium.make_vec("armsim/ArmPosition-v0", num_envs=64)`` (the native vector env) work.
The task (``armsim.envs.task``) needs no gymnasium; the environment classes do.
"""

from __future__ import annotations

ENV_ID = "armsim/ArmPosition-v0"
ENTRY_POINT = "armsim.envs.arm_position:ArmPositionEnv"
VECTOR_ENTRY_POINT = "armsim.envs.vector:ArmPositionVectorEnv"
INSTALL_HINT = 'the Gymnasium environment needs the rl extra: pip install -e ".[rl]"'


def register() -> bool:
    """Register ``armsim/ArmPosition-v0`` with Gymnasium (once); False without gymnasium."""
    try:
        import gymnasium
    except ImportError:
        return False
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point=ENTRY_POINT,
                           vector_entry_point=VECTOR_ENTRY_POINT)
    return True


_LAZY = {"ArmPositionConfig": "task", "ArmTask": "task", "EnvConfigError": "task",
         "ObservationSpec": "task", "Observer": "task", "ArmPositionEnv": "arm_position",
         "ArmPositionVectorEnv": "vector"}


def __getattr__(name: str):
    """The classes, imported on first use (``import armsim`` stays light)."""
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    try:
        module = importlib.import_module(f"armsim.envs.{_LAZY[name]}")
    except ImportError as exc:
        if _LAZY[name] == "task":
            raise
        raise ImportError(f"{INSTALL_HINT} ({exc})") from None
    return getattr(module, name)


__all__ = ["ENV_ID", "register", *_LAZY]
