"""Gain tuning on training references only: scipy's differential evolution, a whole population
per batched plant run.

:func:`tune` fits the gains of a vectorised controller (``pid``, ``pid2dof``) to one metric of
``armsim.metrics.tracking_metrics`` (default ReferenceModelMSE; SettledFraction is maximised,
every other metric minimised), averaged over the training cases: each of ``seeds``
(``RandomStepsReference`` with the suite's levels and holds, ``armsim.experiments.scoreboard``)
at each of ``payloads_kg``, on the nominal plant, ``duration_s`` each.

The optimiser is ``scipy.optimize.differential_evolution`` (seeded; ``vectorized=True``, so
each generation's whole population is one call: one batched plant with one arm per candidate
and case, per-arm gains, built once and reset every generation; ``updating="deferred"``,
``workers=1``; ``polish=False``, because a gradient polish on an objective that an encoder
quantises is noise; ``tol=0``, so it runs ``maxiter`` generations unless every candidate
of a generation has the same cost). Same spec, same
software: the same gains, bit for bit (``tests/test_tuning.py``).

Fairness: ``pid`` and ``pid2dof`` are tuned with the same default budget, bounds, metric and
cases (see ``controllers/gains/``). The default bounds (:data:`DEFAULT_BOUNDS`):

* ``kp`` in [0, 200] V/rad: at 200, an error of 0.12 rad already saturates the 24 V supply;
  more makes every step of the suite a bang-bang move, and turns the 5e-3 rad noise variant
  into a 1 V (std) voltage noise.
* ``ki`` in [0, 400] V/(rad*s): twice kp's bound per second, so the integrator can act on
  the time scale of the 1-3 s holds without being the loop's fastest term.
* ``kd`` in [0, 20] V/(rad/s): through the 5 ms derivative filter, the derivative's gain at
  high frequency is kd / 5 ms = 4000 V/rad at kd = 20, so 1e-3 rad of sensor noise already
  becomes volts of chatter (about 2000 V/s of VoltageTotalVariation at the study's kd = 11);
  the nominal plant the tuner sees has no noise and would not stop it.

:data:`TEST_SEEDS` are refused: tuning may only use :data:`TRAIN_SEEDS` (checked in
:class:`TuningSpec`, and again on the references of every plant run, :func:`objective`).

**Randomised cases** (``cases="randomized"``, ``tune_pid.py --cases randomized``): instead of
the nominal plant at the suite's references, the cases the neural-feedforward controller
``ann`` is tuned on (``armsim.randomization.TUNING_CASES``: friction x0.5-2.5, resistance
x0.8-1.5, payloads 0-1.5 kg switched inside a case, sensor noise 0-5e-3 rad, holds 1-6 s,
reference seeds >= 2^32, so none of the scoreboard's), scored by the same loss (metric
``TrackingLoss``, ``armsim.randomization.tracking_loss``): a baseline tuned with the care
the neural controller gets.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from armsim.errors import UserError
from armsim.experiments import registry
from armsim.experiments.scoreboard import (
    HIGHER_IS_BETTER,
    METRICS,
    TEST_SEEDS,
    TRAIN_SEEDS,
    suite_reference,
)
from armsim.metrics import tracking_metrics
from armsim.params import ArmParams, MotorParams, SensorParams, SimConfig
from armsim.plant import Plant
from armsim.randomization import TUNING_CASES, draw, model_outputs, tracking_loss
from armsim.reference_model import ReferenceModel

DEFAULT_BOUNDS = {"kp": (0.0, 200.0), "ki": (0.0, 400.0), "kd": (0.0, 20.0)}
DEFAULT_SEEDS = TRAIN_SEEDS[:3]
DEFAULT_PAYLOADS_KG = (0.0, 0.5, 1.0)  # the ANN's training range, 0-1 kg
MAX_ARMS = 20_000
CASE_SETS = ("suite", "randomized")
RANDOM_METRIC = "TrackingLoss"  # issue 12's loss on the randomised cases


@dataclass(frozen=True)
class TuningSpec:
    """What to tune, on which cases, with what budget.

    Attributes:
        controller: a registered vectorised controller (``pid``, ``pid2dof``).
        metric: the metric to optimise (a key of ``tracking_metrics``).
        bounds: ``name -> (low, high)`` of each tuned option; low == high fixes it.
        fixed: other options of the controller, not tuned.
        seeds: training reference seeds (a subset of TRAIN_SEEDS).
        payloads_kg: payloads of the training cases.
        duration_s: length of each training reference (s).
        maxiter: generations of differential evolution.
        popsize: population per tuned parameter (scipy's ``popsize``).
        seed: the optimiser's seed.
        cases: ``"suite"`` (seeds x payloads on the nominal plant) or ``"randomized"``
            (``armsim.randomization.TUNING_CASES``; ``seeds`` and ``payloads_kg`` unused,
            metric ``TrackingLoss``).
    """

    controller: str = "pid"
    metric: str = "ReferenceModelMSE"
    bounds: dict = field(default_factory=lambda: dict(DEFAULT_BOUNDS))
    fixed: dict = field(default_factory=dict)
    seeds: tuple[int, ...] = DEFAULT_SEEDS
    payloads_kg: tuple[float, ...] = DEFAULT_PAYLOADS_KG
    duration_s: float = 20.0
    maxiter: int = 30
    popsize: int = 10
    seed: int = 0
    cases: str = "suite"

    def __post_init__(self) -> None:
        if self.cases not in CASE_SETS:
            raise UserError(f"tuning: cases must be one of {', '.join(CASE_SETS)}, got "
                            f"{self.cases!r}")
        object.__setattr__(self, "bounds", {k: (float(lo), float(hi))
                                            for k, (lo, hi) in self.bounds.items()})
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        object.__setattr__(self, "payloads_kg", tuple(float(p) for p in self.payloads_kg))
        try:
            known = registry.options_of(self.controller)
            vectorised = registry.is_vectorized(self.controller)
        except UserError as exc:
            raise UserError(f"tuning: {exc}") from None
        if not vectorised:
            raise UserError(f"tuning: controller {self.controller} is not vectorised (it takes "
                            f"no n_arms): its population cannot run in one batched plant")
        for k, (lo, hi) in self.bounds.items():
            if k not in known:
                raise UserError(f"tuning: controller {self.controller} has no option {k!r}; "
                                f"its options: {', '.join(known)}")
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
                raise UserError(f"tuning: bounds of {k} must be finite with 0 <= LO <= HI, got "
                                f"{lo:g} {hi:g}")
        if not self.tuned:
            raise UserError("tuning: nothing to tune (every bound has LO == HI)")
        overlap = set(self.bounds) & set(self.fixed)
        if overlap:
            raise UserError(f"tuning: {', '.join(sorted(overlap))} both tuned and fixed")
        registry.check_options(self.controller, {**self.fixed, **self.fixed_bounds})
        if self.randomized:
            if self.metric != RANDOM_METRIC:
                raise UserError(f"tuning: on randomized cases the metric is {RANDOM_METRIC} "
                                f"(issue 12's loss), got {self.metric!r}")
        elif self.metric not in METRICS:
            raise UserError(f"tuning: unknown metric {self.metric!r}; allowed: "
                            f"{', '.join(METRICS)}")
        else:
            check_train_seeds(self.seeds)
        if not self.payloads_kg or any(not 0 <= p <= 100 for p in self.payloads_kg):
            raise UserError(f"tuning: payloads must be in [0, 100] kg, got "
                            f"{list(self.payloads_kg)}")
        SimConfig(duration_s=self.duration_s)
        for name, v, lo in (("maxiter", self.maxiter, 0), ("popsize", self.popsize, 1),
                            ("seed", self.seed, 0)):
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= lo):
                raise UserError(f"tuning: {name} must be an integer >= {lo}, got {v!r}")
        if self.population * self.n_cases > MAX_ARMS:
            raise UserError(f"tuning: {self.population} candidates x {self.n_cases} cases is "
                            f"more than {MAX_ARMS} arms in one plant; lower --popsize or the "
                            f"cases")

    @property
    def tuned(self) -> list[str]:
        """The tuned options, in the order of ``bounds``."""
        return [k for k, (lo, hi) in self.bounds.items() if lo < hi]

    @property
    def fixed_bounds(self) -> dict:
        return {k: lo for k, (lo, hi) in self.bounds.items() if lo == hi}

    @property
    def randomized(self) -> bool:
        return self.cases == "randomized"

    @property
    def n_cases(self) -> int:
        if self.randomized:
            return TUNING_CASES.n_cases
        return len(self.seeds) * len(self.payloads_kg)

    @property
    def population(self) -> int:
        """Candidates per generation (scipy: popsize x number of tuned parameters)."""
        return self.popsize * len(self.tuned)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["bounds"] = {k: list(v) for k, v in self.bounds.items()}
        d["seeds"], d["payloads_kg"] = list(self.seeds), list(self.payloads_kg)
        return d


def check_train_seeds(seeds) -> None:
    """Tuning may only use training seeds; a test seed is refused by name."""
    test = sorted(set(seeds) & set(TEST_SEEDS))
    if test:
        raise UserError(f"tuning: seeds {test} are the scoreboard's test seeds; tuning may only "
                        f"use the training seeds {TRAIN_SEEDS[0]}-{TRAIN_SEEDS[-1]}")
    other = sorted(set(seeds) - set(TRAIN_SEEDS))
    if other or not seeds:
        raise UserError(f"tuning: seeds {other or '(none)'} are not training seeds; tuning may "
                        f"only use {TRAIN_SEEDS[0]}-{TRAIN_SEEDS[-1]}")


class Objective:
    """The tuning cost of candidates: one batched plant run per call.

    Call with ``x`` of shape (n_tuned, S) (scipy's vectorised form; a 1-D ``x`` is one
    candidate) and get the S costs: the mean of the metric over the training cases (negated
    for a metric where higher is better; a candidate whose metric is undefined on every case
    costs ``inf``). ``last`` holds the per-candidate, per-case metric of the last call.
    """

    def __init__(self, spec: TuningSpec, sim: SimConfig | None = None,
                 arm: ArmParams | None = None, motor: MotorParams | None = None,
                 sensor: SensorParams | None = None) -> None:
        self.spec = spec
        self.sim = replace(sim or SimConfig(), duration_s=spec.duration_s,
                           initial_angle_rad=0.0)
        self.arm, self.motor = arm or ArmParams(), motor or MotorParams()
        self.sensor = sensor or SensorParams()
        self.cases = [(s, p) for s in spec.seeds for p in spec.payloads_kg]
        n = self.sim.n_steps
        t = np.arange(n) * self.sim.physics_dt_s
        self.references = {s: suite_reference(s) for s in spec.seeds}
        check_train_seeds([r.seed for r in self.references.values()])
        self._rows = {s: r.sample(t) for s, r in self.references.items()}
        self._plants: dict[int, Plant] = {}
        self._models: dict = {}
        self.calls = 0
        self.last: np.ndarray | None = None

    def plant(self, n_candidates: int) -> Plant:
        if n_candidates not in self._plants:
            arms = [replace(self.arm, payload_kg=p) for _ in range(n_candidates)
                    for _, p in self.cases]
            self._plants = {n_candidates: Plant(arms, self.motor, self.sensor, self.sim)}
        return self._plants[n_candidates]

    def metrics(self, x: np.ndarray) -> np.ndarray:
        """The metric of every candidate (rows) on every case (columns)."""
        spec = self.spec
        x = np.asarray(x, dtype=float)
        x = x[:, None] if x.ndim == 1 else x
        n_cand, n_cases = x.shape[1], len(self.cases)
        n = n_cand * n_cases
        plant = self.plant(n_cand)
        per_arm = {k: np.repeat(x[j], n_cases) for j, k in enumerate(spec.tuned)}
        options = {**spec.fixed, **spec.fixed_bounds}
        ctrl = registry.make_controller(spec.controller, self.sim.control_dt_s,
                                        plant.motors[0].supply_voltage_v, n, options,
                                        per_arm=per_arm)
        refs = np.column_stack([self._rows[s] for _ in range(n_cand) for s, _ in self.cases])
        traj = plant.run(ctrl, refs)
        rm = getattr(ctrl, "reference_model", None) or ReferenceModel()
        dt = self.sim.physics_dt_s
        limit = plant.motors[0].current_limit_a
        values = np.empty(n)
        for k in range(n):
            s = self.cases[k % n_cases][0]
            if (rm, s) not in self._models:
                self._models[(rm, s)] = rm.simulate(self._rows[s], dt, y0=0.0)
            a = traj.arm(k)
            values[k] = tracking_metrics(a.time_s, a.reference_rad, a.angle_rad, a.voltage_v,
                                         a.current_a, self._models[(rm, s)],
                                         current_limit_a=limit)[spec.metric]
        self.calls += 1
        return values.reshape(n_cand, n_cases)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        m = self.metrics(x)
        self.last = m
        sign = -1.0 if self.spec.metric in HIGHER_IS_BETTER else 1.0
        with np.errstate(invalid="ignore"):
            finite = np.isfinite(m)
            total = np.where(finite, m, 0.0).sum(axis=1)
            count = finite.sum(axis=1)
            cost = np.where(count > 0, sign * total / np.maximum(count, 1), np.inf)
        return cost if np.asarray(x).ndim > 1 else float(cost[0])


class RandomizedObjective:
    """The tuning cost on the randomised cases (``spec.cases == "randomized"``): issue 12's
    loss (``armsim.randomization.tracking_loss``), the mean over the cases, one batched plant
    run per call; the same interface as :class:`Objective`."""

    def __init__(self, spec: TuningSpec, sim: SimConfig | None = None,
                 arm: ArmParams | None = None, motor: MotorParams | None = None,
                 sensor: SensorParams | None = None) -> None:
        self.spec = spec
        self.cases = draw(TUNING_CASES, arm, motor, sensor, sim)
        self._plants: dict = {}
        self.calls = 0
        self.last: np.ndarray | None = None

    def plant(self, n_candidates: int):
        if n_candidates not in self._plants:
            tiled = self.cases.tiled(n_candidates)
            self._plants = {n_candidates: (tiled, tiled.plant(), model_outputs(
                tiled.references, tiled.config.physics_dt_s))}
        return self._plants[n_candidates]

    def metrics(self, x: np.ndarray) -> np.ndarray:
        """The loss of every candidate (rows) on every case (columns)."""
        spec = self.spec
        x = np.asarray(x, dtype=float)
        x = x[:, None] if x.ndim == 1 else x
        n_cand, n_cases = x.shape[1], self.cases.n
        tiled, plant, y_model = self.plant(n_cand)
        per_arm = {k: np.repeat(x[j], n_cases) for j, k in enumerate(spec.tuned)}
        ctrl = registry.make_controller(spec.controller, tiled.config.control_dt_s,
                                        plant.motors[0].supply_voltage_v, tiled.n,
                                        {**spec.fixed, **spec.fixed_bounds}, per_arm=per_arm)
        rm = getattr(ctrl, "reference_model", None) or ReferenceModel()
        if rm != ReferenceModel():
            y_model = model_outputs(tiled.references, tiled.config.physics_dt_s, rm)
        traj = tiled.run(plant, ctrl)
        self.calls += 1
        return tracking_loss(tiled, traj, y_model)["loss"].reshape(n_cand, n_cases)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        m = self.metrics(x)
        self.last = m
        cost = m.mean(axis=1)
        return cost if np.asarray(x).ndim > 1 else float(cost[0])


@dataclass
class TuningResult:
    spec: TuningSpec
    options: dict  # every option of the controller the tuner set (tuned and fixed)
    value: float  # the metric's mean over the training cases at the best gains
    generations: int
    evaluations: int
    history: list[dict]
    wall_s: float


def tune(spec: TuningSpec, log: Callable[[str], None] | None = print) -> TuningResult:
    """Differential evolution over the spec's bounds (see the module docstring)."""
    from scipy.optimize import differential_evolution

    objective = RandomizedObjective(spec) if spec.randomized else Objective(spec)
    names = spec.tuned
    bounds = [spec.bounds[k] for k in names]
    history: list[dict] = []
    t0 = time.perf_counter()
    sign = -1.0 if spec.metric in HIGHER_IS_BETTER else 1.0

    def progress(intermediate_result) -> None:
        x, f = intermediate_result.x, float(intermediate_result.fun)
        history.append({"generation": len(history) + 1, "best": sign * f,
                        **{k: float(v) for k, v in zip(names, x, strict=True)}})
        if log:
            gains = " ".join(f"{k}={v:.4g}" for k, v in zip(names, x, strict=True))
            log(f"generation {len(history)}/{spec.maxiter}: best {spec.metric} "
                f"{sign * f:.4g} at {gains} ({time.perf_counter() - t0:.0f} s)")

    if log:
        where = ("randomised training cases: armsim.randomization.TUNING_CASES"
                 if spec.randomized else
                 f"training cases (seeds {', '.join(map(str, spec.seeds))} x payloads "
                 f"{', '.join(f'{p:g}' for p in spec.payloads_kg)} kg, {spec.duration_s:g} s)")
        log(f"tuning {spec.controller} ({', '.join(names)}) on {spec.metric}: "
            f"{spec.population} candidates x {spec.n_cases} {where} per generation, "
            f"{spec.maxiter} generations")
    res = differential_evolution(objective, bounds, seed=spec.seed, maxiter=spec.maxiter,
                                 popsize=spec.popsize, tol=0.0, atol=0.0, polish=False,
                                 vectorized=True, updating="deferred", workers=1,
                                 init="latinhypercube", callback=progress)
    best = {k: float(v) for k, v in zip(names, res.x, strict=True)}
    options = {**spec.fixed, **spec.fixed_bounds, **best}
    options = {k: options[k] for k in [*spec.bounds, *spec.fixed]}
    return TuningResult(spec, options, sign * float(res.fun), int(res.nit), int(res.nfev),
                        history, time.perf_counter() - t0)


def gains_record(result: TuningResult, name: str, command: str) -> dict:
    """The content of a gains file (``armsim.experiments.gains``) for a tuning result:
    nothing in it changes between runs of the same command on the same software."""
    import platform
    from importlib import metadata

    spec = result.spec
    versions = {"python": platform.python_version()}
    for pkg in ("numpy", "scipy", "mujoco"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    ref = suite_reference(spec.seeds[0]).describe()
    ref.pop("seed")
    cases = {"reference": ref, "seeds": list(spec.seeds),
             "payloads_kg": list(spec.payloads_kg), "duration_s": spec.duration_s,
             "plant": "nominal (armsim.params defaults), 1 ms physics and control"}
    if spec.randomized:
        cases = {"kind": "randomized", "distribution": TUNING_CASES.to_dict(),
                 "source": "armsim.randomization.TUNING_CASES (the cases the ann controller "
                           "is tuned on)",
                 "loss": "armsim.randomization.tracking_loss",
                 "plant": "randomised around armsim.params defaults, 1 ms physics and control"}
    return {
        "name": name, "controller": spec.controller, "options": result.options,
        "metric": spec.metric,
        "objective": {"value": result.value,
                      "aggregate": "mean over the training cases (the cases where defined)",
                      "direction": "max" if spec.metric in HIGHER_IS_BETTER else "min"},
        "training_cases": cases,
        "bounds": {k: list(v) for k, v in spec.bounds.items()},
        "optimiser": {"method": "scipy.optimize.differential_evolution", "seed": spec.seed,
                      "maxiter": spec.maxiter, "popsize": spec.popsize,
                      "population": spec.population, "generations": result.generations,
                      "candidates_evaluated": spec.population * (result.generations + 1),
                      "init": "latinhypercube",
                      "updating": "deferred", "vectorized": True, "polish": False,
                      "tol": 0.0},
        "history": result.history,
        "command": command,
        "versions": versions,
    }
