"""Randomised cases for training and robust tuning (domain randomisation).

A :class:`CaseDistribution` says where each case's numbers come from; :func:`draw` turns it
into ``armsim.evaluate.Cases``, one arm of a batched plant per case (labelled with the
factors, noise and payload switches drawn):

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
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from armsim.evaluate import Cases
from armsim.params import ArmParams, MotorParams, ParamError, SensorParams, SimConfig
from armsim.quantity import PAYLOAD_MASS
from armsim.references import RandomStepsReference

SEED_LOW = 2**32  # reference and noise seeds of random cases are drawn from [2^32, 2^62)
SWITCH_MARGIN_S = 2.0  # a payload switch is at least this far from either end of a case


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
        for name, low, high in (("payload_kg", 0.0, PAYLOAD_MASS.high),
                                ("friction_factor", 0.0, 100.0),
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
    labels = [{"friction_factor": float(f), "resistance_factor": float(r),
               "noise_std_rad": float(s), "switches": sw, "reference_seed": int(rs_)}
              for f, r, s, sw, rs_ in zip(fs, rs, noise, switches, ref_seeds, strict=True)]
    return Cases(arms, motors, sensors, refs, config, labels, events,
                 seeds=[int(s) for s in noise_seeds])
