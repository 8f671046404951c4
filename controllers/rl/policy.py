"""The RL policy at run time: compiled (no torch, no stable-baselines3), sampled at its own
period, its observation built by ``armsim.envs.task.Observer`` exactly as in training.

The network is the deterministic actor of the trained agent (for PPO: the mean of its
Gaussian), applied to the observation normalised with the training statistics::

    x = clip((obs - mean) / sqrt(var + eps), -clip_obs, clip_obs)
    h = act(W_i h + b_i) for each hidden layer (act: tanh, or relu),  a = W_out h + b_out
    u = clip(a, -1, 1)            (or tanh(a) for a squashed actor such as SAC's)
    volts = clip(u * supply, -voltage_limit, +voltage_limit)

The law is :func:`rl_arm` (compiled, ``armsim.jit``): the hold between samples, the
observer's compiled step (``armsim.envs.task.observe_arm``) and the network
(:func:`mlp_of`, the one form of the actor: :meth:`MLPPolicy.__call__` calls it too); the
plant's compiled loop samples it (:meth:`RLController.compiled_law`) and ``compute`` calls the
same entry from Python.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import carray

from armsim.envs import task as _task
from armsim.envs.task import ObservationSpec, Observer
from armsim.jit import CompiledLaw, LawCall, address_of, clip, controller_cfunc, f8_array, kernel
from controllers import checkpoint as ckpt
from controllers.base import Controller
from controllers.checkpoint import CheckpointError

SAMPLE_EPS_S = 1e-6  # a call within this of the next sample instant counts as on it
OUTPUTS = ("clip", "tanh")
ACTIVATIONS = ("tanh", "relu")


@kernel
def mlp_of(net, x, a, b) -> float:
    """The actor's action for one observation ``x`` (n,), on the flat network ``net`` (see
    :meth:`MLPPolicy.flat`); ``a``, ``b`` scratch of the widest layer."""
    n_in, n_layers = int(net[0]), int(net[1])
    clip_obs, tanh_out, relu = net[2], net[3] != 0.0, net[4] != 0.0
    at = 5
    for j in range(n_in):  # the normalisation: mean, then 1 / sqrt(var + eps)
        a[j] = clip((x[j] - net[at + j]) * net[at + n_in + j], -clip_obs, clip_obs)
    at += 2 * n_in
    width = n_in
    for layer in range(n_layers):
        out = int(net[at])
        at += 1
        for o in range(out):
            z = 0.0
            for j in range(width):
                z += net[at + o * width + j] * a[j]
            z += net[at + out * width + o]
            if layer == n_layers - 1:
                b[o] = z
            elif relu:
                b[o] = z if z > 0.0 else 0.0
            else:
                b[o] = math.tanh(z)
        at += out * width + out
        width = out
        for o in range(out):
            a[o] = b[o]
    return math.tanh(a[0]) if tanh_out else clip(a[0], -1.0, 1.0)


@kernel
def _mlp_rows(net, x, width, out) -> None:
    a, b = np.empty(width), np.empty(width)
    for r in range(out.size):
        out[r] = mlp_of(net, x[r], a, b)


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
        object.__setattr__(self, "_flat", self.flat())

    @property
    def n_inputs(self) -> int:
        return self.obs_mean.shape[0]

    @property
    def hidden(self) -> list[int]:
        return [w.shape[0] for w in self.weights[:-1]]

    @property
    def width(self) -> int:
        """The widest layer (the compiled form's scratch)."""
        return max(self.n_inputs, *(w.shape[0] for w in self.weights))

    def flat(self) -> np.ndarray:
        """The network as :func:`mlp_of` reads it: (n_in, layers, clip_obs, tanh output, relu),
        the mean and 1 / sqrt(var + eps), then per layer (its width, W row by row, b)."""
        head = [self.n_inputs, len(self.weights), self.clip_obs, self.output == "tanh",
                self.activation == "relu"]
        parts = [np.array(head, dtype=float), self.obs_mean, self._scale]
        for w, b in zip(self.weights, self.biases, strict=True):
            parts += [np.array([w.shape[0]], dtype=float), np.ravel(w), b]
        return np.ascontiguousarray(np.concatenate(parts), dtype=float)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Actions in [-1, 1], (N,) for observations (N, n) (or (1,) for one of (n,))."""
        x = np.ascontiguousarray(np.atleast_2d(obs), dtype=float)
        out = np.zeros(x.shape[0])
        _mlp_rows(self._flat, x, self.width, out)
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        out = {"obs_mean": self.obs_mean, "obs_var": self.obs_var}
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            out[f"w{i}"], out[f"b{i}"] = w, b
        return out


# RLController.params: these settings, the observer's reference-model coefficients
# (Coefficients.vector()), then the network (MLPPolicy.flat); its state: these rows, then the
# observer's (armsim.envs.task), one column per arm
G_T, G_EPS, G_SUPPLY, G_VMAX, G_LIMIT, G_WIDTH, G_NET = range(7)
N_SETTINGS = 7
N_COEFFICIENTS = 15
S_K, S_HELD = range(2)  # the index of the next sample, the voltage held until it
OBS = 2
N_STATE = OBS + _task.N_OBSERVER_STATE


@kernel
def rl_arm(g, k, net, s, i, t_s, reference_rad, measured_rad, x, a, b):
    """Arm i's voltage (V) at ``t_s``: held until the next sample instant; there the
    observation (``armsim.envs.task.observe_arm``), the actor (:func:`mlp_of`) and the
    voltage. ``x`` (8,), ``a``, ``b`` scratch."""
    if t_s < s[S_K, i] * g[G_T] - g[G_EPS]:
        return s[S_HELD, i]
    if s[S_K, i] == 0.0:
        _task.reset_observer_arm(k, s, OBS, i, measured_rad)
    s[S_K, i] = max(s[S_K, i] + 1.0, math.floor(t_s / g[G_T] + 1e-9) + 1.0)
    _task.observe_arm(k, s, OBS, i, reference_rad, measured_rad, g[G_T], g[G_LIMIT], x)
    u = mlp_of(net, x, a, b)
    s[OBS + _task.O_ACTION, i] = u
    volts = clip(u * g[G_SUPPLY], -g[G_VMAX], g[G_VMAX])
    s[S_HELD, i] = volts
    return volts


@kernel
def _rl_all(g, k, net, s, t_s, reference, measured, out) -> None:
    width = int(g[G_WIDTH])
    x, a, b = np.empty(_task.N_OBSERVED), np.empty(width), np.empty(width)
    for i in range(out.size):
        out[i] = rl_arm(g, k, net, s, i, t_s, reference[i], measured[i], x, a, b)


def _rl_entry(n, t_s, reference, measured, volts, params, state):
    a = address_of(params)
    g = f8_array(a, N_SETTINGS)
    a += 8 * N_SETTINGS
    k = f8_array(a, N_COEFFICIENTS)
    a += 8 * N_COEFFICIENTS
    _rl_all(g, k, f8_array(a, int(g[G_NET])), carray(state, (N_STATE, n)), t_s,
            carray(reference, n), carray(measured, n), carray(volts, n))


_RL_CFUNC = controller_cfunc(_rl_entry)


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
        if self.observer.spec.privileged or self.observer.coefficients.size != N_COEFFICIENTS:
            raise CheckpointError("the compiled law takes the controller's observation only")
        net = policy.flat()
        settings = [self.sample_time_s, SAMPLE_EPS_S, self.supply_voltage_v,
                    self.voltage_limit_v, spec.integral_limit_rad_s, policy.width, net.size]
        self.params = np.concatenate([np.array(settings, dtype=float),
                                      self.observer.coefficients, net])
        self.state = np.zeros((N_STATE, self.n_arms))
        self.observer.state = self.state[OBS:]  # shared (again after unpickling)
        self._call: LawCall | None = None  # compute's entry, made at its first call
        self.reset()

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.observer.state = self.state[OBS:]

    def reset(self) -> None:
        self.state[:] = 0.0  # no sample yet (the observer starts at the first reading)

    def compute(self, t_s: float, reference_rad, measured_rad):
        if self._call is None:
            self._call = LawCall(self.compiled_law(), self.n_arms)
        return self._call(t_s, reference_rad, measured_rad)

    def compiled_law(self) -> CompiledLaw:
        """:func:`rl_arm` for the plant's compiled loop, on this controller's arrays."""
        return CompiledLaw(_RL_CFUNC(), self.params, self.state)

    def describe(self) -> dict:
        return {**super().describe(), "sample_time_s": self.sample_time_s,
                "hidden": self.policy.hidden, "supply_voltage_v": self.supply_voltage_v,
                "observation": self.spec.to_dict(), **self.info}
