"""The RL policy at run time: plain numpy (no torch, no stable-baselines3), sampled at its own
period, its observation built by ``armsim.envs.task.Observer`` exactly as in training.

The network is the deterministic actor of the trained agent (for PPO: the mean of its
Gaussian), applied to the observation normalised with the training statistics::

    x = clip((obs - mean) / sqrt(var + eps), -clip_obs, clip_obs)
    h = act(W_i h + b_i) for each hidden layer (act: tanh, or relu),  a = W_out h + b_out
    u = clip(a, -1, 1)            (or tanh(a) for a squashed actor such as SAC's)
    volts = clip(u * supply, -voltage_limit, +voltage_limit)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from armsim.envs.task import ObservationSpec, Observer
from controllers import checkpoint as ckpt
from controllers.base import Controller
from controllers.checkpoint import CheckpointError

SAMPLE_EPS_S = 1e-6  # a call within this of the next sample instant counts as on it
OUTPUTS = ("clip", "tanh")
# Rows per matrix product: a (168, 64) x (64, 64) product made OpenBLAS start its threads,
# and on a busy 2-core machine that took 2-15 ms instead of 0.1 ms; blocks of 16 rows stay
# single-threaded.
ROW_BLOCK = 16
ACTIVATIONS = {"tanh": np.tanh, "relu": lambda x: np.maximum(x, 0.0)}


@dataclass(frozen=True)
class MLPPolicy:
    """A deterministic MLP actor with its observation normalisation (see the module
    docstring). ``weights[i]`` has shape (out, in)."""

    obs_mean: np.ndarray
    obs_var: np.ndarray
    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    epsilon: float = 1e-8
    clip_obs: float = 10.0
    output: str = "clip"
    activation: str = "tanh"

    def __post_init__(self) -> None:
        if self.output not in OUTPUTS:
            raise ValueError(f"output must be one of {OUTPUTS}, got {self.output!r}")
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {', '.join(ACTIVATIONS)}, got "
                             f"{self.activation!r}")
        n = self.obs_mean.shape[0]
        if self.obs_var.shape != (n,) or not self.weights:
            raise ValueError("observation statistics and layers do not fit")
        for w, b in zip(self.weights, self.biases, strict=True):
            if w.ndim != 2 or w.shape[1] != n or b.shape != (w.shape[0],):
                raise ValueError(f"layer shapes {w.shape}, {b.shape} do not follow {n} inputs")
            n = w.shape[0]
        if n != 1:
            raise ValueError(f"the last layer must give one action, gives {n}")
        object.__setattr__(self, "_scale", 1.0 / np.sqrt(self.obs_var + self.epsilon))

    @property
    def n_inputs(self) -> int:
        return self.obs_mean.shape[0]

    @property
    def hidden(self) -> list[int]:
        return [w.shape[0] for w in self.weights[:-1]]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Actions in [-1, 1], (N,) for observations (N, n) (or (1,) for one of (n,))."""
        x = np.atleast_2d(obs)
        if x.shape[0] > ROW_BLOCK:
            return np.concatenate([self(x[i:i + ROW_BLOCK])
                                   for i in range(0, x.shape[0], ROW_BLOCK)])
        x = np.clip((x - self.obs_mean) * self._scale, -self.clip_obs, self.clip_obs)
        act = ACTIVATIONS[self.activation]
        for w, b in zip(self.weights[:-1], self.biases[:-1], strict=True):
            x = act(x @ w.T + b)
        a = (x @ self.weights[-1].T + self.biases[-1])[:, 0]
        return np.tanh(a) if self.output == "tanh" else np.clip(a, -1.0, 1.0)

    def arrays(self) -> dict[str, np.ndarray]:
        out = {"obs_mean": self.obs_mean, "obs_var": self.obs_var}
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            out[f"w{i}"], out[f"b{i}"] = w, b
        return out


def _check(meta: dict, arrays: dict, fail: ckpt.Fail) -> tuple[MLPPolicy, ObservationSpec]:
    try:
        net = meta["network"]
        n = int(net["layers"])
        policy = MLPPolicy(arrays["obs_mean"], arrays["obs_var"],
                           tuple(arrays[f"w{i}"] for i in range(n)),
                           tuple(arrays[f"b{i}"] for i in range(n)),
                           float(net["epsilon"]), float(net["clip_obs"]), net["output"],
                           net["activation"])
        spec = ObservationSpec.from_dict(meta["observation"])
        supply = float(meta["supply_voltage_v"])
    except (KeyError, TypeError, ValueError) as exc:
        raise fail(f"damaged policy: {type(exc).__name__}: {exc}") from None
    if spec.size != policy.n_inputs:
        raise fail(f"the network takes {policy.n_inputs} inputs, the observation has "
                   f"{spec.size}")
    if not (math.isfinite(supply) and supply > 0):
        raise fail(f"supply_voltage_v must be > 0, got {supply!r}")
    ckpt.check_number({"sample_time_s": spec.sample_time_s}, "sample_time_s", 10.0, fail)
    return policy, spec


SCHEMA = ckpt.Schema(
    format="armsim-rl-policy", version=1, default_name="policy",
    required=("network", "observation", "supply_voltage_v"),
    summary=("algorithm", "total_timesteps"),
    period_key="observation.sample_time_s", period_noun="policy's sample time",
    period_binds="divides", period_why="its observation is sampled at", check=_check)
FORMAT = SCHEMA.format


def save_policy(path: Path | str, policy: MLPPolicy, spec: ObservationSpec,
                supply_voltage_v: float, meta: dict) -> Path:
    """Write the weights, then the metadata (``controllers.checkpoint``); returns the JSON
    path."""
    return ckpt.save(SCHEMA, path, policy.arrays(), {
        "observation": spec.to_dict(), "supply_voltage_v": float(supply_voltage_v),
        "network": {"hidden": policy.hidden, "activation": policy.activation,
                    "output": policy.output, "epsilon": policy.epsilon,
                    "clip_obs": policy.clip_obs, "layers": len(policy.weights)}, **meta})


def load_policy(path: Path | str) -> ckpt.Checkpoint:
    """Read and check a policy file; its ``built`` is (network, observation spec).

    Raises:
        CheckpointError: missing, damaged or altered files, or not an armsim RL policy.
    """
    return ckpt.load(SCHEMA, path)


class RLController(Controller):
    """A trained policy as a voltage controller; recomputes only at its sample instants
    (``spec.sample_time_s``) and holds its voltage in between, so the plant may call it at any
    period that divides the sample time. With ``n_arms`` > 1 each arm has its own observer
    state and the network runs on all of them in one matrix product.

    Args:
        spec: the observation the policy was trained on.
        supply_voltage_v: the voltage of action 1 in training (V).
        voltage_limit_v: output clip (V); defaults to the supply.
        info: what :meth:`describe` adds.

    Raises:
        CheckpointError: a policy trained on privileged observations (true speed and current),
            which a controller does not get.
    """

    name = "rl"

    def __init__(self, policy: MLPPolicy, spec: ObservationSpec, supply_voltage_v: float,
                 voltage_limit_v: float | None = None, info: dict | None = None,
                 n_arms: int = 1) -> None:
        super().__init__(spec.sample_time_s, voltage_limit_v or supply_voltage_v)
        if spec.privileged:
            raise CheckpointError("this policy was trained with privileged observations (true "
                              "speed and current); a controller sees only the encoder")
        if policy.n_inputs != spec.size:
            raise CheckpointError(f"the network takes {policy.n_inputs} inputs, the observation "
                              f"has {spec.size}")
        self.policy, self.spec = policy, spec
        self.sample_time_s = spec.sample_time_s
        self.supply_voltage_v = float(supply_voltage_v)
        self.reference_model = spec.reference_model
        self.info = dict(info or {})
        self.n_arms = int(n_arms)
        self.observer = Observer(spec, self.n_arms)
        self.reset()

    def reset(self) -> None:
        self._k = 0  # index of the next sample
        self._held = 0.0 if self.n_arms == 1 else np.zeros(self.n_arms)

    def compute(self, t_s: float, reference_rad, measured_rad):
        if t_s < self._k * self.sample_time_s - SAMPLE_EPS_S:
            return self._held
        if self._k == 0:
            self.observer.reset(measured_rad)
        self._k = max(self._k + 1, math.floor(t_s / self.sample_time_s + 1e-9) + 1)
        u = self.policy(self.observer.observe(reference_rad, measured_rad))
        if self.n_arms == 1:
            u = float(u[0])
        self.observer.act(u)
        vmax = self.voltage_limit_v
        volts = np.clip(u * self.supply_voltage_v, -vmax, vmax)
        self._held = float(volts) if self.n_arms == 1 else volts
        return self._held

    def describe(self) -> dict:
        return {**super().describe(), "sample_time_s": self.sample_time_s,
                "hidden": self.policy.hidden, "supply_voltage_v": self.supply_voltage_v,
                "observation": self.spec.to_dict(), **self.info}
