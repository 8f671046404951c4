"""Identification data for the plant model: the real plant (``armsim.plant.Plant``) driven at
the controller's sample time by a stabilising PID with random gains and added voltage
perturbations.

Each episode draws a payload uniformly in the payload range, a PID (gains drawn per episode),
a reference of random steps (half of the episodes pass the steps through the reference model
first, so the data also holds the smooth motions the trained controller will ask for) and a
perturbation voltage of random levels held for random intervals. The PID and the perturbation
run at ``sample_time_s`` (the simulation's ``control_dt_s``), so the voltage is held between
samples exactly as the neural controller's will be.

The dataset is one array per signal, shape ``(n_episodes, n_samples)``, sampled at the sample
instants: ``angle_rad[e, k]`` is the angle at ``k * Ts`` and ``voltage_v[e, k]`` the commanded
voltage held over ``[k Ts, (k + 1) Ts)``.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from armsim.errors import UserError
from armsim.io import atomic_write_bytes, atomic_write_json, npz_problem
from armsim.params import ArmParams, MotorParams, ParamError, SimConfig
from armsim.plant import Plant
from armsim.quantity import PAYLOAD_MASS
from armsim.reference_model import ReferenceModel
from controllers.base import Controller
from controllers.pid import PID

DATASET_ARRAYS = ("angle_rad", "voltage_v", "reference_rad", "payload_kg")
MAX_DATASET_BYTES = 4_000_000_000  # its arrays expanded (the default dataset: 1.3 MB)


class DatasetError(UserError):
    """A dataset file that cannot be used (the message names the file and the problem)."""


@dataclass(frozen=True)
class ExcitationConfig:
    """How the identification data are collected.

    Attributes:
        sample_time_s: controller sample time Ts (s); a whole multiple of the physics step.
        n_episodes: number of simulated episodes.
        episode_s: length of each episode (s).
        payload_range_kg: each episode's payload is uniform in this range (kg).
        reference_range_rad: random step levels are uniform in +-this (rad).
        hold_range_s: each reference level is held for a time uniform in this range (s).
        smooth_fraction: fraction of episodes whose steps are first filtered by the reference
            model (wn = 3 rad/s, zeta = 1).
        kp_range, ki_range, kd_range: the PID's gains, uniform per episode (V/rad,
            V/(rad*s), V/(rad/s)). Kd is kept small: at Ts = 20 ms a Kd of 11 V/(rad/s) is
            eight times the motor's own back-EMF damping and the loop chatters.
        perturbation_v: the perturbation's amplitude is uniform in [0, this] per episode (V).
        perturbation_hold_s: each perturbation level is held for a time uniform in this range.
        seed: the numpy Generator seed; the same seed gives the same dataset.
    """

    sample_time_s: float = 0.02
    n_episodes: int = 40
    episode_s: float = 20.0
    payload_range_kg: tuple[float, float] = (0.0, 1.0)
    reference_range_rad: float = 0.9
    hold_range_s: tuple[float, float] = (0.2, 2.5)
    smooth_fraction: float = 0.5
    kp_range: tuple[float, float] = (10.0, 40.0)
    ki_range: tuple[float, float] = (0.0, 20.0)
    kd_range: tuple[float, float] = (0.3, 3.0)
    perturbation_v: float = 3.0
    perturbation_hold_s: tuple[float, float] = (0.02, 0.5)
    seed: int = 0

    def __post_init__(self) -> None:
        fin, ts = math.isfinite, self.sample_time_s
        ranges = ("payload_range_kg", "hold_range_s", "kp_range", "ki_range", "kd_range",
                  "perturbation_hold_s")
        for name, ok, allowed in (
                ("sample_time_s", lambda v: fin(v) and 1e-3 <= v <= 1.0, "be in [0.001, 1] s"),
                ("n_episodes", lambda v: isinstance(v, int) and v >= 2, "be an integer >= 2"),
                ("episode_s", lambda v: fin(v) and v >= 10 * ts, "be at least 10 samples long"),
                *((n, lambda v: len(v) == 2 and fin(v[0]) and fin(v[1]) and 0.0 <= v[0] <= v[1],
                   "be (low, high) with 0.0 <= low <= high") for n in ranges),
                ("payload_range_kg", lambda v: v[1] <= PAYLOAD_MASS.high,
                 f"lie in {PAYLOAD_MASS.bounds_text} kg"),
                ("reference_range_rad", lambda v: 0 < v <= math.pi, "be in (0, pi]"),
                ("smooth_fraction", lambda v: 0 <= v <= 1, "be in [0, 1]"),
                ("perturbation_v", lambda v: fin(v) and 0 <= v <= 1000.0,
                 "be in [0, 1000] V (it is clipped to the supply)"),
                ("seed", lambda v: isinstance(v, int) and v >= 0, "be an integer >= 0")):
            value = getattr(self, name)
            if not ok(value):
                raise ParamError(f"{name} must {allowed}, got {value!r}")
        if self.hold_range_s[0] <= 0 or self.perturbation_hold_s[0] <= 0:
            raise ParamError("hold times must be > 0 s")

    @property
    def n_samples(self) -> int:
        """Samples per episode."""
        return round(self.episode_s / self.sample_time_s)

    def to_dict(self) -> dict:
        return asdict(self)


def random_steps(rng: np.random.Generator, n: int, dt_s: float, level_rad: float,
                 hold_range_s: tuple[float, float], initial: float = 0.0) -> np.ndarray:
    """Random levels uniform in +-level_rad, each held uniform in hold_range_s; n samples."""
    out = np.empty(n)
    k, value = 0, initial
    while k < n:
        hold = max(1, round(rng.uniform(*hold_range_s) / dt_s))
        out[k:k + hold] = value
        k += hold
        value = rng.uniform(-level_rad, level_rad)
    return out


class SampledReference:
    """A reference given at evenly spaced samples, held between them (for ``Plant.run``)."""

    def __init__(self, values_rad: np.ndarray, dt_s: float) -> None:
        self.values_rad = np.asarray(values_rad, dtype=float)
        self.dt_s = float(dt_s)

    def sample(self, t_s: np.ndarray) -> np.ndarray:
        k = np.floor(np.asarray(t_s, dtype=float) / self.dt_s + 1e-6).astype(int)
        return self.values_rad[np.clip(k, 0, len(self.values_rad) - 1)]


class ExcitationController(Controller):
    """A stabilising PID plus a perturbation voltage per sample (V, (n_samples,) or, for a PID
    of N arms, (n_samples, N)), clipped to the supply ``voltage_limit_v``; records what it
    commands. The simulation must call it at exactly its sample time ``dt_s``."""

    name = "excitation"

    def __init__(self, dt_s: float, voltage_limit_v: float, pid: PID,
                 perturbation_v: np.ndarray) -> None:
        super().__init__(dt_s, voltage_limit_v)
        self.pid = pid
        self.perturbation_v = np.asarray(perturbation_v, dtype=float)
        self.reset()

    def reset(self) -> None:
        self.pid.reset()
        self.commanded_v: list = []

    def compute(self, t_s: float, reference_rad, measured_rad):
        k = min(len(self.commanded_v), len(self.perturbation_v) - 1)
        u = self.pid.compute(t_s, reference_rad, measured_rad) + self.perturbation_v[k]
        vmax = self.voltage_limit_v
        u = max(-vmax, min(vmax, u)) if self.perturbation_v.ndim == 1 else np.clip(u, -vmax, vmax)
        self.commanded_v.append(u)
        return u


EPISODE_SETTINGS = ("payload_kg", "reference_rad", "kp", "ki", "kd", "perturbation_v")


def _draw_episodes(config: ExcitationConfig) -> dict[str, list]:
    """Every episode's random settings (one list each of ``EPISODE_SETTINGS``), drawn in order
    from ``default_rng(config.seed)``."""
    ts, n = config.sample_time_s, config.n_samples
    rng = np.random.default_rng(config.seed)
    refmodel = ReferenceModel()
    out = {k: [] for k in EPISODE_SETTINGS}
    for _ in range(config.n_episodes):
        payload = rng.uniform(*config.payload_range_kg)
        steps = random_steps(rng, n, ts, config.reference_range_rad, config.hold_range_s)
        r = refmodel.simulate(steps, ts) if rng.uniform() < config.smooth_fraction else steps
        kp, ki, kd = (rng.uniform(*config.kp_range), rng.uniform(*config.ki_range),
                      rng.uniform(*config.kd_range))
        amp = rng.uniform(0.0, config.perturbation_v)
        perturb = amp * random_steps(rng, n, ts, 1.0, config.perturbation_hold_s,
                                     initial=rng.uniform(-1.0, 1.0))
        for k, v in zip(EPISODE_SETTINGS, (float(payload), r, kp, ki, kd, perturb), strict=True):
            out[k].append(v)
    return out


ARMS_PER_RUN = 256  # episodes simulated side by side in one batched plant


def collect_dataset(config: ExcitationConfig, arm: ArmParams | None = None,
                    motor: MotorParams | None = None, progress: bool = False) -> dict:
    """Simulate the episodes; returns the arrays of ``DATASET_ARRAYS`` (see module doc).

    The episodes run side by side, one arm each, in batched plants of up to
    ``ARMS_PER_RUN`` arms (an arm of a batch follows a single-arm run of the same settings
    to 1e-9, ``tests/test_plant.py``).
    """
    motor = motor or MotorParams()
    ts, n, vmax = config.sample_time_s, config.n_samples, motor.supply_voltage_v
    episodes = _draw_episodes(config)
    out = {name: np.empty((config.n_episodes, n)) for name in DATASET_ARRAYS[:3]}
    out["payload_kg"] = np.array(episodes["payload_kg"])
    chunks = tqdm([slice(a, min(a + ARMS_PER_RUN, config.n_episodes))
                   for a in range(0, config.n_episodes, ARMS_PER_RUN)],
                  desc="identification data", unit="batch", disable=not progress)
    cfg = SimConfig(control_dt_s=ts, duration_s=config.episode_s, seed=config.seed)
    for chunk in chunks:
        eps = {k: v[chunk] for k, v in episodes.items()}
        m = len(eps["kp"])  # a single arm takes scalars, a batch arrays
        sim = Plant(arm=arm, motor=motor, config=cfg, n_arms=m)
        pid = PID(ts, vmax, n_arms=m, **{g: eps[g][0] if m == 1 else eps[g]
                                         for g in ("kp", "ki", "kd")})
        perturb = np.column_stack(eps["perturbation_v"]) if m > 1 else eps["perturbation_v"][0]
        ctrl = ExcitationController(ts, vmax, pid, perturb)
        payload = np.array(eps["payload_kg"]) if m > 1 else eps["payload_kg"][0]
        traj = sim.run(ctrl, [SampledReference(r, ts) for r in eps["reference_rad"]],
                       payload_events=[(0.0, payload)])
        angle = traj.columns["angle_rad"][::sim.config.steps_per_control][:n]  # (n, m)
        out["angle_rad"][chunk] = angle.T
        out["voltage_v"][chunk] = np.asarray(ctrl.commanded_v)[:n].reshape(n, m).T
        out["reference_rad"][chunk] = np.stack(eps["reference_rad"])
    return out


def dataset_sha256(data: dict) -> str:
    """A hash of the arrays' values (float64, C order), independent of the file format."""
    h = hashlib.sha256()
    for name in DATASET_ARRAYS:
        h.update(name.encode())
        h.update(np.ascontiguousarray(data[name], dtype=np.float64).tobytes())
    return h.hexdigest()


def dataset_summary(data: dict) -> dict:
    """Sizes and ranges covered (for manifests and reports)."""
    a, v, p = data["angle_rad"], data["voltage_v"], data["payload_kg"]
    return {"n_episodes": int(a.shape[0]), "samples_per_episode": int(a.shape[1]),
            "n_samples": int(a.size),
            "angle_range_rad": [float(a.min()), float(a.max())],
            "angle_p1_p99_rad": [float(np.percentile(a, 1)), float(np.percentile(a, 99))],
            "voltage_range_v": [float(v.min()), float(v.max())],
            "payload_range_kg": [float(p.min()), float(p.max())],
            "sha256": dataset_sha256(data)}


def save_dataset(path: Path | str, data: dict, config: ExcitationConfig,
                 provenance: dict | None = None) -> dict:
    """Write ``path`` (npz, no pickles) and ``path`` with suffix ``.json`` (its manifest:
    ``provenance`` (creation time, versions, commit: the caller's), the config, a summary)."""
    import io

    path = Path(path)
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: data[k] for k in DATASET_ARRAYS})
    atomic_write_bytes(path, buf.getvalue())
    info = {**(provenance or {}), "kind": "armsim-ann-identification-data",
            "config": config.to_dict(), "dataset": dataset_summary(data)}
    atomic_write_json(path.with_suffix(".json"), info)
    return info


def load_dataset(path: Path | str) -> dict:
    """Read a dataset written by :func:`save_dataset`; raises :class:`DatasetError`."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: dataset file not found")
    problem = npz_problem(path, MAX_DATASET_BYTES)
    if problem:
        raise DatasetError(f"{path}: {problem}")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: np.array(z[k]) for k in DATASET_ARRAYS}
    except KeyError as exc:
        raise DatasetError(f"{path}: missing array {exc}") from None
    except Exception as exc:  # zipfile / numpy errors for a file that is not an npz
        raise DatasetError(f"{path}: not a readable npz dataset ({type(exc).__name__})") from None
    shape = data["angle_rad"].shape
    if (len(shape) != 2 or data["voltage_v"].shape != shape
            or data["payload_kg"].shape != (shape[0],)):
        raise DatasetError(f"{path}: inconsistent array shapes")
    return data
