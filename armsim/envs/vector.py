"""The native vector environment of ``armsim/ArmPosition-v0``: N arms in one MuJoCo model,
stepped by one ``mj_step`` per physics step, with the motor, encoder, observation and reward
laws on (N,) arrays (``armsim.envs.task.ArmTask``).

Sub-environment i behaves as ``ArmPositionEnv`` reset with seed ``seed + i`` (as
``SyncVectorEnv`` seeds its copies), to 1e-9 (``tests/test_env.py``). Every episode has the
same length and none terminates, so all arms end on the same step and restart together.
"""

from __future__ import annotations

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from armsim.envs.arm_position import _spaces, make_config
from armsim.envs.task import (
    ArmPositionConfig,
    ArmTask,
    EnvConfigError,
    check_reset_options,
    draw_episode,
)

MAX_ENVS = 4096


class ArmPositionVectorEnv(VectorEnv):
    """``num_envs`` arms of ArmPosition-v0 in one batched plant (see the module docstring).

    Args:
        num_envs: N, 1 to 4096.
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` (Gymnasium's default, as
            ``SyncVectorEnv``: the step after the last one returns the new episode's first
            observation, reward 0) or ``SAME_STEP`` (the last step returns the new episode's
            first observation, the final one in ``info["final_obs"]``).
        render_mode: None only (render one arm with ``ArmPositionEnv``).
        config, **options: as ``ArmPositionEnv``.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, autoreset_mode: AutoresetMode | str =
                 AutoresetMode.NEXT_STEP, render_mode: str | None = None,
                 config: ArmPositionConfig | None = None, **options) -> None:
        if not (isinstance(num_envs, int) and 1 <= num_envs <= MAX_ENVS):
            raise EnvConfigError(f"ArmPosition-v0: num_envs must be an integer in [1, "
                                 f"{MAX_ENVS}], got {num_envs!r}")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise EnvConfigError(f"ArmPosition-v0: autoreset_mode must be NextStep or "
                                 f"SameStep, got {autoreset_mode!r}") from None
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise EnvConfigError(f"ArmPosition-v0: autoreset_mode must be NextStep or "
                                 f"SameStep, got {autoreset_mode!r}")
        if render_mode is not None:
            raise EnvConfigError(f"ArmPosition-v0: the vector environment does not render "
                                 f"(render_mode {render_mode!r}); render one arm with "
                                 f"gymnasium.make(..., render_mode='rgb_array')")
        self.config = make_config(config, options)
        self.num_envs = num_envs
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        self.autoreset_mode = mode
        self.render_mode = None
        # One arm's task runs as floats: keep the batch an array even for N = 1.
        self.task = ArmTask(self.config, n_arms=max(num_envs, 2))
        self._pad = num_envs == 1
        self.single_observation_space, self.single_action_space = _spaces(self.config)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._rngs: list[np.random.Generator] | None = None
        self._needs_reset = np.zeros(num_envs, dtype=bool)
        self._started = False

    @property
    def plant(self):
        return self.task.plant

    def _rng_list(self, seed) -> list[np.random.Generator]:
        n = self.num_envs
        if seed is None:
            seeds = [None] * n
        elif isinstance(seed, int | np.integer):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise EnvConfigError(f"ArmPosition-v0: need one seed per environment "
                                     f"({n}), got {len(seeds)}")
        old = self._rngs
        out = []
        for i, s in enumerate(seeds):
            if s is None and old is not None:
                out.append(old[i])
            else:
                out.append(seeding.np_random(s)[0])
        return out

    def _start(self, options: dict):
        draws = [draw_episode(rng, self.config, options) for rng in self._rngs]
        if self._pad:
            draws = draws * 2
        obs, info = self.task.reset(draws)
        self._needs_reset[:] = False
        return self._cut(obs), self._infos(info)

    def _cut(self, x):
        return x[:1] if self._pad else x

    def _infos(self, info: dict) -> dict:
        n = self.num_envs
        out = {}
        mask = np.ones(n, dtype=bool)
        for k, v in info.items():
            out[k] = np.full(n, float(v)) if np.ndim(v) == 0 else np.array(v[:n], np.float64)
            out[f"_{k}"] = mask.copy()
        return out

    def reset(self, *, seed=None, options: dict | None = None):
        """Reset every arm (``seed``: an int gives arm i ``seed + i``, or one per arm)."""
        super().reset(seed=seed if isinstance(seed, int | np.integer) else None)
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is not None and not np.all(mask):
            raise EnvConfigError("ArmPosition-v0: the native vector environment resets all "
                                 "arms together (its episodes all end on the same step); "
                                 "reset_mask must be all True")
        self._options = check_reset_options(options)
        self._rngs = self._rng_list(seed)
        self._started = True
        return self._start(self._options)

    def step(self, actions):
        if not self._started:
            raise RuntimeError("ArmPosition-v0: call reset() before step()")
        n = self.num_envs
        if self.autoreset_mode == AutoresetMode.NEXT_STEP and self._needs_reset.any():
            obs, info = self._start({})
            zeros = np.zeros(n, dtype=bool)
            return obs, np.zeros(n), zeros, zeros.copy(), info
        a = np.asarray(actions, dtype=np.float64).reshape(n)
        if self._pad:
            a = np.concatenate([a, a])
        obs, reward, truncated, info = self.task.step(a)
        obs, reward = self._cut(obs), np.array(self._cut(reward), dtype=np.float64)
        infos = self._infos(info)
        terminations = np.zeros(n, dtype=bool)
        truncations = np.full(n, bool(truncated))
        if truncated:
            if self.autoreset_mode == AutoresetMode.NEXT_STEP:
                self._needs_reset[:] = True
            else:
                final_obs = np.empty(n, dtype=object)
                final_info = dict(infos)
                for i in range(n):
                    final_obs[i] = obs[i]
                obs, reset_info = self._start({})
                infos = {**reset_info, "final_obs": final_obs, "_final_obs": np.ones(n, bool),
                         "final_info": final_info, "_final_info": np.ones(n, bool)}
        return obs, reward, terminations, truncations, infos
