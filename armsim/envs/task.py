"""The arm-position task, written once for one arm (floats) and N arms (arrays): its settings,
the episode draw, the observation, the reward, and the stepping of one :class:`Plant`.

The Gymnasium environments (``armsim.envs.arm_position``, ``armsim.envs.vector``) are thin
shells over :class:`ArmTask`, and the RL controller (``controllers.rl``) builds its input with
the same :class:`Observer` from what any controller gets (time, reference, measured angle),
so a policy sees at run time exactly what it saw in training. Arm k of an N-arm task follows
a one-arm task with the same draws to 1e-9 (the plant's guarantee, ``tests/test_env.py``).

Nothing here imports gymnasium.

The observation at control sample k (the reference model runs at the control period T, exact
zero-order hold on r; ``z = (y_m, y_m')`` its state)::

    e_k     = y_m[k] - y[k]                       model error now (rad)
    I_k     = clip(I_{k-1} + e_k T, +-I_max)      its integral (rad*s), I_0 = 0
    z[k+1]  = A_d z[k] + B_d r[k]                 the model's next sample (known at k)
    obs_k   = (y[k], r[k], y_m[k+1], y_m'[k+1], y_m[k+1] - y[k], (y[k] - y[k-1]) / T,
               u[k-1], I_k)  [+ (true speed, current) if privileged]

and the reward of the step from k to k+1 (u the normalised action, theta the true angle)::

    reward = -((theta[k+1] - y_m[k+1]) / error_scale)^2 - effort_weight u_k^2
             - rate_weight (u_k - u_{k-1})^2
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np

from armsim import reference_model as _rm
from armsim.errors import UserError
from armsim.faults import Faults, PayloadChange, fault_from_dict
from armsim.jit import clip, helper, kernel
from armsim.ops import ops_for
from armsim.params import ArmParams, MotorParams, SensorParams, SimConfig
from armsim.plant import Plant
from armsim.quantity import PAYLOAD_MASS, check, declare, quantity_of
from armsim.reference_model import ReferenceModel
from armsim.references import (
    REFERENCE_TYPES,
    CsvReference,
    RandomStepsReference,
    StepReference,
)

ENV_NAME = "ArmPosition-v0"
REFERENCE_KINDS = ("random_steps", "step")
# (name, unit, meaning) of each observation entry, in order; the env's docstring table
OBS_FEATURES = (
    ("angle_rad", "rad", "measured (encoder) angle y[k]"),
    ("reference_rad", "rad", "reference r[k]"),
    ("model_next_rad", "rad", "reference-model output at the next sample y_m[k+1]"),
    ("model_next_rad_s", "rad/s", "reference-model speed at the next sample y_m'[k+1]"),
    ("model_error_rad", "rad", "y_m[k+1] - y[k]"),
    ("speed_estimate_rad_s", "rad/s", "(y[k] - y[k-1]) / T from the encoder"),
    ("previous_action", "1", "u[k-1], the last action (voltage / supply)"),
    ("error_integral_rad_s", "rad*s", "I[k], clipped integral of y_m - y"),
)
PRIVILEGED_FEATURES = (
    ("true_speed_rad_s", "rad/s", "joint speed from the simulator (privileged)"),
    ("current_a", "A", "armature current from the simulator (privileged)"),
)


class EnvConfigError(UserError):
    """A bad option of ArmPosition-v0 (one line: which option, what is allowed)."""


def _fail(msg: str) -> EnvConfigError:
    return EnvConfigError(f"{ENV_NAME}: {msg}")


def _pair(name: str, value, q) -> tuple[float, float]:
    """A pair (LO, HI) of the quantity ``q``, LO <= HI (each checked later by its bounds)."""
    if not (isinstance(value, Sequence) and not isinstance(value, str) and len(value) == 2):
        raise _fail(f"{name} must be a pair (LO, HI) ({q.unit}) in {q.bounds_text}, "
                    f"got {value!r}")
    problem = q.problem(value[0]) or q.problem(value[1])
    if problem:
        raise _fail(f"{name} {problem}")
    if value[0] > value[1]:
        raise _fail(f"{name} must have LO <= HI, got {value!r}")
    return float(value[0]), float(value[1])


@dataclass(frozen=True)
class ObservationSpec:
    """What decides the observation (stored with a trained policy, so its controller rebuilds
    the same :class:`Observer`).

    Attributes:
        sample_time_s: the control period T (s).
        reference_model: the second-order model the arm should follow.
        integral_limit_rad_s: bound on the error integral I (rad*s).
        privileged: append the true speed and current (a real controller has neither).
    """

    sample_time_s: float = 0.02
    reference_model: ReferenceModel = field(default_factory=ReferenceModel)
    integral_limit_rad_s: float = 0.2
    privileged: bool = False

    @property
    def features(self) -> tuple[tuple[str, str, str], ...]:
        return OBS_FEATURES + (PRIVILEGED_FEATURES if self.privileged else ())

    @property
    def size(self) -> int:
        return len(self.features)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["features"] = [f[0] for f in self.features]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ObservationSpec:
        d = {k: v for k, v in d.items() if k != "features"}
        d["reference_model"] = ReferenceModel(**d.get("reference_model", {}))
        return cls(**d)


# Observer.state rows (one column per arm): the reference model's state, its output and
# speed at the next sample, the last reading, the last action, the error integral
O_X0, O_X1, O_YM, O_VM, O_Y_PREV, O_ACTION, O_INTEGRAL = range(7)
N_OBSERVER_STATE = 7
N_OBSERVED = 8  # the features a controller can observe (OBS_FEATURES)
# the reference model's one recursion (armsim.reference_model), compiled inline
_rest_of, _step_of = helper(_rm.rest_of), helper(_rm.step_of)
_output_of, _velocity_of = helper(_rm.output_of), helper(_rm.velocity_of)


@helper
def reset_observer_arm(k, s, row, i, measured_rad) -> None:
    """Arm i's observer at rest at the reading (``k``: ``Coefficients.vector()``; its rows of
    the state ``s`` from ``row``)."""
    y = measured_rad
    s[row + O_X0, i], s[row + O_X1, i] = _rest_of(k, y)
    s[row + O_YM, i], s[row + O_VM, i], s[row + O_Y_PREV, i] = y, 0.0, y
    s[row + O_ACTION, i], s[row + O_INTEGRAL, i] = 0.0, 0.0


@helper
def observe_arm(k, s, row, i, reference_rad, measured_rad, dt, limit, out) -> None:
    """Arm i's observation (:data:`OBS_FEATURES`) into ``out`` (8,); the reference model steps
    one sample."""
    y, r = measured_rad, reference_rad
    ym = s[row + O_YM, i]
    integral = clip(s[row + O_INTEGRAL, i] + (ym - y) * dt, -limit, limit)
    speed = (y - s[row + O_Y_PREV, i]) / dt
    x0, x1 = s[row + O_X0, i], s[row + O_X1, i]
    x0, x1 = _step_of(k, x0, x1, r)
    ym_next, vm_next = _output_of(k, x0, x1), _velocity_of(k, x0, x1)
    s[row + O_X0, i], s[row + O_X1, i], s[row + O_YM, i] = x0, x1, ym_next
    s[row + O_VM, i], s[row + O_Y_PREV, i], s[row + O_INTEGRAL, i] = vm_next, y, integral
    out[0], out[1], out[2], out[3] = y, r, ym_next, vm_next
    out[4], out[5], out[6], out[7] = ym_next - y, speed, s[row + O_ACTION, i], integral


@kernel
def _reset_all(k, s, measured) -> None:
    for i in range(measured.size):
        reset_observer_arm(k, s, 0, i, measured[i])


@kernel
def _observe_all(k, s, reference, measured, dt, limit, out) -> None:
    for i in range(measured.size):
        observe_arm(k, s, 0, i, reference[i], measured[i], dt, limit, out[i])


class Observer:
    """The observation of one arm (floats) or N arms (arrays) from the reference, the
    encoder reading and the controller's own past action (see the module docstring).

    Call :meth:`reset` at the start of an episode, :meth:`observe` once at every control
    sample, and :meth:`act` with the action chosen from that observation. The law is
    :func:`observe_arm` (compiled, ``armsim.jit``), which ``controllers.rl`` samples inside
    the plant's compiled loop.
    """

    def __init__(self, spec: ObservationSpec, n_arms: int = 1) -> None:
        self.spec, self.n_arms = spec, n_arms
        self.dt = spec.sample_time_s
        self.coefficients = spec.reference_model.coefficients(self.dt).vector()
        self.state = np.zeros((N_OBSERVER_STATE, n_arms))
        self.reset(0.0)

    def _arms(self, value) -> np.ndarray:
        return np.ascontiguousarray(np.broadcast_to(np.asarray(value, dtype=float),
                                                    (self.n_arms,)))

    def _row(self, row: int):
        x = self.state[row]
        return float(x[0]) if self.n_arms == 1 else x.copy()

    model_rad = property(lambda self: self._row(O_YM),
                         doc="y_m at the next sample (after observe; at reset the reading)")
    model_rad_s = property(lambda self: self._row(O_VM), doc="y_m' at the next sample")
    previous_action = property(lambda self: self._row(O_ACTION), doc="the last action")
    integral = property(lambda self: self._row(O_INTEGRAL), doc="the error integral (rad*s)")

    def reset(self, measured_rad) -> None:
        """A new episode: the arm at rest, the reference model at rest at the reading."""
        _reset_all(self.coefficients, self.state, self._arms(measured_rad))

    def observe(self, reference_rad, measured_rad, true_speed_rad_s=None, current_a=None
                ) -> np.ndarray:
        """The observation at this sample, (n,) for one arm, (N, n) for N; advances the
        reference model by one sample."""
        out = np.zeros((self.n_arms, N_OBSERVED))
        _observe_all(self.coefficients, self.state, self._arms(reference_rad),
                     self._arms(measured_rad), self.dt, self.spec.integral_limit_rad_s, out)
        if self.spec.privileged:
            if true_speed_rad_s is None or current_a is None:
                raise ValueError("a privileged observation needs the true speed and current")
            out = np.column_stack([out, self._arms(true_speed_rad_s), self._arms(current_a)])
        return out[0] if self.n_arms == 1 else out

    def act(self, action) -> None:
        """Record the (clipped, normalised) action taken after the last observation."""
        self.state[O_ACTION] = action


@dataclass(frozen=True)
class EpisodeDraw:
    """What varies between episodes of one arm: drawn from the env's ``np_random``."""

    payload_kg: float
    reference: object  # a Reference
    noise_seed: int


def _reference_option(value):
    if isinstance(value, str):
        if value not in REFERENCE_KINDS:
            raise _fail(f"reference must be one of {', '.join(REFERENCE_KINDS)} or a "
                        f"Reference object (armsim.references), got {value!r}")
        return value
    if isinstance(value, StepReference | RandomStepsReference | CsvReference):
        return value
    if isinstance(value, dict):
        kind = value.get("kind")
        if kind not in REFERENCE_TYPES:
            raise _fail(f"reference dict needs a 'kind' in {', '.join(REFERENCE_TYPES)}, got "
                        f"{kind!r}")
        try:
            return REFERENCE_TYPES[kind](**{k: v for k, v in value.items() if k != "kind"})
        except (TypeError, ValueError) as exc:
            raise _fail(f"reference: {exc}") from None
    raise _fail(f"reference must be one of {', '.join(REFERENCE_KINDS)} or a Reference "
                f"object, got {value!r}")


def _params(cls, value, name: str):
    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    if isinstance(value, dict):
        try:
            return cls.from_dict(value)
        except (TypeError, ValueError) as exc:
            raise _fail(f"{name}: {exc}") from None
    raise _fail(f"{name} must be a {cls.__name__} or a dict of its fields, got {value!r}")


@dataclass(frozen=True)
class ArmPositionConfig:
    """The options of ``ArmPosition-v0``, each declared once with its unit, bounds and help
    (the table of docs/gymnasium.md and the flags of ``armsim train rl`` come from here),
    checked on construction. Bad values raise :class:`EnvConfigError` with one line."""

    payload_kg: float | tuple[float, float] = declare(
        (0.0, 1.0), quantity=PAYLOAD_MASS.with_(help="tip payload: a number (fixed) or a range "
                                                "(LO, HI) drawn per episode"))
    reference: object = "random_steps"
    reference_range_rad: tuple[float, float] = declare(
        (RandomStepsReference.low_rad, RandomStepsReference.high_rad), unit="rad",
        bounds=(-math.pi, math.pi),
        help="levels (LO, HI) of the random steps / the step")
    reference_hold_s: tuple[float, float] = declare(
        (RandomStepsReference.min_hold_s, RandomStepsReference.max_hold_s), unit="s",
        bounds=(1e-3, 1e4),
        help="hold (LO, HI) of each random step (\"step\": its time)")
    duration_s: float = declare(10.0, unit="s", bounds=(0, 3600), low_open=True,
                                help="episode length (a whole number of control periods)")
    control_dt_s: float = declare(0.02, unit="s", bounds=(0, 1.0), low_open=True,
                                  help="control period (a whole multiple of physics_dt_s)")
    physics_dt_s: float = declare(0.001, unit="s", bounds=(1e-5, 0.01),
                                  help="MuJoCo and motor step")
    noise_std_rad: float = declare(0.0, unit="rad", bounds=(0, 1.0),
                                   help="Gaussian encoder noise")
    encoder_counts: int = declare(SensorParams().counts_per_rev, bounds=(0, 10**9),
                                  help="encoder counts per joint revolution (0: exact)")
    faults: object = ()
    initial_angle_rad: float = declare(0.0, unit="rad", bounds=(-math.pi, math.pi),
                                       help="starting angle")
    privileged: bool = False
    error_scale_rad: float = declare(0.1, unit="rad", bounds=(0, 10.0), low_open=True,
                                     help="reward: the error that costs 1 per step")
    effort_weight: float = declare(0.01, bounds=(0, 1e3), help="reward weight of u^2")
    rate_weight: float = declare(0.0, bounds=(0, 1e3),
                                 help="reward weight of (u - u_prev)^2, against chatter")
    integral_limit_rad_s: float = declare(0.2, unit="rad*s", bounds=(0, 100.0),
                                          help="bound of the error integral")
    reference_model: object = field(default_factory=ReferenceModel)
    arm: object = None
    motor: object = None
    structures: tuple = ()

    def __post_init__(self) -> None:
        def put(name, value):
            object.__setattr__(self, name, value)

        for name in ("payload_kg", "reference_range_rad", "reference_hold_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and not isinstance(value, bool)
                    and name == "payload_kg"):
                put(name, _pair(name, value, quantity_of(type(self), name)))
        check(self, ENV_NAME, EnvConfigError, coerce=True)
        put("reference", _reference_option(self.reference))
        if self.reference_range_rad[0] == self.reference_range_rad[1]:
            raise _fail(f"reference_range_rad must have LO < HI, got "
                        f"{self.reference_range_rad!r}")
        ratio = self.control_dt_s / self.physics_dt_s
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise _fail(f"control_dt_s ({self.control_dt_s:g} s) must be a whole multiple of "
                        f"physics_dt_s ({self.physics_dt_s:g} s)")
        periods = self.duration_s / self.control_dt_s
        if periods < 1 - 1e-9 or abs(periods - round(periods)) > 1e-6:
            raise _fail(f"duration_s ({self.duration_s:g} s) must be a whole number (>= 1) of "
                        f"control periods ({self.control_dt_s:g} s)")
        if not isinstance(self.privileged, bool):
            raise _fail(f"privileged must be true or false, got {self.privileged!r}")
        rm = self.reference_model
        if isinstance(rm, dict):
            try:
                rm = ReferenceModel(**rm)
            except (TypeError, ValueError) as exc:
                raise _fail(f"reference_model: {exc}") from None
        if not isinstance(rm, ReferenceModel):
            raise _fail(f"reference_model must be a ReferenceModel or a dict of its fields, "
                        f"got {rm!r}")
        put("reference_model", rm)
        put("arm", _params(ArmParams, self.arm, "arm"))
        put("motor", _params(MotorParams, self.motor, "motor"))
        f = self.faults
        try:
            if isinstance(f, Faults):
                faults = f
            elif isinstance(f, list | tuple):
                faults = Faults(tuple(fault_from_dict(x) if isinstance(x, dict) else x
                                      for x in f))
            else:
                raise ValueError(f"expected a Faults, or a list of faults or fault dicts, "
                                 f"got {f!r}")
            faults.check_within(self.duration_s)
            faults.schedule(2, self.duration_s / 2, 1, self.motor.supply_voltage_v)
        except (TypeError, ValueError) as exc:
            raise _fail(f"faults: {exc}") from None
        if any(isinstance(e, PayloadChange) and e.time_s == 0 for e in faults.events):
            raise _fail("faults: a payload change at 0 s; set the starting payload with "
                        "payload_kg")
        put("faults", faults)
        put("structures", _structures(self.structures, self.arm))
        try:
            self.sim_config  # noqa: B018 - SimConfig checks the steps
        except ValueError as exc:
            raise _fail(str(exc)) from None

    @classmethod
    def check_names(cls, options: dict) -> None:
        """An unknown option name is one line listing the allowed ones."""
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(options) - set(names))
        if unknown:
            raise _fail(f"unknown option(s) {', '.join(unknown)}; allowed: {', '.join(names)}")

    @classmethod
    def from_options(cls, options: dict) -> ArmPositionConfig:
        """From keyword options (names checked first)."""
        cls.check_names(options)
        return cls(**options)

    def with_(self, **changes) -> ArmPositionConfig:
        return replace(self, **changes)

    @property
    def sim_config(self) -> SimConfig:
        return SimConfig(physics_dt_s=self.physics_dt_s, control_dt_s=self.control_dt_s,
                         duration_s=self.duration_s, initial_angle_rad=self.initial_angle_rad)

    @property
    def observation_spec(self) -> ObservationSpec:
        return ObservationSpec(self.control_dt_s, self.reference_model,
                               self.integral_limit_rad_s, self.privileged)

    @property
    def n_controls(self) -> int:
        """Control steps per episode."""
        return round(self.duration_s / self.control_dt_s)

    def describe(self) -> dict:
        """JSON-ready settings (for manifests and the policy file)."""
        ref = self.reference if isinstance(self.reference, str) else self.reference.describe()
        return {"payload_kg": self.payload_kg, "reference": ref,
                "reference_range_rad": list(self.reference_range_rad),
                "reference_hold_s": list(self.reference_hold_s), "duration_s": self.duration_s,
                "control_dt_s": self.control_dt_s, "physics_dt_s": self.physics_dt_s,
                "noise_std_rad": self.noise_std_rad, "encoder_counts": self.encoder_counts,
                "faults": self.faults.to_list(), "initial_angle_rad": self.initial_angle_rad,
                "privileged": self.privileged, "error_scale_rad": self.error_scale_rad,
                "effort_weight": self.effort_weight, "rate_weight": self.rate_weight,
                "integral_limit_rad_s": self.integral_limit_rad_s,
                "reference_model": self.reference_model.to_dict(),
                "arm": self.arm.to_dict(), "motor": self.motor.to_dict(),
                **({"structures": [dict(s) for s in self.structures]}
                   if self.structures else {})}

    def arm_structure(self, k: int, sensor: SensorParams) -> tuple[ArmParams, SensorParams]:
        """Arm ``k``'s parameters and sensor: ``arm`` and ``sensor`` with
        ``structures[k % len(structures)]`` applied (unchanged without structures)."""
        if not self.structures:
            return self.arm, sensor
        st = dict(self.structures[k % len(self.structures)])
        st.pop("name", None)
        delay = st.pop("delay_s", 0.0)
        arm = replace(self.arm, **st)
        return arm, (replace(sensor, delay_s=delay) if delay else sensor)


STRUCTURE_KEYS = ("name", "joint_stiffness_nm_per_rad", "joint_damping_nm_s_per_rad",
                  "backlash_rad", "delay_s")


def _structures(value, arm: ArmParams) -> tuple:
    """The ``structures`` option checked: a sequence of dicts with keys among
    :data:`STRUCTURE_KEYS` (arm i of an N-arm task takes entry ``i % len``), as a tuple of
    sorted (key, value) tuples; each must make valid ArmParams and SensorParams."""
    if not isinstance(value, list | tuple):
        raise _fail(f"structures must be a list of dicts, got {value!r}")
    out = []
    for d in value:
        d = dict(d) if isinstance(d, dict | tuple) else d
        if not isinstance(d, dict):
            raise _fail(f"structures: each entry must be a dict, got {d!r}")
        unknown = sorted(set(d) - set(STRUCTURE_KEYS))
        if unknown:
            raise _fail(f"structures: unknown key(s) {', '.join(unknown)}; allowed: "
                        f"{', '.join(STRUCTURE_KEYS)}")
        rest = {k: v for k, v in d.items() if k not in ("name", "delay_s")}
        try:
            replace(arm, **rest)
            SensorParams(delay_s=d.get("delay_s", 0.0))
        except (TypeError, ValueError) as exc:
            raise _fail(f"structures: {exc}") from None
        out.append(tuple(sorted(d.items())))
    return tuple(out)


RESET_OPTIONS = ("payload_kg", "reference")
# Random-step seeds drawn for episodes are >= 2^32, so an episode never replays a held-out
# reference of the project's evaluations (their seeds are small integers).
TRAIN_SEED_LOW = 2**32


def check_reset_options(options: dict | None) -> dict:
    """``reset(options=...)``: ``payload_kg`` (this episode's payload) and ``reference``
    (this episode's reference: a Reference or a kind)."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise _fail(f"reset options must be a dict, got {options!r}")
    unknown = sorted(set(options) - set(RESET_OPTIONS))
    if unknown:
        raise _fail(f"unknown reset option(s) {', '.join(unknown)}; allowed: "
                    f"{', '.join(RESET_OPTIONS)}")
    out = {}
    if "payload_kg" in options:
        problem = PAYLOAD_MASS.problem(options["payload_kg"])
        if problem:
            raise _fail(f"reset option payload_kg {problem}")
        out["payload_kg"] = float(options["payload_kg"])
    if "reference" in options:
        out["reference"] = _reference_option(options["reference"])
    return out


def draw_episode(rng: np.random.Generator, config: ArmPositionConfig,
                 options: dict | None = None) -> EpisodeDraw:
    """One arm's episode from its generator: payload (uniform in the range, or fixed), then
    the reference (random steps: a seed of at least ``TRAIN_SEED_LOW``; a step: its level
    and time), then the noise seed."""
    options = options or {}
    p = options.get("payload_kg", config.payload_kg)
    payload = float(rng.uniform(*p)) if isinstance(p, tuple) else p
    kind = options.get("reference", config.reference)
    (lo, hi), (h0, h1) = config.reference_range_rad, config.reference_hold_s
    a0 = config.initial_angle_rad
    if kind == "random_steps":
        ref = RandomStepsReference(seed=int(rng.integers(TRAIN_SEED_LOW, 2**62)), low_rad=lo,
                                   high_rad=hi,
                                   min_hold_s=h0, max_hold_s=h1, initial_rad=a0)
    elif kind == "step":
        level = float(rng.uniform(lo, hi))
        t_step = min(float(rng.uniform(h0, h1)), 0.5 * config.duration_s)
        ref = StepReference(a0, level, t_step)
    else:
        ref = kind
    return EpisodeDraw(payload, ref, int(rng.integers(2**31)))


class ArmTask:
    """N >= 1 arms of the task in one :class:`Plant`, all on the same clock: the episodes of
    all arms start and end together (fixed length, no termination).

    Args:
        config: the task's settings.
        n_arms: N (1: floats, else (N,) arrays).
        record: keep every physics step (for rendering and tests).
    """

    def __init__(self, config: ArmPositionConfig, n_arms: int = 1, record: bool = False
                 ) -> None:
        self.config, self.n_arms, self.record = config, n_arms, record
        sensor = SensorParams(counts_per_rev=config.encoder_counts,
                              noise_std_rad=config.noise_std_rad)
        arm = config.arm
        if config.structures:  # one structure per arm, cycled
            pairs = [config.arm_structure(k, sensor) for k in range(n_arms)]
            arm, sensor = [a for a, _ in pairs], [s for _, s in pairs]
            arm, sensor = (arm[0], sensor[0]) if n_arms == 1 else (arm, sensor)
        self.plant = Plant(arm, config.motor, sensor, config.sim_config, n_arms=n_arms)
        self.observer = Observer(config.observation_spec, n_arms)
        self.supply_v = config.motor.supply_voltage_v
        self._ops = ops_for(n_arms)
        self._j = self.n_controls = config.n_controls
        self._times = np.arange(0, config.sim_config.n_steps + 1,
                                config.sim_config.steps_per_control) * config.physics_dt_s

    def reset(self, draws: Sequence[EpisodeDraw]) -> tuple[np.ndarray, dict]:
        """Start an episode of every arm (one draw per arm)."""
        n = self.n_arms
        if len(draws) != n:
            raise ValueError(f"need one episode draw per arm ({n}), got {len(draws)}")
        cfg = self.config
        refs = [d.reference for d in draws]
        cols = np.column_stack([np.asarray(r.sample(self._times), dtype=float) for r in refs])
        self._refs = cols[:, 0].tolist() if n == 1 else cols
        payload = draws[0].payload_kg if n == 1 else np.array([d.payload_kg for d in draws])
        seeds = draws[0].noise_seed if n == 1 else [d.noise_seed for d in draws]
        ob = self.plant.reset(reference=refs[0] if n == 1 else refs, faults=cfg.faults,
                              payload_events=[(0.0, payload)], seed=seeds,
                              record=self.record)
        self._j = 0
        self.observer.reset(ob.measured_rad)
        obs = self._observe(ob)
        return obs, {"payload_kg": ob.payload_kg}

    @property
    def reference_rad(self):
        """The reference at the current control instant (float, or (N,))."""
        return self._refs[min(self._j, self.n_controls)]

    def _observe(self, ob) -> np.ndarray:
        return self.observer.observe(self._refs[self._j], ob.measured_rad, ob.velocity_rad_s,
                                     ob.current_a)

    def actions(self, action):
        """Normalised actions in [-1, 1]: a float for one arm, (N,) for N."""
        a = np.asarray(action, dtype=np.float64)
        if self.n_arms == 1:
            if a.size != 1:
                raise ValueError(f"expected one action, got shape {a.shape}")
            return self._ops.clip(float(a.reshape(())), -1.0, 1.0)
        return np.clip(a.reshape(self.n_arms), -1.0, 1.0)

    def step(self, action) -> tuple[np.ndarray, object, bool, dict]:
        """Hold the action for one control period: (obs, reward, truncated, info)."""
        if self._j >= self.n_controls:
            raise RuntimeError(f"{ENV_NAME}: the episode is over (truncated at "
                               f"{self.config.duration_s:g} s); call reset()")
        cfg = self.config
        u = self.actions(action)
        u_before = self.observer.previous_action
        self.observer.act(u)
        volts = u * self.supply_v
        ob = self.plant.step(volts)
        self._j += 1
        target = self.observer.model_rad
        e = (ob.angle_rad - target) / cfg.error_scale_rad
        du = u - u_before
        reward = -(e * e) - cfg.effort_weight * (u * u) - cfg.rate_weight * (du * du)
        info = {"time_s": ob.time_s, "angle_rad": ob.angle_rad, "model_rad": target,
                "voltage_v": volts}
        obs = self._observe(ob)
        return obs, reward, self._j >= self.n_controls, info
