"""A reinforcement-learning policy as a controller (registered as ``rl``).

Trained by reward on the Gymnasium environment ``armsim/ArmPosition-v0`` with
stable-baselines3 (``scripts/train_rl.py``, the ``rl`` extra), then exported to a numpy
network (``controllers.rl.policy``): running it needs neither torch nor gymnasium. The
shipped policy ``controllers/rl/policies/default.{json,npz}`` says in its JSON the command
that made it.
"""

from __future__ import annotations

from pathlib import Path

from controllers.rl.policy import (
    SAMPLE_EPS_S,
    MLPPolicy,
    PolicyError,
    RLController,
    load_policy,
    save_policy,
)

DEFAULT_POLICY = Path(__file__).resolve().parent / "policies" / "default.json"


def load_controller(path: Path | str | None = None, voltage_limit_v: float | None = None,
                    n_arms: int = 1) -> RLController:
    """The controller of a policy file (default: the shipped one)."""
    policy, spec, meta = load_policy(DEFAULT_POLICY if path is None else path)
    info = {"policy": meta["policy_file"], "algorithm": meta.get("algorithm"),
            "total_timesteps": meta.get("total_timesteps")}
    return RLController(policy, spec, meta["supply_voltage_v"], voltage_limit_v, info, n_arms)


def from_policy(dt_s: float, voltage_limit_v: float, policy: str | None = None,
                n_arms: int = 1) -> RLController:
    """The registry's factory: the controller of ``policy`` (default: the shipped one),
    called by the plant every ``dt_s``, which must divide the policy's sample time (it holds
    its output between samples); else, or for a bad policy file, raises PolicyError."""
    ctrl = load_controller(policy, voltage_limit_v, n_arms)
    ratio = ctrl.sample_time_s / dt_s
    if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) * dt_s > SAMPLE_EPS_S:
        raise PolicyError(f"the control period {dt_s:g} s does not divide the policy's sample "
                          f"time {ctrl.sample_time_s:g} s ({ctrl.info['policy']}); use "
                          f"{ctrl.sample_time_s:g} s or a divisor of it")
    return ctrl


__all__ = ["DEFAULT_POLICY", "MLPPolicy", "PolicyError", "RLController", "from_policy",
           "load_controller", "load_policy", "save_policy"]
