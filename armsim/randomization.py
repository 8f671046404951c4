"""Randomised cases for training and robust tuning (domain randomisation), and the loss they
are scored with.

A :class:`CaseDistribution` says where each case's numbers come from; :func:`draw` turns it
into :class:`Cases`, one arm of a batched plant per case:

* **plant**: Coulomb and viscous friction times a factor uniform in ``friction_factor``, the
  winding resistance times one uniform in ``resistance_factor`` (:func:`scaled_plant`, the
  same scaling as the scoreboard's variants);
* **payload** uniform in ``payload_kg`` at the start, switched to a new uniform payload up to
  ``max_switches`` times inside the sequence (each case draws 0..max_switches switches, at
  uniform times at least 2 s from either end);
* **sensor noise**: none in a share ``noise_free_fraction`` of the cases, else a standard
  deviation uniform in ``noise_std_rad`` (rad, on every reading, seeded per case);
* **reference**: ``RandomStepsReference`` (the arm at rest at 0 for the first hold, then levels
  uniform in ``level_rad`` held for uniform times in ``hold_s``), its seed drawn from
  [:data:`SEED_LOW`, 2^62): never one of the small seeds the scoreboard or the tuner use.

Everything is drawn from ``numpy.random.default_rng(seed)``: the same distribution gives the
same cases, bit for bit.

:func:`tracking_loss` scores a run on such cases, per arm (issue 12's loss)::

    log10(ReferenceModelMSE) + 0.25 log10(HoldOffset + 2e-5 rad)
        + 0.02 * RMS(dV/dt) / (1000 V/s) + 0.1 * max(0, PeakCurrent - 8 A)

the tracking of the reference model, the offset late in each hold (HoldOffset as
``armsim.metrics`` defines it: mean |y - y_model| over the last 0.2 s of each hold, mean over
the holds), a penalty on voltage changes, and one on current above 8 A. Logarithms, so that a
noise-free case (MSE near 1e-9) and a noisy one (near 1e-6) weigh alike.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from armsim.metrics import HOLD_END_WINDOW_S
from armsim.model import DEFAULT_XML
from armsim.params import ArmParams, MotorParams, ParamError, SensorParams, SimConfig
from armsim.plant import Plant
from armsim.reference_model import ReferenceModel
from armsim.references import RandomStepsReference

SEED_LOW = 2**32  # reference and noise seeds of random cases are drawn from [2^32, 2^62)
SWITCH_MARGIN_S = 2.0  # a payload switch is at least this far from either end of a case
LOSS_WEIGHTS = {"hold_offset": 0.25, "hold_offset_floor_rad": 2e-5,
                "voltage_rate_per_kv_s": 0.02, "current_per_a": 0.1, "current_free_a": 8.0}


def scaled_plant(arm: ArmParams, motor: MotorParams, friction_factor: float = 1.0,
                 resistance_factor: float = 1.0) -> tuple[ArmParams, MotorParams]:
    """The arm with Coulomb and viscous friction times ``friction_factor`` and the motor with
    its winding resistance times ``resistance_factor``."""
    f = friction_factor
    return (replace(arm, coulomb_friction_nm=f * arm.coulomb_friction_nm,
                    viscous_damping_nm_s_per_rad=f * arm.viscous_damping_nm_s_per_rad),
            replace(motor, resistance_ohm=resistance_factor * motor.resistance_ohm))


def _range(name: str, value, low: float = 0.0, high: float = math.inf) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ParamError(f"{name} must be a pair (low, high), got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and low <= lo <= hi <= high):
        raise ParamError(f"{name} must satisfy {low:g} <= low <= high <= {high:g}, got "
                         f"({lo:g}, {hi:g})")
    return lo, hi


@dataclass(frozen=True)
class CaseDistribution:
    """Where the numbers of random cases come from (see the module docstring).

    Attributes:
        n_cases: cases (arms) to draw.
        duration_s: length of each case (s).
        payload_kg: payload range (kg).
        max_switches: most payload switches inside one case.
        friction_factor: range of the factor on Coulomb and viscous friction.
        resistance_factor: range of the factor on the winding resistance.
        noise_std_rad: range of the sensor noise's standard deviation (rad).
        noise_free_fraction: share of the cases without sensor noise.
        level_rad: range of the reference levels (rad).
        hold_s: range of the hold times (s).
        seed: the generator's seed.
    """

    n_cases: int = 24
    duration_s: float = 20.0
    payload_kg: tuple[float, float] = (0.0, 1.5)
    max_switches: int = 1
    friction_factor: tuple[float, float] = (0.5, 2.5)
    resistance_factor: tuple[float, float] = (0.8, 1.5)
    noise_std_rad: tuple[float, float] = (0.0, 5e-3)
    noise_free_fraction: float = 1.0 / 3.0
    level_rad: tuple[float, float] = (-0.7, 0.7)
    hold_s: tuple[float, float] = (1.0, 6.0)
    seed: int = 0

    def __post_init__(self) -> None:
        for name, low, high in (("payload_kg", 0.0, 100.0), ("friction_factor", 0.0, 100.0),
                                ("resistance_factor", 1e-3, 100.0), ("noise_std_rad", 0.0, 1.0),
                                ("level_rad", -math.pi, math.pi), ("hold_s", 1e-3, 1e4)):
            object.__setattr__(self, name, _range(name, getattr(self, name), low, high))
        for name, v, lo in (("n_cases", self.n_cases, 1), ("max_switches", self.max_switches, 0),
                            ("seed", self.seed, 0)):
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= lo):
                raise ParamError(f"{name} must be an integer >= {lo}, got {v!r}")
        if not (isinstance(self.noise_free_fraction, int | float)
                and 0.0 <= self.noise_free_fraction <= 1.0):
            raise ParamError(f"noise_free_fraction must be in [0, 1], got "
                             f"{self.noise_free_fraction!r}")
        if self.max_switches and not self.duration_s > 2 * SWITCH_MARGIN_S:
            raise ParamError(f"payload switches need cases longer than "
                             f"{2 * SWITCH_MARGIN_S:g} s, got {self.duration_s!r}")
        SimConfig(duration_s=self.duration_s)  # checks the duration

    def to_dict(self) -> dict:
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict) -> CaseDistribution:
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


@dataclass
class Cases:
    """Drawn cases, one arm each (see :func:`draw`).

    Attributes:
        arms, motors, sensors: per-arm parameters (the starting payload in ``arms``).
        references: (n_steps, n) reference angles at every physics step (rad).
        payload_events: ``(time_s, payload of every arm from then on)`` for ``Plant.run``.
        noise_seeds: per-arm seeds of the sensor noise.
        friction_factor, resistance_factor, noise_std_rad: per arm, what was drawn.
        switches: per arm, ``[(time_s, payload_kg), ...]``, the starting payload at 0 s.
        config: the plant's configuration (duration, steps).
    """

    arms: list[ArmParams]
    motors: list[MotorParams]
    sensors: list[SensorParams]
    references: np.ndarray
    payload_events: list[tuple[float, np.ndarray]]
    noise_seeds: list[int]
    friction_factor: np.ndarray
    resistance_factor: np.ndarray
    noise_std_rad: np.ndarray
    switches: list[list[tuple[float, float]]]
    config: SimConfig
    _holds: list | None = field(default=None, repr=False)

    @property
    def n(self) -> int:
        return len(self.arms)

    def tiled(self, copies: int) -> Cases:
        """``copies`` copies side by side (arm j of copy c is arm c * n + j): the cases of a
        whole population of candidates in one plant."""
        return Cases(self.arms * copies, self.motors * copies, self.sensors * copies,
                     np.tile(self.references, (1, copies)),
                     [(t, np.tile(p, copies)) for t, p in self.payload_events],
                     self.noise_seeds * copies, np.tile(self.friction_factor, copies),
                     np.tile(self.resistance_factor, copies), np.tile(self.noise_std_rad, copies),
                     self.switches * copies, self.config)

    def plant(self, xml_path: Path | str = DEFAULT_XML, islands: bool = True) -> Plant:
        """The batched plant of these cases (build once, run many times); each arm its own
        constraint island by default (``Plant``'s ``islands``: unlike arms run faster)."""
        return Plant(self.arms, self.motors, self.sensors, self.config, xml_path,
                     seeds=self.noise_seeds, islands=islands)

    def run(self, plant: Plant, controller):
        """One closed-loop run of every case (the plant from :meth:`plant`)."""
        return plant.run(controller, self.references, payload_events=self.payload_events)

    def hold_ends(self) -> list[list[int]]:
        """Per arm, the index one past the last sample of each hold that follows a step."""
        if self._holds is None:
            self._holds = []
            for j in range(self.n):
                jumps = np.nonzero(np.abs(np.diff(self.references[:, j])) > 1e-6)[0] + 1
                bounds = [*jumps.tolist(), self.references.shape[0]]
                self._holds.append(list(zip(bounds[:-1], bounds[1:], strict=True)))
        return self._holds

    def describe(self) -> dict:
        return {"n_cases": self.n, "duration_s": self.config.duration_s,
                "friction_factor": self.friction_factor.tolist(),
                "resistance_factor": self.resistance_factor.tolist(),
                "noise_std_rad": self.noise_std_rad.tolist(),
                "payload_switches": [[list(s) for s in sw] for sw in self.switches]}


def draw(dist: CaseDistribution, arm: ArmParams | None = None,
         motor: MotorParams | None = None, sensor: SensorParams | None = None,
         config: SimConfig | None = None) -> Cases:
    """The cases of ``dist`` around the nominal ``arm``, ``motor``, ``sensor`` (defaults: the
    datasheet plant) with the physics step and control period of ``config``."""
    arm, motor = arm or ArmParams(), motor or MotorParams()
    sensor = sensor or SensorParams()
    config = replace(config or SimConfig(), duration_s=dist.duration_s, initial_angle_rad=0.0)
    rng = np.random.default_rng(dist.seed)
    n = dist.n_cases
    fs = rng.uniform(*dist.friction_factor, n)
    rs = rng.uniform(*dist.resistance_factor, n)
    noisy = rng.uniform(size=n) >= dist.noise_free_fraction
    noise = np.where(noisy, rng.uniform(*dist.noise_std_rad, n), 0.0)
    p0 = rng.uniform(*dist.payload_kg, n)
    n_switch = rng.integers(0, dist.max_switches + 1, n)
    switches = []
    for j in range(n):
        k = int(n_switch[j])
        times = np.sort(rng.uniform(SWITCH_MARGIN_S, dist.duration_s - SWITCH_MARGIN_S, k))
        kgs = rng.uniform(*dist.payload_kg, k)
        switches.append([(0.0, float(p0[j]))] + [(float(t), float(p))
                                                   for t, p in zip(times, kgs, strict=True)])
    ref_seeds = rng.integers(SEED_LOW, 2**62, n)
    noise_seeds = rng.integers(SEED_LOW, 2**62, n)
    t = np.arange(config.n_steps) * config.physics_dt_s
    refs = np.column_stack([
        RandomStepsReference(seed=int(s), low_rad=dist.level_rad[0], high_rad=dist.level_rad[1],
                             min_hold_s=dist.hold_s[0], max_hold_s=dist.hold_s[1]).sample(t)
        for s in ref_seeds])
    event_times = sorted({tk for sw in switches for tk, _ in sw[1:]})
    events = []
    for te in event_times:
        events.append((te, np.array([[p for tk, p in sw if tk <= te][-1] for sw in switches])))
    arms, motors = [], []
    for j in range(n):
        a, m = scaled_plant(replace(arm, payload_kg=float(p0[j])), motor, float(fs[j]),
                            float(rs[j]))
        arms.append(a)
        motors.append(m)
    sensors = [replace(sensor, noise_std_rad=float(s)) for s in noise]
    return Cases(arms, motors, sensors, refs, events, [int(s) for s in noise_seeds], fs, rs,
                 noise, switches, config)


def model_outputs(references: np.ndarray, dt_s: float, model: ReferenceModel | None = None,
                  y0: float = 0.0) -> np.ndarray:
    """The reference model's output for every column of ``references`` at once, from rest at
    ``y0``: the recursion of ``ReferenceModel.simulate`` on (n_steps, N) arrays."""
    sysd = (model or ReferenceModel()).discrete(dt_s)
    a, b = np.asarray(sysd.A, dtype=float), np.asarray(sysd.B, dtype=float).ravel()
    c = np.asarray(sysd.C, dtype=float).ravel()
    x = np.linalg.solve(np.eye(len(b)) - a, b * y0)[:, None] * np.ones(references.shape[1])
    out = np.empty_like(references, dtype=float)
    for k in range(references.shape[0]):
        out[k] = c @ x
        x = a @ x + b[:, None] * references[k]
    return out


def tracking_loss(cases: Cases, traj, y_model: np.ndarray) -> dict[str, np.ndarray]:
    """Issue 12's loss of every arm of a run on ``cases`` (see the module docstring), with its
    parts: ``ReferenceModelMSE``, ``HoldOffset``, ``VoltageRateRMS`` (V/s), ``PeakCurrent``
    (A) and ``loss``, each an (n,) array.

    Args:
        cases: the cases run (their hold boundaries).
        traj: the run's trajectory (``Cases.run``).
        y_model: the reference model's output on the same references (:func:`model_outputs`).
    """
    y, v, i = (traj.columns[c] for c in ("angle_rad", "voltage_v", "current_a"))
    dt = cases.config.physics_dt_s
    err = y - y_model
    mse = np.mean(err**2, axis=0)
    m = int(round(HOLD_END_WINDOW_S / dt))
    offset = np.empty(cases.n)
    for j, holds in enumerate(cases.hold_ends()):
        vals = [float(np.mean(np.abs(err[b - max(1, min(m, (b - a) // 2)):b, j])))
                for a, b in holds if b - a > 2]
        offset[j] = np.mean(vals) if vals else 0.0
    rate = np.sqrt(np.mean(np.diff(v, axis=0) ** 2, axis=0)) / dt
    peak = np.max(np.abs(i), axis=0)
    w = LOSS_WEIGHTS
    loss = (np.log10(mse) + w["hold_offset"] * np.log10(offset + w["hold_offset_floor_rad"])
            + w["voltage_rate_per_kv_s"] * rate / 1000.0
            + w["current_per_a"] * np.maximum(0.0, peak - w["current_free_a"]))
    return {"ReferenceModelMSE": mse, "HoldOffset": offset, "VoltageRateRMS": rate,
            "PeakCurrent": peak, "loss": loss}


# The random-step references of the new neural controller's selection gate
# (``controllers.ann_ff.train.random_gate``): neither the scoreboard's training seeds (100-115)
# nor its test seeds (900-903); the scoreboard flags them as seen by training.
SELECTION_SEEDS = tuple(range(2000, 2016))

# The cases the new neural controller's scalars are tuned on, and the robust baseline too
# (``tune_pid.py --cases randomized``): one definition for both.
TUNING_CASES = CaseDistribution(n_cases=24, seed=2024)
