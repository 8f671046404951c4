"""The RL controller's training API (``registry.trainer("rl")``): a trained stable-baselines3
agent to the numpy network of ``controllers.rl.policy`` (the ``rl`` extra), and the policy
files. PPO's actor (``mlp_extractor.policy_net`` + ``action_net``, the mean of its Gaussian,
clipped to [-1, 1] as ``predict(deterministic=True)`` does) and SAC's (``latent_pi`` + ``mu``,
squashed by tanh), with the observation statistics of a ``VecNormalize``."""

from __future__ import annotations

import numpy as np

from controllers.rl.policy import MLPPolicy, policy_paths, save_policy

__all__ = ["export_sb3", "policy_paths", "save_policy"]


def _linear_stack(modules) -> tuple[list, str]:
    from torch import nn

    layers, acts = [], set()
    for m in modules:
        if isinstance(m, nn.Linear):
            layers.append(m)
        elif isinstance(m, nn.Tanh):
            acts.add("tanh")
        elif isinstance(m, nn.ReLU):
            acts.add("relu")
        elif not isinstance(m, nn.Identity | nn.Flatten):
            raise ValueError(f"cannot export a {type(m).__name__} layer")
    if len(acts) > 1:
        raise ValueError(f"mixed activations {sorted(acts)}")
    return layers, acts.pop() if acts else "tanh"


def export_sb3(model, vec_normalize=None) -> MLPPolicy:
    """The deterministic actor of a PPO or SAC model with MLP policies, as numpy.

    Args:
        model: ``stable_baselines3.PPO`` or ``SAC`` (Box observations, one action in [-1, 1]).
        vec_normalize: the ``VecNormalize`` it was trained in (None: raw observations).
    """
    policy = model.policy
    if hasattr(policy, "mlp_extractor"):  # PPO / A2C
        if getattr(policy, "squash_output", False) or getattr(policy, "use_sde", False):
            raise ValueError("export supports PPO without gSDE and without squashing")
        hidden, act = _linear_stack(policy.mlp_extractor.policy_net)
        layers, output = [*hidden, policy.action_net], "clip"
    elif hasattr(policy, "actor") and hasattr(policy.actor, "mu"):  # SAC / TD3-like
        hidden, act = _linear_stack(policy.actor.latent_pi)
        layers, output = [*hidden, policy.actor.mu], "tanh"
    else:
        raise ValueError(f"cannot export a {type(policy).__name__}")
    weights = tuple(layer.weight.detach().cpu().double().numpy().copy() for layer in layers)
    biases = tuple(layer.bias.detach().cpu().double().numpy().copy() for layer in layers)
    n = weights[0].shape[1]
    if vec_normalize is not None and vec_normalize.norm_obs:
        rms = vec_normalize.obs_rms
        mean, var = np.asarray(rms.mean, float).copy(), np.asarray(rms.var, float).copy()
        eps, clip = float(vec_normalize.epsilon), float(vec_normalize.clip_obs)
    else:
        mean, var, eps, clip = np.zeros(n), np.ones(n), 0.0, np.inf
    return MLPPolicy(mean, var, weights, biases, eps, clip, output, act)
