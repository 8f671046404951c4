"""Training a reinforcement-learning controller on ``armsim/ArmPosition-v0`` with
stable-baselines3 (the ``rl`` extra), and exporting it to the numpy policy of
``controllers.rl``.

PPO, not SAC: PPO is on-policy and learns from large batches of parallel episodes, which the
native vector environment gives almost for free (32 arms per ``mj_step``), so the 2 cores go
to a few large gradient steps per rollout; SAC makes one gradient step per transition, which
on 2 CPU cores caps it at a few hundred transitions per second. The exported policy is PPO's
deterministic actor (the mean of its Gaussian).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from armsim.envs.task import ArmPositionConfig
from armsim.errors import UserError
from armsim.params import ArmParams, SensorParams
from armsim.quantity import SEED, check, declare
from armsim.training.cases import TRAINING_STRUCTURES
from controllers.rl.policy import MLPPolicy

# The training's reward adds a rate term to the env's default: without it the policy
# chattered (about 280 V/s of voltage total variation on the held-out cases, against 3 V/s
# with it, at a lower ReferenceModelMSE).
TRAINING_ENV = {"rate_weight": 0.2}


@dataclass(frozen=True)
class RLTrainConfig:
    """One PPO training run.

    Attributes:
        total_timesteps: environment steps over all arms.
        n_envs: arms of the native vector environment.
        seed: seeds torch, the agent and the environment.
        n_steps, batch_size, n_epochs, learning_rate, gamma, gae_lambda, clip_range,
            ent_coef, log_std_init: PPO's settings (``stable_baselines3.PPO``).
        hidden: the actor's and critic's hidden layers (tanh).
        env: options of ArmPosition-v0 (``ArmPositionConfig`` fields; default
            :data:`TRAINING_ENV`, the env's defaults otherwise).
    """

    total_timesteps: int = declare(2_000_000, bounds=(1, 10**9),
                                   help="environment steps over all arms")
    n_envs: int = declare(32, bounds=(1, 4096), help="arms in the native vector environment")
    seed: int = declare(0, quantity=SEED.with_(help="seed of torch, the agent and the "
                                                    "environment"))
    n_steps: int = declare(256, bounds=(2, 100_000), help="PPO rollout steps per arm")
    batch_size: int = declare(1024, bounds=(2, 10**6), help="PPO minibatch")
    n_epochs: int = declare(10, bounds=(1, 1000), help="PPO epochs per rollout")
    learning_rate: float = declare(3e-4, bounds=(0, 1), low_open=True,
                                   help="PPO learning rate")
    gamma: float = declare(0.99, bounds=(0, 1), low_open=True, help="PPO discount")
    gae_lambda: float = declare(0.95, bounds=(0, 1), low_open=True, help="PPO GAE lambda")
    clip_range: float = declare(0.2, bounds=(0, 10), low_open=True, help="PPO clip range")
    ent_coef: float = declare(0.0, bounds=(0, 1), help="PPO entropy coefficient")
    log_std_init: float = declare(-1.0, bounds=(-10, 2), help="PPO initial log std")
    hidden: tuple[int, ...] = declare((64, 64), bounds=(1, 1024),
                                      help="hidden layers of actor and critic (tanh)")
    env: dict = field(default_factory=lambda: dict(TRAINING_ENV))

    def __post_init__(self) -> None:
        if isinstance(self.hidden, list):
            object.__setattr__(self, "hidden", tuple(self.hidden))
        if not self.hidden:
            raise UserError("RL training: hidden must hold at least one layer")
        check(self, "RL training", UserError)
        self.env_config  # noqa: B018 - the env's options are checked now

    @property
    def env_config(self) -> ArmPositionConfig:
        return ArmPositionConfig.from_options(dict(self.env))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["env"] = self.env_config.describe()
        return d


def structure_options(arm: ArmParams | None = None) -> list[dict]:
    """The env's ``structures`` option for the robust cases' :data:`TRAINING_STRUCTURES`
    (``armsim.training.cases``), each applied to ``arm`` (default: the datasheet arm) by
    ``Structure.apply``: arm i of the vector env on structure ``i % 6``."""
    base, sensor = arm or ArmParams(), SensorParams()
    out = []
    for st in TRAINING_STRUCTURES:
        a, s = st.apply(base, sensor)
        d = {"name": st.name}
        if a.flexible:
            d["joint_stiffness_nm_per_rad"] = a.joint_stiffness_nm_per_rad
            d["joint_damping_nm_s_per_rad"] = a.joint_damping_nm_s_per_rad
        if a.backlash_rad:
            d["backlash_rad"] = a.backlash_rad
        if s.delay_s:
            d["delay_s"] = s.delay_s
        out.append(d)
    return out


def make_vec_env(venv):
    """stable-baselines3's ``VecEnv`` over the native Gymnasium vector environment (in
    same-step autoreset: the final observation goes in ``terminal_observation`` with
    ``TimeLimit.truncated``, so PPO bootstraps the value of a truncated episode)."""
    from gymnasium.vector import AutoresetMode
    from stable_baselines3.common.vec_env import VecEnv

    if venv.autoreset_mode != AutoresetMode.SAME_STEP:
        raise ValueError("the adapter needs autoreset_mode SameStep")

    class GymnasiumVectorAdapter(VecEnv):
        def __init__(self) -> None:
            self.venv = venv
            super().__init__(venv.num_envs, venv.single_observation_space,
                             venv.single_action_space)

        def reset(self):
            seeds = None if self._seeds[0] is None else [int(s) for s in self._seeds]
            obs, _ = self.venv.reset(seed=seeds)
            self._reset_seeds()
            self._reset_options()
            return obs

        def step_async(self, actions) -> None:
            self._actions = actions

        def step_wait(self):
            obs, reward, term, trunc, info = self.venv.step(self._actions)
            done = term | trunc
            infos = [{} for _ in range(self.num_envs)]
            if done.any():
                for i in np.nonzero(done)[0]:
                    infos[i]["terminal_observation"] = info["final_obs"][i]
                    infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
            return obs, reward.astype(np.float32), done, infos

        def close(self) -> None:
            self.venv.close()

        def get_attr(self, attr_name, indices=None):
            return [getattr(self.venv, attr_name, None)] * len(self._get_indices(indices))

        def set_attr(self, attr_name, value, indices=None) -> None:
            setattr(self.venv, attr_name, value)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            raise NotImplementedError("the native vector environment has no sub-env methods")

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * len(self._get_indices(indices))

    return GymnasiumVectorAdapter()


def _progress(total: int, enabled: bool, log):
    """A stable-baselines3 callback (built here, so this module imports without the extra): a
    tqdm bar over the timesteps with the mean episode return; ``history``: (steps, return)."""
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    class Callback(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = tqdm(total=total, unit="step", disable=not enabled, desc="PPO",
                            smoothing=0.1)
            self.history: list[tuple[int, float]] = []

        def _on_step(self) -> bool:
            self.bar.update(self.training_env.num_envs)
            return True

        def _on_rollout_end(self) -> None:
            if buf := self.model.ep_info_buffer:
                mean = float(np.mean([e["r"] for e in buf]))
                self.history.append((int(self.num_timesteps), mean))
                self.bar.set_postfix(episode_return=f"{mean:.1f}")

        def _on_training_end(self) -> None:
            self.bar.close()
            if self.history:
                log(f"mean episode return {self.history[0][1]:.1f} -> "
                    f"{self.history[-1][1]:.1f} over {self.num_timesteps} steps")

    return Callback()


def build_agent(cfg: RLTrainConfig):
    """(PPO model, VecNormalize env) for ``cfg``, seeded."""
    import torch
    from gymnasium.vector import AutoresetMode
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from armsim.envs.vector import ArmPositionVectorEnv

    venv = ArmPositionVectorEnv(cfg.n_envs, autoreset_mode=AutoresetMode.SAME_STEP,
                                config=cfg.env_config)
    env = VecNormalize(VecMonitor(make_vec_env(venv)), norm_obs=True, norm_reward=True,
                       gamma=cfg.gamma)
    env.seed(cfg.seed)
    model = PPO("MlpPolicy", env, n_steps=cfg.n_steps, batch_size=cfg.batch_size,
                n_epochs=cfg.n_epochs, learning_rate=cfg.learning_rate, gamma=cfg.gamma,
                gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range, ent_coef=cfg.ent_coef,
                policy_kwargs={"net_arch": list(cfg.hidden), "activation_fn": torch.nn.Tanh,
                               "log_std_init": cfg.log_std_init},
                seed=cfg.seed, device="cpu", verbose=0)
    return model, env


def learn(cfg: RLTrainConfig, progress: bool = True, log=print):
    """Train PPO on ``cfg``; returns (the exported numpy policy, the trained steps, the
    mean-return history, seconds)."""
    t0 = time.perf_counter()
    model, env = build_agent(cfg)
    callback = _progress(cfg.total_timesteps, progress, log)
    model.learn(total_timesteps=cfg.total_timesteps, callback=callback)
    return export_sb3(model, env), int(model.num_timesteps), callback.history, \
        time.perf_counter() - t0


def rl_versions() -> dict:
    import gymnasium
    import stable_baselines3

    return {"gymnasium": gymnasium.__version__,
            "stable_baselines3": stable_baselines3.__version__}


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
