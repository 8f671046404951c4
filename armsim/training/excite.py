"""An excitation to record on a bench for :mod:`armsim.training.identify`, and the same run on
the simulated plant, so the pipeline can be tried end to end before touching hardware.

**The law** (what a rig plays, :class:`ExcitationLoop`), every sample k at time t_k::

    v_k = 0                                                    for t_k < rest_s
    v_k = clip(kp (target_k - y_k) + exc_k, -A, A)             while |y_k| <= limit
    v_k = clip(kp (target_k - y_k), -A, A)                     beyond the limit

a slow proportional position loop (kp = ``kp_v_per_rad``, no integral, no derivative) that
holds the arm near a target moving between random levels in +-``level_fraction`` x the angle
limit (raised-cosine moves lasting ``move_s``, holds of ``hold_s``, both uniform in their
ranges), with a multisine ``exc`` of
peak ``multisine_v`` added on top (random phases from the seed, a flat spectrum on a
0.1 Hz grid over ``band_hz``). The multisine is dropped while the arm is beyond +-``limit``,
so the loop alone brings it back; ``A`` bounds the voltage always. The holds move the arm
through the gravity range, up (motor driving) and down (gravity back-driving the gear); the
multisine gives speeds and accelerations; the rest at the start gives the twin its initial
angle. Why a loop and not an open-loop voltage: at stall this motor gives about 3 N*m per
volt at the joint against a gravity moment of 0.3-6 N*m, so an open-loop voltage of a few
tenths of a volt already swings an unknown arm over its limit.

:func:`plan` gives the target and multisine per sample (``excite.py --out plan.csv``: the
columns ``time_s, target_rad, excitation_v`` a rig's loop plays); :func:`simulate_record`
runs the law on a plant (encoder quantisation and noise from ``SensorParams``, optional
current-sensor noise) and returns the record a bench would have written.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from armsim.params import ArmParams, MotorParams, ParamError, SensorParams, SimConfig
from armsim.plant import Plant
from armsim.training.identify import Record

# issue 25's random plants: factors on the datasheet's R, Kt (= Ke), friction; ranges of
# the gear efficiency and the payload
RANDOM_RANGES = {"resistance_factor": (0.8, 1.5), "torque_constant_factor": (0.9, 1.1),
                 "coulomb_factor": (0.5, 3.0), "viscous_factor": (0.5, 3.0),
                 "gear_efficiency": (0.55, 0.9), "payload_kg": (0.0, 2.0)}
MAX_LIMIT_RAD = 1.4  # below horizontal: the fit replays the record open loop, stable there
# the bound on a plan's work: samples (the plant's steps of a simulated record, 3600 s at
# 1 ms) and sine evaluations (samples x the multisine's lines; 2e8 take a few seconds)
MAX_SAMPLES = 3_600_000
MAX_SINE_EVALUATIONS = 200_000_000


@dataclass(frozen=True)
class Excitation:
    """The excitation's settings (see the module docstring)."""

    duration_s: float = 20.0
    amplitude_v: float = 6.0  # |v| never exceeds this (the supply is 24 V)
    multisine_v: float = 2.0  # peak of the multisine
    band_hz: tuple[float, float] = (0.5, 5.0)
    angle_limit_rad: float = 1.0
    level_fraction: float = 0.8
    hold_s: tuple[float, float] = (0.1, 0.5)
    move_s: tuple[float, float] = (0.3, 1.0)
    kp_v_per_rad: float = 20.0
    rest_s: float = 0.5
    dt_s: float = 1e-3
    seed: int = 0

    def __post_init__(self) -> None:
        def check(name, ok, allowed):
            if not ok:
                raise ParamError(f"excitation {name} must be {allowed}, got "
                                 f"{getattr(self, name)!r}")

        pos = lambda v: isinstance(v, int | float) and math.isfinite(v) and v > 0  # noqa: E731
        check("duration_s", pos(self.duration_s) and self.duration_s <= 3600, "in (0, 3600] s")
        check("amplitude_v", pos(self.amplitude_v) and self.amplitude_v <= 1000,
              "in (0, 1000] V")
        check("multisine_v", isinstance(self.multisine_v, int | float)
              and 0 <= self.multisine_v <= self.amplitude_v, "in [0, amplitude_v]")
        lo, hi = self.band_hz
        check("band_hz", 0 < lo < hi <= 0.5 / self.dt_s, "0 < low < high <= the Nyquist "
              "frequency")
        check("angle_limit_rad", pos(self.angle_limit_rad)
              and self.angle_limit_rad <= MAX_LIMIT_RAD, f"in (0, {MAX_LIMIT_RAD}] rad (below "
              f"horizontal, where the open-loop replay of the fit is stable)")
        check("level_fraction", 0 <= self.level_fraction <= 1, "in [0, 1]")
        check("hold_s", 0 < self.hold_s[0] <= self.hold_s[1], "0 < min <= max")
        check("move_s", 0 < self.move_s[0] <= self.move_s[1], "0 < min <= max")
        check("kp_v_per_rad", pos(self.kp_v_per_rad), "> 0")
        check("rest_s", isinstance(self.rest_s, int | float) and 0 <= self.rest_s
              < self.duration_s, "in [0, duration_s)")
        check("dt_s", pos(self.dt_s) and self.dt_s <= 0.1, "in (0, 0.1] s")
        check("seed", isinstance(self.seed, int) and self.seed >= 0, "an integer >= 0")
        n, lines = self.n_samples, len(self.lines_hz)
        if n > MAX_SAMPLES or n * lines > MAX_SINE_EVALUATIONS:
            raise ParamError(f"excitation of {n:,} samples ({self.duration_s:g} s at "
                             f"{self.dt_s:g} s) x {lines:,} multisine lines "
                             f"({self.band_hz[0]:g}-{self.band_hz[1]:g} Hz every 0.1 Hz) is "
                             f"beyond the bound on work: at most {MAX_SAMPLES:,} samples and "
                             f"{MAX_SINE_EVALUATIONS:.0e} samples x lines; shorten the "
                             f"duration, lengthen the sample time or narrow the band")

    @property
    def n_samples(self) -> int:
        return round(self.duration_s / self.dt_s)

    @property
    def lines_hz(self) -> np.ndarray:
        """The multisine's frequencies: the 0.1 Hz grid inside the band (Hz)."""
        lo, hi = self.band_hz
        return np.arange(math.ceil(lo * 10), math.floor(hi * 10) + 1) / 10

    def to_dict(self) -> dict:
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def plan(exc: Excitation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(time_s, target_rad, excitation_v) per sample, all from ``default_rng(exc.seed)``."""
    rng = np.random.default_rng(exc.seed)
    n, dt = exc.n_samples, exc.dt_s
    t = np.arange(n) * dt
    # targets: rest, then moves between random levels with holds
    target = np.zeros(n)
    level, now = 0.0, exc.rest_s
    top = exc.level_fraction * exc.angle_limit_rad
    while now < exc.duration_s:
        new = float(rng.uniform(-top, top))
        hold = float(rng.uniform(*exc.hold_s))
        move = float(rng.uniform(*exc.move_s))
        i0 = np.searchsorted(t, now)
        i1 = np.searchsorted(t, now + move)
        s = (t[i0:i1] - now) / move
        target[i0:i1] = level + (new - level) * 0.5 * (1 - np.cos(np.pi * s))
        target[i1:] = new
        level, now = new, now + move + hold
    # multisine: a flat spectrum on a 0.1 Hz grid over the band, random phases, scaled to peak
    f = exc.lines_hz
    phase = rng.uniform(0, 2 * np.pi, len(f))
    ms = np.zeros(n)
    for fk, pk in zip(f, phase, strict=True):
        ms += np.sin(2 * np.pi * fk * t + pk)
    peak = np.max(np.abs(ms))
    ms *= exc.multisine_v / peak if peak > 0 else 0.0
    # fade the multisine in over 0.5 s after the rest, so the start is gentle
    fade = np.clip((t - exc.rest_s) / 0.5, 0.0, 1.0)
    ms *= 0.5 * (1 - np.cos(np.pi * fade))
    return t, target, ms


class ExcitationLoop:
    """The law of the module docstring as a controller for ``Plant.run`` (one arm): it
    also keeps the readings it was given (``measured``), the record's angle column."""

    name = "excitation"

    def __init__(self, exc: Excitation) -> None:
        self.exc = exc
        self.t, target, ms = plan(exc)
        self._target, self._ms = target.tolist(), ms.tolist()
        self.measured: list[float] = []

    def reset(self) -> None:
        self.measured = []

    def compute(self, t_s: float, reference_rad: float, measured_rad: float) -> float:
        e = self.exc
        k = len(self.measured)
        self.measured.append(measured_rad)
        if k >= len(self._target) or t_s < e.rest_s - 0.5 * e.dt_s:
            return 0.0
        v = e.kp_v_per_rad * (self._target[k] - measured_rad)
        if abs(measured_rad) <= e.angle_limit_rad:
            v += self._ms[k]
        return max(-e.amplitude_v, min(e.amplitude_v, v))


def simulate_record(exc: Excitation, arm: ArmParams | None = None,
                    motor: MotorParams | None = None, sensor: SensorParams | None = None, *,
                    current: bool = True, current_noise_a: float = 0.0,
                    physics_dt_s: float | None = None, seed: int | None = None
                    ) -> tuple[Record, dict]:
    """The excitation run on the plant: the record a bench would write (the applied
    voltage, the encoder's reading, and the current plus Gaussian noise of
    ``current_noise_a``, or no current), and a summary (peak current, angle range).

    The physics step is ``exc.dt_s`` unless ``physics_dt_s`` divides it; the sensor noise
    and the current noise are seeded from ``seed`` (default ``exc.seed``).
    """
    arm, motor, sensor = arm or ArmParams(), motor or MotorParams(), sensor or SensorParams()
    if not (isinstance(current_noise_a, int | float) and 0 <= current_noise_a <= 100):
        raise ParamError(f"current noise must be in [0, 100] A, got {current_noise_a!r}")
    seed = exc.seed if seed is None else seed
    h = exc.dt_s
    if physics_dt_s is not None:
        ratio = exc.dt_s / physics_dt_s
        if round(ratio) >= 1 and abs(ratio - round(ratio)) < 1e-9:
            h = physics_dt_s
    sim = SimConfig(physics_dt_s=h, control_dt_s=exc.dt_s, duration_s=exc.duration_s,
                    seed=seed)
    plant = Plant(arm, motor, sensor, sim)
    law = ExcitationLoop(exc)
    traj = plant.run(law, np.zeros(sim.n_steps))
    spc = sim.steps_per_control
    rows = np.arange(0, sim.n_steps, spc)
    volts = traj.voltage_v[rows]
    angle = np.array(law.measured[:len(rows)])
    i = None
    if current:
        rng = np.random.default_rng([seed, 1])
        i = traj.current_a[rows] + (rng.normal(0.0, current_noise_a, len(rows))
                                    if current_noise_a > 0 else 0.0)
    true_angle = traj.angle_rad
    summary = {"peak_current_a": float(np.max(np.abs(traj.current_a))),
               "rms_current_a": float(np.sqrt(np.mean(traj.current_a**2))),
               "angle_range_rad": [float(true_angle.min()), float(true_angle.max())],
               "peak_voltage_v": float(np.max(np.abs(volts)))}
    return Record(traj.time_s[rows], volts, angle, i, "simulated"), summary


def random_plant(seed: int, arm: ArmParams | None = None, motor: MotorParams | None = None
                 ) -> tuple[ArmParams, MotorParams]:
    """A plant drawn from :data:`RANDOM_RANGES` around ``arm`` and ``motor`` (default the
    datasheet's), from ``default_rng(seed)``: R, Kt (= Ke), Coulomb and viscous friction
    scaled, the gear efficiency and the payload drawn."""
    arm, motor = arm or ArmParams(), motor or MotorParams()
    rng = np.random.default_rng(seed)
    d = {k: float(rng.uniform(*v)) for k, v in RANDOM_RANGES.items()}
    kt = motor.torque_constant_nm_per_a * d["torque_constant_factor"]
    motor = replace(motor, resistance_ohm=motor.resistance_ohm * d["resistance_factor"],
                    torque_constant_nm_per_a=kt, back_emf_constant_v_s_per_rad=kt,
                    gear_efficiency=d["gear_efficiency"])
    arm = replace(arm, coulomb_friction_nm=arm.coulomb_friction_nm * d["coulomb_factor"],
                  viscous_damping_nm_s_per_rad=arm.viscous_damping_nm_s_per_rad
                  * d["viscous_factor"], payload_kg=d["payload_kg"])
    return arm, motor
