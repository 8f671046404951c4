"""armsim: a MuJoCo single-link arm driven by a DC-motor electrical model.

Importing armsim sets ``MUJOCO_GL=egl`` (headless rendering) unless the user has set it (an
empty value counts as unset: MuJoCo would take it for glfw, which needs a display); it must
happen before ``mujoco`` is first imported. Where gymnasium is installed (the ``rl`` extra)
it also registers ``armsim/ArmPosition-v0`` (``armsim.envs``).
"""

import os

if not os.environ.get("MUJOCO_GL", "").strip():
    os.environ["MUJOCO_GL"] = "egl"

from armsim.params import ArmParams, MotorParams, ParamError, SensorParams, SimConfig  # noqa: E402

__version__ = "0.1.0"


def _register_envs() -> None:
    import importlib.util

    if importlib.util.find_spec("gymnasium") is not None:
        from armsim.envs import register

        register()


_register_envs()
__all__ = ["ArmParams", "MotorParams", "ParamError", "SensorParams", "SimConfig"]
