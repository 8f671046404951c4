"""Gain tuning on training cases only: scipy's differential evolution, a whole population per
batched plant run (``armsim.evaluate``).

:func:`tune_gains` fits options of a vectorised controller (``pid``, ``pid2dof``, ``ctff``, ...) to
one metric of ``armsim.metrics.tracking_metrics`` (default ReferenceModelMSE; SettledFraction
is maximised, every other metric minimised), averaged over the training cases: each of
``seeds`` (the scoreboard's kind of random steps, ``armsim.training.cases.suite_reference``)
at each of ``payloads_kg`` on the nominal plant, ``duration_s`` each; or, with
``cases="randomized"``, the cases the neural controller ``ann`` is tuned on
(``armsim.training.cases.TUNING_CASES``: friction x0.5-2.5, resistance x0.8-1.5, payloads
switched inside a case, sensor noise, holds 1-6 s) and its loss (``TrackingLoss``,
``armsim.training.cases.tracking_loss``): a baseline tuned with the care the neural
controller gets; or, with ``cases="robust"``, the robust forms' cases
(``armsim.training.cases.ROBUST_CASES``: randomised cases like those, each on one of the
training structures, rigid, a flexible joint at 7 or 32 Hz, a 0.2 mrad free play or a 3 ms
delay, all outside the scoreboard's unseen variants) and their loss (``RobustLoss``,
``armsim.training.cases.robust_loss``: TrackingLoss plus a limit-cycle penalty).

A margin constraint (``max_ms``): each candidate's feedback law
(``armsim.training.loop_laws``, the laws ``armsim analyze`` reads) closed around the
linearised training plants (``armsim.training.loop_laws.margin_plants``: every training
structure at payloads 0, 0.75 and 1.5 kg, the sampled loop as analyze builds it) must have a
sensitivity peak Ms of at most ``max_ms`` on each; a candidate over it pays
``MS_WEIGHT`` per unit of its worst Ms beyond the bound, one whose loop is unstable on any
of them ``MS_UNSTABLE_LOSS``: large against the losses' spread (a few units), so the
optimiser's best lies inside the bound wherever the bounds hold a candidate that does.

The optimiser is ``scipy.optimize.differential_evolution`` (seeded; ``vectorized=True``, so
each generation's whole population is one call: one plant with one arm per candidate and
case, per-arm options, built once and reset every generation; ``updating="deferred"``,
``workers=1``; ``polish=False``, because a gradient polish on an objective that an encoder
quantises is noise; ``tol=0``, so it runs ``maxiter`` generations). Same spec, same software:
the same gains, bit for bit.

Fairness: every controller is tuned with the same default budget, bounds, metric and cases.
The default bounds (:data:`DEFAULT_BOUNDS`):

* ``kp`` in [0, 200] V/rad: at 200, an error of 0.12 rad already saturates the 24 V supply;
  more makes every step of the suite a bang-bang move, and turns the 5e-3 rad noise variant
  into a 1 V (std) voltage noise.
* ``ki`` in [0, 400] V/(rad*s): twice kp's bound per second, so the integrator can act on
  the time scale of the 1-3 s holds without being the loop's fastest term.
* ``kd`` in [0, 20] V/(rad/s): through the 5 ms derivative filter, the derivative's gain at
  high frequency is kd / 5 ms = 4000 V/rad at kd = 20, so 1e-3 rad of sensor noise already
  becomes volts of chatter; the nominal plant the tuner sees has no noise and would not stop
  it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from armsim.errors import UserError
from armsim.evaluate import cases_of
from armsim.metrics import HIGHER_IS_BETTER, SUMMARY_METRICS
from armsim.params import ArmParams, MotorParams, SensorParams, SimConfig
from armsim.plant import BYTES_PER_ARM_STEP
from armsim.quantity import PAYLOAD_MASS
from armsim.randomization import draw
from armsim.resources import check_memory
from armsim.training.cases import (
    LIMIT_CYCLE_WEIGHT,
    ROBUST_CASES,
    TRAIN_SEEDS,
    TRAINING_STRUCTURES,
    TUNING_CASES,
    check_train_seeds,
    robust_cases,
    robust_loss,
    suite_reference,
    tracking_loss,
)
from armsim.training.loop_laws import MS_UNSTABLE_LOSS, MS_WEIGHT, margin_penalty
from armsim.training.population import PopulationObjective, Problem
from controllers import registry

DEFAULT_BOUNDS = {"kp": (0.0, 200.0), "ki": (0.0, 400.0), "kd": (0.0, 20.0)}
DEFAULT_SEEDS = TRAIN_SEEDS[:3]
DEFAULT_PAYLOADS_KG = (0.0, 0.5, 1.0)  # the study ANN's training range, 0-1 kg
MAX_ARMS = 20_000
# s of response to a training reference's first step, at least (the reference model, wn = 3
# rad/s and zeta = 1, moves a sixth of the step in that time)
RESPONSE_S = 0.25
CASE_SETS = ("suite", "randomized", "robust")
RANDOM_METRIC = "TrackingLoss"  # tracking_loss on the randomised cases
ROBUST_METRIC = "RobustLoss"  # robust_loss on the robust forms' cases
CASE_METRICS = {"randomized": RANDOM_METRIC, "robust": ROBUST_METRIC}


@dataclass(frozen=True)
class TuningSpec:
    """What to tune, on which cases, with what budget.

    Attributes:
        controller: a registered vectorised controller.
        metric: the metric to optimise (a key of ``tracking_metrics``, or TrackingLoss on
            the randomised cases).
        bounds: ``name -> (low, high)`` of each tuned option; low == high fixes it.
        fixed: other options of the controller, not tuned.
        seeds: training reference seeds (a subset of TRAIN_SEEDS).
        payloads_kg: payloads of the training cases.
        duration_s: length of each training reference (s).
        maxiter: generations of differential evolution.
        popsize: population per tuned parameter (scipy's ``popsize``).
        seed: the optimiser's seed.
        cases: ``"suite"`` (seeds x payloads on the nominal plant), ``"randomized"``
            (``TUNING_CASES``; ``seeds`` and ``payloads_kg`` unused, metric TrackingLoss) or
            ``"robust"`` (``ROBUST_CASES`` on the training structures; metric RobustLoss).
        max_ms: the margin constraint (module docstring): the largest sensitivity peak a
            candidate may have on the linearised training plants; None: none.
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
    max_ms: float | None = None

    def __post_init__(self) -> None:
        def bad(msg: str) -> UserError:
            return UserError(f"tuning: {msg}")

        if self.cases not in CASE_SETS:
            raise bad(f"cases must be one of {', '.join(CASE_SETS)}, got {self.cases!r}")
        object.__setattr__(self, "bounds", {k: (float(lo), float(hi))
                                            for k, (lo, hi) in self.bounds.items()})
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        object.__setattr__(self, "payloads_kg", tuple(float(p) for p in self.payloads_kg))
        try:
            known = registry.options_of(self.controller)
            vectorised = registry.is_vectorized(self.controller)
        except UserError as exc:
            raise bad(str(exc)) from None
        if not vectorised:
            raise bad(f"controller {self.controller} is not vectorised (it takes no n_arms): "
                      f"its population cannot run in one batched plant")
        for k, (lo, hi) in self.bounds.items():
            if k not in known:
                raise bad(f"controller {self.controller} has no option {k!r}; its options: "
                          f"{', '.join(known)}")
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
                raise bad(f"bounds of {k} must be finite with 0 <= LO <= HI, got {lo:g} {hi:g}")
        if not self.tuned:
            raise bad("nothing to tune (every bound has LO == HI)")
        if self.max_ms is not None:
            from armsim.training.loop_laws import LAWS

            if not (isinstance(self.max_ms, int | float) and 1.0 < self.max_ms < math.inf):
                raise bad(f"max_ms must be a number above 1, got {self.max_ms!r}")
            if self.controller not in LAWS:
                raise bad(f"controller {self.controller} has no linear form for the margin "
                          f"constraint; those with one: {', '.join(LAWS)}")
        overlap = set(self.bounds) & set(self.fixed)
        if overlap:
            raise bad(f"{', '.join(sorted(overlap))} both tuned and fixed")
        registry.check_options(self.controller, {**self.fixed, **self.fixed_bounds})
        if self.randomized:
            if self.metric != CASE_METRICS[self.cases]:
                raise bad(f"on {self.cases} cases the metric is {CASE_METRICS[self.cases]}, "
                          f"got {self.metric!r}")
        elif self.metric not in SUMMARY_METRICS:
            raise bad(f"unknown metric {self.metric!r}; allowed: {', '.join(SUMMARY_METRICS)}")
        else:
            check_train_seeds(self.seeds)
        if not self.payloads_kg or any(PAYLOAD_MASS.problem(p) for p in self.payloads_kg):
            raise bad(f"payloads must be in {PAYLOAD_MASS.bounds_text} kg, got "
                      f"{list(self.payloads_kg)}")
        SimConfig(duration_s=self.duration_s)
        for name, v, lo in (("maxiter", self.maxiter, 0), ("popsize", self.popsize, 1),
                            ("seed", self.seed, 0)):
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= lo):
                raise bad(f"{name} must be an integer >= {lo}, got {v!r}")
        if self.population * self.n_cases > MAX_ARMS:
            raise bad(f"{self.population} candidates x {self.n_cases} cases is more than "
                      f"{MAX_ARMS} arms in one plant; lower --popsize or the cases")

    def check_scorable(self) -> None:
        """Every training reference must step at least RESPONSE_S before the run ends: a run
        with no response to score gives every candidate the same cost, and the optimiser's
        gains end anywhere (at their bounds). (:func:`tune_gains` checks it; an objective may be
        computed on any run.)

        Raises:
            UserError: a duration too short, saying the shortest allowed.
        """
        if self.randomized:
            return
        refs = [suite_reference(s) for s in self.seeds]
        need = max(float(r.levels(r.max_hold_s + 1)[0][1]) for r in refs) + RESPONSE_S
        if self.duration_s < need:
            raise UserError(f"tuning: --duration {self.duration_s:g} s is too short to score "
                            f"gains: a training reference must step {RESPONSE_S:g} s before "
                            f"the end (the latest first step of seeds "
                            f"{', '.join(map(str, self.seeds))} is at "
                            f"{need - RESPONSE_S:.2f} s); allowed: --duration {need:.2f} s "
                            f"or more")

    @property
    def tuned(self) -> list[str]:
        """The tuned options, in the order of ``bounds``."""
        return [k for k, (lo, hi) in self.bounds.items() if lo < hi]

    @property
    def fixed_bounds(self) -> dict:
        return {k: lo for k, (lo, hi) in self.bounds.items() if lo == hi}

    @property
    def randomized(self) -> bool:
        """Randomised cases (``"randomized"`` or ``"robust"``), scored by a loss."""
        return self.cases in CASE_METRICS

    @property
    def n_cases(self) -> int:
        if self.randomized:
            return (ROBUST_CASES if self.cases == "robust" else TUNING_CASES).n_cases
        return len(self.seeds) * len(self.payloads_kg)

    @property
    def population(self) -> int:
        """Candidates per generation (scipy: popsize x number of tuned parameters)."""
        return self.popsize * len(self.tuned)

    @property
    def sign(self) -> float:
        return -1.0 if self.metric in HIGHER_IS_BETTER else 1.0

    def to_dict(self) -> dict:
        d = asdict(self)
        d["bounds"] = {k: list(v) for k, v in self.bounds.items()}
        d["seeds"], d["payloads_kg"] = list(self.seeds), list(self.payloads_kg)
        return d


class TunedController:
    """The tuner's controller factory (``armsim.training.population.Problem``): the spec's
    controller with the searched options per arm and the others fixed."""

    def __init__(self, spec: TuningSpec, control_dt_s: float, supply_voltage_v: float) -> None:
        self.name, self.fixed = spec.controller, {**spec.fixed, **spec.fixed_bounds}
        self.control_dt_s, self.supply_voltage_v = control_dt_s, supply_voltage_v

    def __call__(self, per_arm: dict, n_arms: int):
        return registry.make_controller(self.name, self.control_dt_s, self.supply_voltage_v,
                                        n_arms, self.fixed, per_arm=per_arm)


class CaseScore:
    """The tuner's score of every arm: the spec's metric (suite cases) or the loss of the
    randomised or robust cases."""

    def __init__(self, spec: TuningSpec) -> None:
        self.metric, self.cases = spec.metric, spec.cases

    def __call__(self, cases, ev, y_model) -> np.ndarray:
        if self.cases in CASE_METRICS:
            loss = robust_loss if self.cases == "robust" else tracking_loss
            return loss(cases, ev.trajectory, y_model)["loss"]
        return np.array([r[self.metric] for r in ev.rows])


class Objective:
    """The tuning cost of candidates (``armsim.training.population.PopulationObjective``):
    ``x`` of shape (n_tuned, S) (scipy's vectorised form; a 1-D ``x`` is one candidate) gives
    the S costs, the mean of the metric over the training cases where it is defined (negated
    where higher is better; ``inf`` where it is defined nowhere). ``last`` holds the
    per-candidate, per-case values of the last call.

    Plants as the shipped gains were tuned with: the suite's cases in one plant with one
    friction solve for all arms, the randomised cases each their own constraint island
    (``armsim.plant.Plant``'s ``islands``); ``shards`` plants per generation (1: the whole
    population in one), run where ``executor`` says (None: here)."""

    def __init__(self, spec: TuningSpec, arm: ArmParams | None = None,
                 motor: MotorParams | None = None, sensor: SensorParams | None = None,
                 sim: SimConfig | None = None, shards: int = 1, executor=None) -> None:
        self.spec = spec
        arm, motor, sensor = arm or ArmParams(), motor or MotorParams(), sensor or SensorParams()
        if spec.cases == "robust":
            self.cases = robust_cases(arm, motor, sensor, sim)
        elif spec.randomized:
            self.cases = draw(TUNING_CASES, arm, motor, sensor, sim)
        else:
            config = replace(sim or SimConfig(), duration_s=spec.duration_s,
                             initial_angle_rad=0.0)
            pairs = [(s, p) for s in spec.seeds for p in spec.payloads_kg]
            check_train_seeds([s for s, _ in pairs])
            self.cases = cases_of([(replace(arm, payload_kg=p), motor, sensor) for _, p in pairs],
                                  [suite_reference(s) for s, _ in pairs], config,
                                  [{"seed": s, "payload_kg": p} for s, p in pairs])
        steps, arms = self.cases.config.n_steps, spec.population * self.cases.n
        check_memory(arms * steps * (8 + BYTES_PER_ARM_STEP),  # the tiled references, the record
                     f"a population of {spec.population} candidates x {self.cases.n} cases x "
                     f"{steps:,} steps", "lower --popsize, --duration or the cases")
        problem = Problem(self.cases, tuple(spec.tuned),
                          TunedController(spec, self.cases.config.control_dt_s,
                                          self.cases.motors[0].supply_voltage_v),
                          CaseScore(spec), metrics=not spec.randomized, islands=spec.randomized)
        self.population = PopulationObjective(problem, shards, executor)
        self.last_ms: np.ndarray | None = None  # worst Ms per candidate of the last call
        self.margin_plants = None
        if spec.max_ms is not None:
            from armsim.training.loop_laws import margin_plants

            self.margin_plants = margin_plants(self.cases.config.control_dt_s, arm=arm,
                                               motor=motor, sensor=sensor)

    def worst_ms(self, x: np.ndarray) -> np.ndarray:
        """The largest sensitivity peak of each candidate (columns of ``x``) over the margin
        plants (inf: unstable on one)."""
        from armsim.training.loop_laws import sensitivity_peaks

        spec = self.spec
        x = np.asarray(x, dtype=float)
        x = x[:, None] if x.ndim == 1 else x
        motor = self.cases.motors[0]
        out = np.empty(x.shape[1])
        for j in range(x.shape[1]):
            options = {**spec.fixed, **spec.fixed_bounds,
                       **{k: float(x[i, j]) for i, k in enumerate(spec.tuned)}}
            ctrl = registry.make_controller(spec.controller, self.cases.config.control_dt_s,
                                            motor.supply_voltage_v, 1, options)
            out[j] = max(sensitivity_peaks(ctrl, spec.controller, self.margin_plants))
        return out

    @property
    def last(self) -> np.ndarray | None:
        return self.population.last

    def metrics(self, x: np.ndarray) -> np.ndarray:
        """The metric of every candidate (rows) on every case (columns)."""
        x = np.asarray(x, dtype=float)
        x = x[:, None] if x.ndim == 1 else x
        return self.population(x.T)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        m = self.metrics(x)
        with np.errstate(invalid="ignore"):
            finite = np.isfinite(m)
            count = finite.sum(axis=1)
            cost = np.where(count > 0, self.spec.sign * np.where(finite, m, 0.0).sum(axis=1)
                            / np.maximum(count, 1), np.inf)
        if self.margin_plants is not None:
            self.last_ms = self.worst_ms(x)
            cost = cost + margin_penalty(self.last_ms, self.spec.max_ms)
        return cost if np.ndim(x) > 1 else float(cost[0])


@dataclass
class TuningResult:
    spec: TuningSpec
    options: dict  # every option of the controller the tuner set (tuned and fixed)
    value: float  # the metric's mean over the training cases at the best gains
    generations: int
    evaluations: int
    history: list[dict]
    wall_s: float


def tune_gains(spec: TuningSpec, log: Callable[[str], None] | None = print,
         objective: Objective | None = None) -> TuningResult:
    """Differential evolution over the spec's bounds (see the module docstring).

    Raises:
        UserError: training cases that cannot tell gains apart
            (:meth:`TuningSpec.check_scorable`).
    """
    from scipy.optimize import differential_evolution

    spec.check_scorable()
    objective = objective or Objective(spec)
    names = spec.tuned
    history: list[dict] = []
    t0 = time.perf_counter()

    def progress(intermediate_result) -> None:
        x, f = intermediate_result.x, float(intermediate_result.fun)
        history.append({"generation": len(history) + 1, "best": spec.sign * f,
                        **{k: float(v) for k, v in zip(names, x, strict=True)}})
        if log:
            gains = " ".join(f"{k}={v:.4g}" for k, v in zip(names, x, strict=True))
            log(f"generation {len(history)}/{spec.maxiter}: best {spec.metric} "
                f"{spec.sign * f:.4g} at {gains} ({time.perf_counter() - t0:.0f} s)")

    if log:
        where = ("robust training cases: armsim.training.cases.ROBUST_CASES"
                 if spec.cases == "robust" else
                 "randomised training cases: armsim.training.cases.TUNING_CASES"
                 if spec.randomized else
                 f"training cases (seeds {', '.join(map(str, spec.seeds))} x payloads "
                 f"{', '.join(f'{p:g}' for p in spec.payloads_kg)} kg, {spec.duration_s:g} s)")
        log(f"tuning {spec.controller} ({', '.join(names)}) on {spec.metric}: "
            f"{spec.population} candidates x {spec.n_cases} {where} per generation, "
            f"{spec.maxiter} generations")
    res = differential_evolution(objective, [spec.bounds[k] for k in names], seed=spec.seed,
                                 maxiter=spec.maxiter, popsize=spec.popsize, tol=0.0, atol=0.0,
                                 polish=False, vectorized=True, updating="deferred", workers=1,
                                 init="latinhypercube", callback=progress)
    options = {**spec.fixed, **spec.fixed_bounds, **dict(zip(names, map(float, res.x),
                                                             strict=True))}
    options = {k: options[k] for k in [*spec.bounds, *spec.fixed]}
    return TuningResult(spec, options, spec.sign * float(res.fun), int(res.nit), int(res.nfev),
                        history, time.perf_counter() - t0)


def gains_record(result: TuningResult, name: str, command: str,
                 plant: dict | None = None, objective: Objective | None = None,
                 shards: int = 1) -> dict:
    """The content of a gains file (``controllers.registry``) for a tuning result: nothing in
    it changes between runs of the same command on the same software. ``plant``: the arm,
    motor and sensor tuned on where not the datasheet's (``armsim tune --config``);
    ``objective``: the one tuned with (its margin plants for the record's Ms); ``shards``: the
    plants per generation (recorded where not 1, the layout of every shipped file)."""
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
                 "source": "armsim.training.cases.TUNING_CASES (the cases the ann controller "
                           "is tuned on)",
                 "loss": "armsim.training.cases.tracking_loss",
                 "plant": "randomised around armsim.params defaults, 1 ms physics and control"}
    if spec.cases == "robust":
        cases = {"kind": "robust", "distribution": ROBUST_CASES.to_dict(),
                 "structures": [asdict(st) for st in TRAINING_STRUCTURES],
                 "source": "armsim.training.cases.ROBUST_CASES (case j on structure "
                           "TRAINING_STRUCTURES[j % len])",
                 "loss": "armsim.training.cases.robust_loss",
                 "limit_cycle_weight": LIMIT_CYCLE_WEIGHT,
                 "plant": "randomised around armsim.params defaults with the training "
                          "structures, 1 ms physics and control"}
    if spec.max_ms is not None:
        from armsim.training.loop_laws import sensitivity_peaks

        obj = objective or Objective(spec)
        ctrl = registry.make_controller(spec.controller, obj.cases.config.control_dt_s,
                                        obj.cases.motors[0].supply_voltage_v, 1,
                                        result.options)
        ms = sensitivity_peaks(ctrl, spec.controller, obj.margin_plants)
        cases["margin"] = {
            "max_ms": spec.max_ms, "weight_per_unit_ms": MS_WEIGHT,
            "unstable_loss": MS_UNSTABLE_LOSS,
            "plants": "armsim.training.loop_laws.margin_plants (the training structures at "
                      "payloads 0, 0.75, 1.5 kg, hanging at rest, sampled at the control step)",
            "ms_at_result": {label: (v if math.isfinite(v) else None)
                             for (label, _, _), v in zip(obj.margin_plants, ms, strict=True)}}
    if plant is not None:
        sim = plant.pop("sim", None)
        cases["plant"] = {"source": "--config", **plant,
                          "note": "the payloads are the cases'; " + (
                              "1 ms physics and control" if sim is None else
                              f"{sim['physics_dt_s'] * 1e3:g} ms physics, "
                              f"{sim['control_dt_s'] * 1e3:g} ms control")}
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
                      "init": "latinhypercube", "updating": "deferred", "vectorized": True,
                      "polish": False, "tol": 0.0,
                      **({"plants_per_generation": shards} if shards != 1 else {})},
        "history": result.history,
        "command": command,
        "versions": versions,
    }
