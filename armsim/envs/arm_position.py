"""``armsim/ArmPosition-v0``: Gymnasium environment of one DC-motor arm following a reference
through the second-order reference model (the study's task), over the plant's step API.

The task itself (options, episode draw, observation, reward) is ``armsim.envs.task``, shared
with the native vector environment (``armsim.envs.vector``) and the RL controller.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from armsim.envs.task import (
    ArmPositionConfig,
    ArmTask,
    EnvConfigError,
    check_reset_options,
    draw_episode,
)
from armsim.trajectory import ARM_COLUMNS, Trajectory

RENDER_FPS = 30


def _spaces(config: ArmPositionConfig) -> tuple[spaces.Box, spaces.Box]:
    n = config.observation_spec.size
    obs = spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)
    act = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
    return obs, act


def make_config(config: ArmPositionConfig | None, options: dict) -> ArmPositionConfig:
    """The config of the keyword options (or ``config`` with them changed)."""
    if config is None:
        return ArmPositionConfig.from_options(options)
    if not isinstance(config, ArmPositionConfig):
        raise EnvConfigError(f"ArmPosition-v0: config must be an ArmPositionConfig, got "
                             f"{config!r}")
    ArmPositionConfig.check_names(options)
    return config.with_(**options) if options else config


class ArmPositionEnv(gym.Env):
    """
    ## Description

    A single-link arm on a horizontal hinge (0 rad hangs down), driven through a 43:1 gearbox
    by a brushed DC motor (maxon RE 40, 24 V, 10 A drive limit; armature voltage -> current
    with R, L and back-EMF -> torque), simulated in MuJoCo with gravity, friction and a tip
    payload, with an 88064-count encoder. The agent sets the armature voltage every control
    period so that the arm follows the output of a second-order *reference model* (natural
    frequency 3 rad/s, critically damped) driven by a reference angle: the model-reference
    task of the study this project reproduces, on a physically honest plant. The physics
    step is 1 ms; the voltage is held over the control period (20 ms by default).

    Why 20 ms: it equals the arm's mechanical time constant (about 19 ms) and the study's
    neural controller's sample time; a 10 s episode is then 500 steps, so the discount
    (0.99 per step: a 2 s horizon, the reference model's settling time) spans one reference
    step. At 1 ms an episode would be 10,000 steps. A PI controller loses little at 20 ms
    (reference-model MSE 1.6e-5 against 1e-5 rad^2 at 1 ms).

    ## Action Space

    `Box(-1, 1, (1,), float32)`: the armature voltage as a fraction of the supply
    (`u * 24 V`); values outside [-1, 1] are clipped.

    | Num | Action | Min | Max | Unit |
    |-----|--------|-----|-----|------|
    | 0 | armature voltage / supply voltage | -1 | 1 | 1 (x 24 V) |

    ## Observation Space

    `Box(-inf, inf, (8,), float64)` (10 with `privileged=True`). Only what a real
    controller can measure or compute from the reference and the encoder: the reference
    model and the error integral run inside the controller, the speed is a difference of
    readings. `controllers.rl` builds the same vector with the same code at run time.

    | Num | Observation | Unit |
    |-----|-------------|------|
    | 0 | measured angle y[k] (encoder: quantisation, noise, faults) | rad |
    | 1 | reference r[k] | rad |
    | 2 | reference-model output at the next sample y_m[k+1] | rad |
    | 3 | reference-model speed at the next sample y_m'[k+1] | rad/s |
    | 4 | model error y_m[k+1] - y[k] | rad |
    | 5 | speed estimate (y[k] - y[k-1]) / T | rad/s |
    | 6 | previous action u[k-1] | 1 |
    | 7 | error integral I[k] = clip(I[k-1] + (y_m[k] - y[k]) T, +-integral_limit_rad_s) | rad*s |
    | 8 | true joint speed (only with `privileged=True`) | rad/s |
    | 9 | armature current (only with `privileged=True`) | A |

    `info`: at reset `payload_kg`; at each step `time_s`, the true `angle_rad`, the
    reference model's `model_rad` the reward compares it with, and `voltage_v` applied.

    ## Rewards

    Per step, from the true angle theta at the end of the period and the reference model's
    output y_m there:
    `-((theta - y_m) / error_scale_rad)^2 - effort_weight * u^2 - rate_weight * (u - u_prev)^2`,
    defaults `error_scale_rad=0.1`, `effort_weight=0.01`, `rate_weight=0`. A perfect
    follower at rest scores 0; a 0.1 rad error costs 1 per step.

    ## Starting State

    The arm at rest at `initial_angle_rad` (default 0, hanging), the motor current zero, the
    reference model at rest at the first reading. Per episode, from `np_random`: the payload
    (uniform in `payload_kg` when a range), the reference (random steps: a new seed, at
    least 2^32, so never one of the project's held-out references; a step: its level and
    time) and the seed of the encoder noise.

    ## Episode End

    No termination. The episode is truncated after `duration_s` (default 10 s, 500 steps);
    the truncation is the environment's own (no `TimeLimit` wrapper is needed).

    ## Arguments

    `gymnasium.make("armsim/ArmPosition-v0", **options)` after `import armsim` (or
    `ArmPositionEnv(**options)`; `config=ArmPositionConfig(...)` also works):

    The numeric options (`payload_kg`, `reference_range_rad`, `reference_hold_s`,
    `duration_s`, `control_dt_s`, `physics_dt_s`, `noise_std_rad`, `encoder_counts`,
    `initial_angle_rad`, `error_scale_rad`, `effort_weight`, `rate_weight`,
    `integral_limit_rad_s`) are declared with their units, bounds and defaults in
    `ArmPositionConfig`; their table is in docs/gymnasium.md. The others:

    | option | default | meaning |
    |--------|---------|---------|
    | `reference` | `"random_steps"` | `"random_steps"`, `"step"`, or a fixed Reference |
    | `faults` | `()` | plant faults every episode (`armsim.faults` objects or their dicts) |
    | `privileged` | `False` | append the true speed and current to the observation |
    | `reference_model` | wn 3 rad/s, zeta 1 | `ReferenceModel` or its dict |
    | `arm`, `motor` | datasheet values | `ArmParams`, `MotorParams` or dicts |
    | `render_mode` | `None` | `"rgb_array"`: 640x480 frames from `armsim.render` |

    `reset(options={"payload_kg": kg, "reference": ...})` fixes either for one episode. A
    bad option raises `armsim.envs.EnvConfigError` (a `ValueError`) with a one-line message.

    The native vector version (`gymnasium.make_vec("armsim/ArmPosition-v0", num_envs=N)`)
    steps N arms in one MuJoCo model (`armsim.envs.vector.ArmPositionVectorEnv`).

    ## Version History

    * v0: first version (armsim 0.1).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": RENDER_FPS}

    def __init__(self, render_mode: str | None = None,
                 config: ArmPositionConfig | None = None, **options) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise EnvConfigError(f"ArmPosition-v0: render_mode must be None or 'rgb_array', "
                                 f"got {render_mode!r}")
        self.config = make_config(config, options)
        self.render_mode = render_mode
        self.task = ArmTask(self.config, n_arms=1)
        self.observation_space, self.action_space = _spaces(self.config)
        self.render_width, self.render_height = 640, 480
        self._draw = None

    @property
    def plant(self):
        """The plant (``armsim.plant.Plant``) the environment steps."""
        return self.task.plant

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._draw = draw_episode(self.np_random, self.config, check_reset_options(options))
        obs, info = self.task.reset([self._draw])
        self._last = info
        return obs, info

    def step(self, action):
        if self._draw is None:
            raise RuntimeError("ArmPosition-v0: call reset() before step()")
        obs, reward, truncated, info = self.task.step(action)
        self._last = info
        return obs, float(reward), False, truncated, info

    def render(self):
        """The arm now, (480, 640, 3) uint8, through ``armsim.render.render_frames`` (it makes
        a renderer per call, about 0.4 s; for a whole episode, record and render once)."""
        if self.render_mode is None:
            gym.logger.warn("ArmPosition-v0: render() without render_mode; pass "
                            "render_mode='rgb_array'")
            return None
        from armsim.render import render_frames

        ob = self.plant.observe()
        r = self.task.reference_rad if self._draw is not None else 0.0
        row = {"reference_rad": r, "angle_rad": ob.angle_rad, "velocity_rad_s":
               ob.velocity_rad_s, "voltage_v": 0.0, "current_a": ob.current_a,
               "torque_nm": 0.0, "payload_kg": ob.payload_kg}
        traj = Trajectory(np.array([ob.time_s]),
                          {c: np.array([[float(row[c])]]) for c in ARM_COLUMNS})
        frames = render_frames(self.plant, traj, RENDER_FPS, self.render_width,
                               self.render_height)
        try:
            return next(frames)
        finally:
            frames.close()
