"""One population search and one selection gate for every tuner and training, each taking a
controller factory.

:class:`PopulationObjective` scores a population of candidates (rows of values, one column
per searched option) on a set of training cases: the cases tiled once per candidate, side
by side in batched plants built once, the controller of every candidate made by the
caller's factory from per-arm option arrays, every arm scored by the caller's score. The
tuners' differential evolution (``armsim.training.tuning``) and the neural trainings'
CMA-ES (``armsim.training.ann``, ``armsim.training.ann_adaptive``) are this objective with
their own factory and score.

Where the plants run: ``shards`` fixes the layout, the population split into that many
contiguous groups of candidates, each group one batched plant (default 1: the whole
population in one plant). The arms of one plant share MuJoCo's constraint solve (or its
islands' tolerances), so a candidate's bits depend on the plant it runs in, and therefore on
``shards``, but never on where or how many at a time the plants run: any executor
(``armsim.executors``: this process, a local process pool, a Ray cluster) and any number of
workers give the same numbers for the same ``shards``.

:func:`gate` and :func:`random_gate` are the neural controllers' selection gate on a factory
``n_arms -> controller``; :func:`select` tries candidates in order and keeps the first that
passes.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from armsim.evaluate import Cases, cases_of, evaluate, model_outputs, reference_model_of
from armsim.metrics import WRONG_WAY_MIN_RAD
from armsim.params import ArmParams, MotorParams, SensorParams, SimConfig
from armsim.randomization import scaled_plant
from armsim.references import RandomStepsReference
from armsim.training.cases import SELECTION_SEEDS

# The gate's cases (the scoreboard's limit-cycle and wrong-way-kick detectors read on them)
GATE_LEVELS_RAD = (0.0, -0.4, 0.55, -0.1, 0.35)  # steps from rest, 4 s holds
GATE_HOLD_S = 4.0
GATE_PAYLOADS_KG = (0.0, 0.5, 1.0, 1.5, 2.0)
GATE_FRICTION = (1.0, 2.0)
GATE_RESISTANCE = (1.0, 1.3)  # the random-step gate's resistance factors
GATE_DURATION_S = 20.0  # each random-step reference of the gate (the scoreboard's length)
DETECTORS = ("LimitCycle", "LimitCycleAmplitude", "WrongWayKick")  # what the gate reads


def shard_bounds(n: int, shards: int) -> list[slice]:
    """``shards`` contiguous slices of ``range(n)`` (at most ``n``), sizes within one."""
    k = max(1, min(int(shards), n))
    edges = [round(i * n / k) for i in range(k + 1)]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)]


@dataclass(frozen=True)
class Problem:
    """What a population is scored on: everything a worker needs to run a group of candidates
    (it travels pickled to the executor's workers).

    Attributes:
        cases: the training cases, one copy.
        names: the searched options, in the order of the values' columns.
        factory: ``factory(per_arm, n_arms) -> controller``, ``per_arm`` a dict of the
            searched options, one value per arm.
        score: ``score(cases, evaluation, y_model) -> (n_arms,) values`` (smaller or larger
            is better as the caller reads it).
        metrics: whether the evaluation computes every metric row (``evaluate``'s
            ``metrics``).
        islands: each arm its own constraint island (``armsim.plant.Plant``).
        reference_model: the model the cases are scored against; None: the first
            controller's own (``armsim.evaluate.reference_model_of``).
    """

    cases: Cases
    names: tuple[str, ...]
    factory: Callable
    score: Callable
    metrics: bool = False
    islands: bool = True
    reference_model: object | None = None


# a worker's plants, built once per (problem, group size) and reset for every run
_PLANTS: dict = {}


def _group(problem: Problem, key: str, n_candidates: int):
    """(the cases tiled for ``n_candidates``, their plant, the model output or None)."""
    slot = (key, n_candidates)
    if slot not in _PLANTS:
        while len(_PLANTS) >= 8:  # a worker serves a few problems at a time
            _PLANTS.pop(next(iter(_PLANTS)))
        tiled = problem.cases.tiled(n_candidates)
        _PLANTS[slot] = [tiled, tiled.plant(islands=problem.islands), None]
    return _PLANTS[slot]


def score_group(problem: Problem, key: str, values: np.ndarray) -> np.ndarray:
    """The score of every candidate (rows of ``values``) on every case (columns), in one
    batched plant (this process's, built on the first call)."""
    n_cand, n_cases = values.shape[0], problem.cases.n
    slot = _group(problem, key, n_cand)
    tiled, plant, y_model = slot
    per_arm = {k: np.repeat(values[:, j], n_cases) for j, k in enumerate(problem.names)}
    ctrl = problem.factory(per_arm, tiled.n)
    if y_model is None:
        rm = problem.reference_model or reference_model_of(ctrl)
        y_model = slot[2] = model_outputs(tiled, rm)
    ev = evaluate(ctrl, tiled, plant, y_model=y_model, metrics=problem.metrics)
    return np.asarray(problem.score(tiled, ev, y_model), dtype=float).reshape(n_cand, n_cases)


def _point(spec: dict) -> dict:
    """An executor's point: one group of candidates."""
    return {"values": score_group(spec["problem"], spec["key"], spec["values"])}


class PopulationObjective:
    """The per-case scores of a population, one batched plant per group of candidates
    (see the module docstring): ``objective(values)`` with ``values`` (P, K) returns (P,
    n_cases); ``last`` keeps the last call's.

    Args:
        problem: the cases, factory and score.
        shards: groups of candidates per call, each its own plant (the layout: it, not the
            executor, decides the bits).
        executor: where the groups run (``armsim.executors``; None: this process).
    """

    def __init__(self, problem: Problem, shards: int = 1, executor=None) -> None:
        if not (isinstance(shards, int) and shards >= 1):
            raise ValueError(f"shards must be an integer >= 1, got {shards!r}")
        self.problem, self.shards, self.executor = problem, shards, executor
        self.key = uuid.uuid4().hex  # names this problem's plants in the workers
        self.last: np.ndarray | None = None

    @property
    def n_cases(self) -> int:
        return self.problem.cases.n

    def plant_of(self, n_candidates: int):
        """The batched plant this process runs a group of ``n_candidates`` on."""
        return _group(self.problem, self.key, n_candidates)[1]

    def __call__(self, values: np.ndarray) -> np.ndarray:
        values = np.atleast_2d(np.asarray(values, dtype=float))
        parts = shard_bounds(values.shape[0], self.shards)
        if self.executor is None:
            out = [score_group(self.problem, self.key, values[sl]) for sl in parts]
        else:
            from armsim.executors import PointFailed

            specs = [{"index": i, "problem": self.problem, "key": self.key,
                      "values": values[sl]} for i, sl in enumerate(parts)]
            got: dict[int, np.ndarray] = {}
            for spec, record in self.executor.run(_point, specs, retries=0):
                if isinstance(record, PointFailed):
                    raise record.error
                got[spec["index"]] = record["values"]
            out = [got[i] for i in range(len(parts))]
        self.last = np.concatenate(out, axis=0)
        return self.last


# -- the selection gate ----------------------------------------------------------------------
def gate_cases(arm: ArmParams | None = None, motor: MotorParams | None = None,
               control_dt_s: float = 1e-3, hold_s: float = GATE_HOLD_S,
               payloads_kg: Sequence[float] = GATE_PAYLOADS_KG) -> Cases:
    """The gate's steps from rest at every payload of ``payloads_kg`` on every friction
    factor of ``GATE_FRICTION``, no sensor noise."""
    arm, motor = arm or ArmParams(), motor or MotorParams()
    grid = [(f, p) for f in GATE_FRICTION for p in payloads_kg]
    config = SimConfig(duration_s=hold_s * len(GATE_LEVELS_RAD), control_dt_s=control_dt_s)
    t = np.arange(config.n_steps) * config.physics_dt_s
    r = np.asarray(GATE_LEVELS_RAD)[np.minimum((t // hold_s).astype(int),
                                               len(GATE_LEVELS_RAD) - 1)]
    return cases_of([(*scaled_plant(replace(arm, payload_kg=p), motor, f), SensorParams())
                     for f, p in grid], np.repeat(r[:, None], len(grid), axis=1), config,
                    [{"friction_factor": f, "payload_kg": p} for f, p in grid])


def random_gate_cases(arm: ArmParams | None = None, motor: MotorParams | None = None,
                      seeds: Sequence[int] = SELECTION_SEEDS, control_dt_s: float = 1e-3,
                      payloads_kg: Sequence[float] = GATE_PAYLOADS_KG) -> Cases:
    """The gate's second part's cases: the scoreboard's kind of random-step references
    (``seeds``), 20 s each, at every payload of ``payloads_kg`` on friction x
    ``GATE_FRICTION`` and resistance x ``GATE_RESISTANCE``, no sensor noise."""
    arm, motor = arm or ArmParams(), motor or MotorParams()
    grid = [(f, rf, p, seed) for f in GATE_FRICTION for rf in GATE_RESISTANCE
            for p in payloads_kg for seed in seeds]
    return cases_of([(*scaled_plant(replace(arm, payload_kg=p), motor, f, rf), SensorParams())
                     for f, rf, p, _ in grid],
                    [RandomStepsReference(seed=seed) for *_, seed in grid],
                    SimConfig(duration_s=GATE_DURATION_S, control_dt_s=control_dt_s),
                    [{"friction_factor": f, "resistance_factor": rf, "payload_kg": p,
                      "seed": seed} for f, rf, p, seed in grid])


def _detectors(cases: Cases, factory: Callable[[int], object], plant=None) -> list[dict]:
    """Per case its label and the scoreboard's detectors (``DETECTORS``), on ``plant`` (the
    cases' own, built once by the caller and reset by every run; None: a new one)."""
    rows = evaluate(factory(cases.n), cases, plant).rows
    return [{**lab, **{name: r[name] for name in DETECTORS}}
            for lab, r in zip(cases.labels, rows, strict=True)]


def gate(factory: Callable[[int], object], arm: ArmParams | None = None,
         motor: MotorParams | None = None, hold_s: float = GATE_HOLD_S, *,
         plant: tuple | None = None, kick_bar_rad: float = WRONG_WAY_MIN_RAD) -> dict:
    """The steps from rest (:func:`gate_cases`) of the controller ``factory(n_arms)`` makes:
    ``{"pass", "limit_cycles", "worst_kick_rad", "cases"}``, passed with no limit cycle and
    no wrong-way kick over ``kick_bar_rad`` (``armsim.metrics.WRONG_WAY_MIN_RAD``; a coarse
    encoder's twin: two counts). ``plant``: (those cases, their plant) built once for several
    candidates."""
    cases, built = plant or (gate_cases(arm, motor, hold_s=hold_s), None)
    rows = _detectors(cases, factory, built)
    cycles = sum(1 for r in rows if r["LimitCycle"] == 1.0)
    worst = max(r["WrongWayKick"] for r in rows)
    return {"pass": bool(cycles == 0 and worst <= kick_bar_rad), "limit_cycles": cycles,
            "worst_kick_rad": float(worst), "cases": rows}


def random_gate(factory: Callable[[int], object], arm: ArmParams | None = None,
                motor: MotorParams | None = None, seeds: Sequence[int] = SELECTION_SEEDS, *,
                plant: tuple | None = None) -> dict:
    """The gate's second part (:func:`random_gate_cases`, in one batched plant), rejected for
    any limit cycle as the scoreboard's detector sees it (a rare one, in one hold of one
    reference, that the steps from rest miss): ``{"pass", "limit_cycles", "cases"}``.
    ``plant``: (those cases, their plant) built once for several candidates."""
    cases, built = plant or (random_gate_cases(arm, motor, seeds), None)
    rows = _detectors(cases, factory, built)
    cycles = sum(1 for r in rows if r["LimitCycle"] == 1.0)
    return {"pass": cycles == 0, "limit_cycles": cycles, "cases": rows}


def select(candidates: Sequence[tuple[str, dict]], factory_of: Callable[[dict], Callable],
           arm: ArmParams | None = None, motor: MotorParams | None = None,
           hold_s: float = GATE_HOLD_S, seeds: Sequence[int] = SELECTION_SEEDS,
           log: Callable[[str], None] = print, screen: Callable[[dict], float] | None = None,
           max_ms: float | None = None, control_dt_s: float = 1e-3,
           payloads_kg: Sequence[float] = GATE_PAYLOADS_KG,
           kick_bar_rad: float = WRONG_WAY_MIN_RAD) -> tuple[dict | None, list[dict]]:
    """The gate on each ``(name, values)`` candidate in turn (the steps from rest, then, where
    they pass and ``seeds`` is not empty, the random steps), ``factory_of(values)`` giving
    the candidate's factory ``n_arms -> controller``. Returns the first candidate that passes
    (None: none did) and one entry per candidate tried. Each part's plant is built once and
    reset for every candidate. With a margin constraint, ``screen(values)`` (the worst
    sensitivity peak) above ``max_ms`` rejects a candidate before its gate. ``control_dt_s``,
    ``payloads_kg``, ``kick_bar_rad``: the plant's control period, the gate's payloads and its
    wrong-way-kick bar (a twin's)."""
    chosen, entries, plants = None, [], {}

    def plant_of(part: str, make) -> tuple:
        if part not in plants:
            cases = make()
            plants[part] = (cases, cases.plant())
        return plants[part]

    for name, values in candidates:
        if screen is not None:  # the margin first: a candidate beyond it is rejected
            ms = screen(values)
            if not ms <= max_ms:
                entries.append({"candidate": name, "pass": False, "worst_ms": ms})
                log(f"gate: {name}: Ms {ms:.3g} > {max_ms:g} -> reject")
                continue
        factory = factory_of(values)
        g = gate(factory, kick_bar_rad=kick_bar_rad, plant=plant_of(
            "steps", lambda: gate_cases(arm, motor, control_dt_s, hold_s, payloads_kg)))
        entry = {"candidate": name, **{k: g[k] for k in ("pass", "limit_cycles",
                                                         "worst_kick_rad")}}
        text = (f"steps from rest: {g['limit_cycles']} limit cycles, worst kick "
                f"{g['worst_kick_rad'] * 1e3:.3f} mrad")
        if g["pass"] and seeds:
            rg = random_gate(factory, plant=plant_of(
                "random", lambda: random_gate_cases(arm, motor, seeds, control_dt_s,
                                                    payloads_kg)))
            entry.update({"pass": rg["pass"], "random_step_limit_cycles": rg["limit_cycles"],
                          "random_step_cases": len(rg["cases"])})
            text += (f"; random steps: {rg['limit_cycles']} limit cycles in "
                     f"{len(rg['cases'])} cases")
        entries.append(entry)
        log(f"gate: {name}: {text} -> {'pass' if entry['pass'] else 'reject'}")
        if entry["pass"]:
            chosen = values
            break
    return chosen, entries
