"""A reinforcement-learning policy as a controller (registered as ``rl``).

Trained by reward on the Gymnasium environment ``armsim/ArmPosition-v0`` with
stable-baselines3 (``scripts/train_rl.py``, the ``rl`` extra), then exported to a numpy
network (``controllers.rl.policy``): running it needs neither torch nor gymnasium. The
shipped policy ``controllers/rl/policies/default.{json,npz}`` says in its JSON the command
that made it. ``rl-structural`` is the same law with the policy
``controllers/rl/policies/structural.{json,npz}``, trained with each arm of the vector env on
one of the robust cases' training structures (``--structures training``).
"""

from __future__ import annotations

from pathlib import Path

from controllers import checkpoint as ckpt
from controllers.checkpoint import CheckpointError
from controllers.rl.policy import MLPPolicy, RLController, load_policy, save_policy

DEFAULT_POLICY = Path(__file__).resolve().parent / "policies" / "default.json"
STRUCTURAL_POLICY = DEFAULT_POLICY.with_name("structural.json")


def load_controller(path: Path | str | None = None, voltage_limit_v: float | None = None,
                    n_arms: int = 1, dt_s: float | None = None) -> RLController:
    """The controller of a policy file (default: the shipped one); a call period ``dt_s``
    (None: not checked) must divide the policy's sample time (it holds its output between
    samples); else, or for a bad policy file, raises CheckpointError."""
    ck = load_policy(DEFAULT_POLICY if path is None else path)
    if dt_s is not None:
        ckpt.check_period(ck, dt_s)
    policy, spec = ck.built
    info = {"policy": str(ck.json_path), **ckpt.summary(ck.schema, ck.meta)}
    return RLController(policy, spec, ck.meta["supply_voltage_v"], voltage_limit_v, info,
                        n_arms)


def from_policy(dt_s: float, voltage_limit_v: float, policy: str | None = None,
                n_arms: int = 1) -> RLController:
    """The registry's factory: the controller of ``policy`` (default: the shipped one),
    called by the plant every ``dt_s`` (see :func:`load_controller`)."""
    return load_controller(policy, voltage_limit_v, n_arms, dt_s)


def from_structural_policy(dt_s: float, voltage_limit_v: float, policy: str | None = None,
                           n_arms: int = 1) -> RLController:
    """The registry's factory of ``rl-structural``: :func:`from_policy` with the shipped
    structural policy as its default."""
    return load_controller(policy or STRUCTURAL_POLICY, voltage_limit_v, n_arms, dt_s)


__all__ = ["DEFAULT_POLICY", "STRUCTURAL_POLICY", "CheckpointError", "MLPPolicy", "RLController",
           "from_policy", "from_structural_policy", "load_controller", "load_policy",
           "save_policy"]
