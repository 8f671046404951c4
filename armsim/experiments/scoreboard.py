"""The controller scoreboard: every controller on one fixed suite of held-out cases.

The suite (:class:`Suite`) is the one place the benchmark is defined:

* **References.** ``armsim.training.cases.suite_reference(seed)``: levels uniform in +-0.7 rad
  held 1-3 s, 20 s each, on the test seeds ``TEST_SEEDS`` (900-903), which no training,
  tuning or selection sees (``armsim.training.cases`` splits the seeds once).
  ``--seeds`` replaces them, so anyone can check the table on references nobody tuned to.
* **Payloads** 0-1.5 kg in 0.25 kg steps (the study ANN was trained on 0-1 kg).
* **Variants** (:data:`VARIANTS`): the nominal plant; sensor noise of 1e-3 and 5e-3 rad (std,
  on every reading, seeded by the reference seed, so every controller sees the same noise);
  Coulomb and viscous friction x2; winding resistance +30 %; both together; and ``heavy``,
  the nominal plant at 1.75 and 2 kg (the limit-cycle and kick checks at 0-2 kg; it stays
  out of the ``"all variants"`` aggregate, which covers the suite's payloads only).
* **Hold** (:class:`HoldCase`): hold 0.6 rad from rest, empty; 1.2 kg picked up at 2 s and
  dropped at 6 s, 10 s; per change, the peak deviation, the time back into a 2 mrad band for
  good (0: it never left the band; NaN: never back) and the mean error at the end.

All cases of one controller run side by side in one batched plant (``armsim.evaluate``), the
plant built once for every controller. Every metric of ``armsim.metrics.tracking_metrics``
(against the controller's reference model, else wn = 3 rad/s, zeta = 1) is computed for every
arm and summarised per controller and variant over the seeds and payloads: the **mean** (over
the cases where the metric is defined) and the **worst** case (the largest; the smallest for
``HIGHER_IS_BETTER``).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from armsim import plots
from armsim.config import ExperimentConfig
from armsim.errors import UserError
from armsim.evaluate import Cases, cases_of, evaluate, model_outputs, reference_model_of
from armsim.experiments.experiment import (
    build_controller,
    change_response,
    describe,
    for_controller,
    label_of,
)
from armsim.io import available_cores
from armsim.metrics import (
    HIGHER_IS_BETTER,
    METRIC_DESCRIPTIONS,
    METRIC_UNITS,
    SUMMARY_METRICS,
    format_cell,
)
from armsim.params import (
    FLEX_DAMPING_RATIO,
    FLEX_FREQUENCY_HZ,
    ArmParams,
    MotorParams,
    SensorParams,
    SimConfig,
)
from armsim.quantity import PAYLOAD_MASS
from armsim.references import StepReference
from armsim.training.cases import SELECTION_SEEDS, TEST_SEEDS, TRAIN_SEEDS, suite_reference
from controllers.registry import Stacked

PAYLOADS_KG = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5)
DURATION_S = 20.0
STUDY_ANN = "ann-mrc"  # the registered name of the study's neural controller
NEW_ANN = "ann"
TWO_DOF_BASELINES = ("pid2dof-tuned", "pid2dof-ff-tuned", "pid2dof-ff-robust",
                     "pid2dof-ff-structural")
MODEL_BASED_BASELINES = ("ctff-tuned", "ctff-structural", "ctff-adaptive-tuned",
                         "ctff-adaptive-robust", "ctff-adaptive-structural",
                         "ctff-adaptive-ringsafe")
DEFAULT_CONTROLLERS = ("pid", "pid-tuned", "pid-structural", *TWO_DOF_BASELINES,
                       *MODEL_BASED_BASELINES, STUDY_ANN, "rl", "rl-structural", NEW_ANN,
                       "ann-adaptive", "ann-structural", "ann-adaptive-structural", "neural-fly")
METRICS = SUMMARY_METRICS


_PARTS = {"arm": ArmParams, "motor": MotorParams, "sensor": SensorParams}


def _part_of(name: str) -> str:
    """Which of arm, motor and sensor has the field ``name``."""
    for part, cls in _PARTS.items():
        if name in cls.__dataclass_fields__:
            return part
    raise ValueError(f"no parameter {name!r} in ArmParams, MotorParams or SensorParams")


@dataclass(frozen=True)
class Variant:
    """A plant variant: the nominal plant with some parameters changed.

    Attributes:
        name: the name on the command line and in tables.
        description: one line for the report.
        scale: ``(field, factor)`` pairs: a field of ArmParams, MotorParams or SensorParams
            times the factor (friction x2 scales both friction fields).
        values: ``(field, value)`` pairs: a field set to the value.
        payloads_kg: payloads of its own instead of the suite's (then it stays out of the
            ``"all variants"`` aggregate).
        unseen: outside every family of plants that any training, tuning or selection in
            the project uses: some parameter outside each family's range
            (``tests/test_unseen.py`` reads them from the training code and checks it);
            reported in a section of its own.
    """

    name: str
    description: str
    scale: tuple[tuple[str, float], ...] = ()
    values: tuple[tuple[str, float], ...] = ()
    payloads_kg: tuple[float, ...] | None = None
    unseen: bool = False

    def __post_init__(self) -> None:
        for key, _ in (*self.scale, *self.values):
            _part_of(key)

    def params(self, arm: ArmParams, motor: MotorParams, sensor: SensorParams
               ) -> tuple[ArmParams, MotorParams, SensorParams]:
        parts = {"arm": arm, "motor": motor, "sensor": sensor}
        for key, factor in self.scale:
            part = _part_of(key)
            parts[part] = replace(parts[part], **{key: factor * getattr(parts[part], key)})
        for key, value in self.values:
            part = _part_of(key)
            parts[part] = replace(parts[part], **{key: value})
        return parts["arm"], parts["motor"], parts["sensor"]

    def to_dict(self) -> dict:
        return {"name": self.name, "description": self.description,
                "scale": dict(self.scale), "values": dict(self.values),
                "payloads_kg": None if self.payloads_kg is None else list(self.payloads_kg),
                "unseen": self.unseen}


FRICTION = ("coulomb_friction_nm", "viscous_damping_nm_s_per_rad")


def friction(factor: float) -> tuple[tuple[str, float], ...]:
    return tuple((k, factor) for k in FRICTION)


SEEN_VARIANTS = (
    Variant("nominal", "the nominal plant (armsim.params defaults)"),
    Variant("noise-1e-3", "sensor noise, 1e-3 rad std on every reading",
            values=(("noise_std_rad", 1e-3),)),
    Variant("noise-5e-3", "sensor noise, 5e-3 rad std on every reading",
            values=(("noise_std_rad", 5e-3),)),
    Variant("friction-x2", "Coulomb and viscous friction x2", scale=friction(2.0)),
    Variant("resistance+30%", "winding resistance +30 %", scale=(("resistance_ohm", 1.3),)),
    Variant("friction-x2+resistance+30%", "friction x2 and resistance +30 %",
            scale=(*friction(2.0), ("resistance_ohm", 1.3))),
    Variant("heavy", "the nominal plant at 1.75 and 2 kg, beyond the suite's payloads (the "
            "limit-cycle and kick checks at 0-2 kg; not in the 'all variants' aggregate)",
            payloads_kg=(1.75, 2.0)),
)
_FLEX_ARM = ArmParams().with_flexible_joint()  # at the nominal 0.5 kg (armsim.params)
UNSEEN_VARIANTS = (
    Variant("long-link", "a longer, heavier link: 0.4 m, 0.35 kg (0.3 m, 0.2 kg everywhere "
            "else)", values=(("link_length_m", 0.4), ("link_mass_kg", 0.35)), unseen=True),
    Variant("weak-motor", "gear efficiency 0.6 (0.72 everywhere else) and winding resistance "
            "x1.5", values=(("gear_efficiency", 0.6),), scale=(("resistance_ohm", 1.5),),
            unseen=True),
    Variant("friction-x4", "Coulomb and viscous friction x4 (training: x0.5-2.5)",
            scale=friction(4.0), unseen=True),
    Variant("damping-x10", "viscous damping x10 (training: x0.5-2.5)",
            scale=(("viscous_damping_nm_s_per_rad", 10.0),), unseen=True),
    Variant("payload-2.5kg", "a 2.5 kg payload (training and gates: at most 2 kg)",
            payloads_kg=(2.5,), unseen=True),
    Variant("delay-2ms", "the angle measured 2 ms late (no delay everywhere else)",
            values=(("delay_s", 0.002),), unseen=True),
    Variant("flexible-joint", f"a torsional spring and damper between gearbox and link: the "
            f"link rings at {FLEX_FREQUENCY_HZ:g} Hz against a held motor at 0.5 kg, "
            f"damping ratio {FLEX_DAMPING_RATIO:g}; the encoder reads the link (rigid "
            f"everywhere else)", values=(
                ("joint_stiffness_nm_per_rad", _FLEX_ARM.joint_stiffness_nm_per_rad),
                ("joint_damping_nm_s_per_rad", _FLEX_ARM.joint_damping_nm_s_per_rad)),
            unseen=True),
    *(Variant(f"backlash-{w * 1e3:g}mrad", f"a gear free play of {w * 1e3:g} mrad between "
              f"gearbox and link, flanks of 2000 N*m/rad and 1 N*m*s/rad; the encoder reads the "
              f"link (no free play everywhere else)", values=(("backlash_rad", w),), unseen=True)
      for w in (0.5e-3, 2e-3)),
    *(Variant(f"flexible-joint-{f:g}Hz", f"the flexible joint tuned to {f:g} Hz against a held "
              f"motor at 0.5 kg, damping ratio {FLEX_DAMPING_RATIO:g} (rigid everywhere else)",
              values=(("joint_stiffness_nm_per_rad", a.joint_stiffness_nm_per_rad),
                      ("joint_damping_nm_s_per_rad", a.joint_damping_nm_s_per_rad)),
              unseen=True)
      for f, a in ((f, ArmParams().with_flexible_joint(f)) for f in (10.0, 25.0))),
    *(Variant(f"delay-{d * 1e3:g}ms", f"the angle measured {d * 1e3:g} ms late (no delay "
              f"everywhere else)", values=(("delay_s", d),), unseen=True)
      for d in (1e-3, 4e-3)),
)
VARIANTS = SEEN_VARIANTS + UNSEEN_VARIANTS
VARIANT_BY_NAME = {v.name: v for v in VARIANTS}


@dataclass(frozen=True)
class HoldCase:
    """Hold ``angle_rad`` from rest with no payload; pick up ``pick_up_kg`` at ``pick_up_s``,
    drop it (to 0 kg) at ``drop_s``; recovery is measured into ``band_rad``."""

    angle_rad: float = 0.6
    pick_up_s: float = 2.0
    pick_up_kg: float = 1.2
    drop_s: float = 6.0
    duration_s: float = 10.0
    band_rad: float = 2e-3

    def __post_init__(self) -> None:
        if not 0 < self.pick_up_s < self.drop_s < self.duration_s:
            raise UserError(f"hold case: need 0 < pick-up ({self.pick_up_s:g} s) < drop "
                            f"({self.drop_s:g} s) < duration ({self.duration_s:g} s)")

    @property
    def events(self) -> list[tuple[float, float]]:
        return [(self.pick_up_s, self.pick_up_kg), (self.drop_s, 0.0)]

    def to_dict(self) -> dict:
        return {"angle_rad": self.angle_rad, "pick_up_s": self.pick_up_s,
                "pick_up_kg": self.pick_up_kg, "drop_s": self.drop_s,
                "duration_s": self.duration_s, "band_rad": self.band_rad}


@dataclass(frozen=True)
class Case:
    variant: Variant
    seed: int
    payload_kg: float


@dataclass(frozen=True)
class Suite:
    """The benchmark: reference seeds x payloads x variants, plus the hold case."""

    seeds: tuple[int, ...] = TEST_SEEDS
    payloads_kg: tuple[float, ...] = PAYLOADS_KG
    variants: tuple[Variant, ...] = VARIANTS
    duration_s: float = DURATION_S
    hold: HoldCase | None = field(default_factory=HoldCase)

    def __post_init__(self) -> None:
        if not self.seeds or len(set(self.seeds)) != len(self.seeds) or any(
                not (isinstance(s, int) and 0 <= s < 2**63) for s in self.seeds):
            raise UserError(f"seeds must be distinct integers >= 0, got {list(self.seeds)}")
        if not self.payloads_kg or any(PAYLOAD_MASS.problem(p) for p in self.payloads_kg):
            raise UserError(f"payloads must be in {PAYLOAD_MASS.bounds_text} kg, got "
                            f"{list(self.payloads_kg)}")
        if not self.variants or len({v.name for v in self.variants}) != len(self.variants):
            raise UserError("need at least one variant, each once")
        SimConfig(duration_s=self.duration_s)  # checks the duration

    @property
    def cases(self) -> list[Case]:
        """Every (variant, seed, payload), variant-major: the arms of the batched plant."""
        return [Case(v, s, float(p)) for v in self.variants for s in self.seeds
                for p in (self.payloads_kg if v.payloads_kg is None else v.payloads_kg)]

    @property
    def uses_train_seeds(self) -> list[int]:
        """The seeds given that training has seen: the tuners' and the new ANN's gate's."""
        return sorted(set(self.seeds) & set(TRAIN_SEEDS + SELECTION_SEEDS))

    def to_dict(self) -> dict:
        return {"seeds": list(self.seeds), "train_seeds": list(TRAIN_SEEDS),
                "reference": {**suite_reference(0).describe(), "seed": "each of seeds"},
                "duration_s": self.duration_s, "payloads_kg": list(self.payloads_kg),
                "variants": [v.to_dict() for v in self.variants],
                "hold": None if self.hold is None else self.hold.to_dict()}


# -- running ---------------------------------------------------------------------------------
@dataclass
class Entry:
    """One controller's results on the suite."""

    label: str
    choice: str
    config: ExperimentConfig
    description: dict
    cases: list[dict]
    hold: list[dict]
    traces: dict
    wall_s: float
    margins: dict | None = None  # the sampled loop's margins on the nominal plant; None: n/a


@dataclass
class Board:
    suite: Suite
    entries: list[Entry]
    wall_s: float = 0.0

    def summary(self) -> dict:
        return {e.label: summarize(e.cases, self.suite) for e in self.entries}


def _labels(choices: Sequence[str]) -> list[str]:
    labels = [label_of(c) for c in choices]
    return [lab if labels.count(lab) == 1 else c for lab, c in zip(labels, choices, strict=True)]


def suite_cases(suite: Suite, base: ExperimentConfig) -> Cases:
    """One case per (variant, seed, payload), in ``suite.cases`` order; the sensor noise of
    each seeded by its reference seed."""
    cases = suite.cases
    config = replace(base.sim, duration_s=suite.duration_s, initial_angle_rad=0.0)
    return cases_of([c.variant.params(replace(base.arm, payload_kg=c.payload_kg), base.motor,
                                      base.sensor) for c in cases],
                    [suite_reference(c.seed) for c in cases], config,
                    [{"variant": c.variant.name, "seed": c.seed, "payload_kg": c.payload_kg}
                     for c in cases], seeds=[c.seed for c in cases])


def trace_cases(suite: Suite) -> dict[str, int]:
    """The arms kept for the step figure: the first seed, nominal (or the first variant), at
    0.5 kg (the nearest payload) and at the lightest payload."""
    v0 = VARIANT_BY_NAME["nominal"] if VARIANT_BY_NAME["nominal"] in suite.variants \
        else suite.variants[0]
    payloads = suite.payloads_kg if v0.payloads_kg is None else v0.payloads_kg
    find = {c: k for k, c in enumerate(suite.cases)}
    return {"mid": find[Case(v0, suite.seeds[0], float(min(payloads, key=lambda p:
                                                                 abs(p - 0.5))))],
            "light": find[Case(v0, suite.seeds[0], float(min(payloads)))]}


# a worker's suite cases (shared by its threads, with the reference model's output on them)
# and one plant per thread, built once per board (and reset for every run)
_SUITE_CASES: dict = {}
_SUITE_PLANTS: dict = {}
_SUITE_LOCK = threading.Lock()
SWITCH_INTERVAL_S = 2e-4  # the GIL's switch interval while the board's threads run


def _suite_plant(key: str, suite: Suite, base: ExperimentConfig):
    """(the suite's cases, this thread's plant of them, the models' outputs by model)."""
    with _SUITE_LOCK:  # the first thread of a board makes the cases, the others wait
        if key not in _SUITE_CASES:
            _SUITE_CASES.clear()
            _SUITE_PLANTS.clear()
            _SUITE_CASES[key] = (suite_cases(suite, base), {})
        cases, outputs = _SUITE_CASES[key]
    slot = (key, threading.get_ident())
    if slot not in _SUITE_PLANTS:  # built outside the lock: the threads build side by side
        _SUITE_PLANTS[slot] = cases.plant()
    return cases, _SUITE_PLANTS[slot], outputs


def board_point(spec: dict) -> dict:
    """One controller on the whole suite, in one batched plant (an executor's point, or one
    of this process's threads): its rows, its traces and its wall time. The reference
    model's output is computed once per model and board, whichever controller needs it first
    (the same bits as each computing its own)."""
    t1 = time.perf_counter()
    cases, plant, outputs = _suite_plant(spec["key"], spec["suite"], spec["base"])
    cfg = spec["config"]
    controller = build_controller(cfg, cases.n)
    rm = cfg.reference_model or reference_model_of(controller)
    try:
        y_model = outputs.get(rm)
    except TypeError:  # a plug-in's model that cannot be a key: its own output
        y_model = rm = None
    if y_model is None and rm is not None:
        y_model = outputs[rm] = model_outputs(cases, rm)
    ev = evaluate(controller, cases, plant, reference_model=rm, y_model=y_model)
    traces = {key: {"time_s": ev.trajectory.time_s,
                    **{c: ev.trajectory.columns[c][:, k].copy() for c in
                       ("reference_rad", "angle_rad", "voltage_v", "current_a")},
                    "model_rad": ev.y_model[:, k]} for key, k in spec["keep"].items()}
    rows = [{"controller": spec["label"], **r} for r in ev.rows]
    return {"rows": rows, "traces": traces, "wall_s": time.perf_counter() - t1}


class _Threads:
    """The board's threads in this process, ``threads`` of them (each with its own plant: a
    compiled rollout holds no GIL): :meth:`submit` queues a call, :meth:`finished` yields
    ``(spec, result)`` of the points as they finish (the first failure raised), :meth:`close`
    cancels what has not started and waits for the rest."""

    def __init__(self, threads: int) -> None:
        import sys
        from concurrent.futures import ThreadPoolExecutor

        # (BLAS keeps its own threads: one per core changes the last bits of neural-fly's
        # feature network at the board's 516 arms, measured)
        self.pool = ThreadPoolExecutor(threads, thread_name_prefix="armsim-board")
        self.pending: dict = {}
        # A law sampled from Python takes the GIL back after each compiled control period;
        # let it have it soon while another thread computes metrics (default: 5 ms a sample)
        self.interval = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)

    def submit(self, fn: Callable, *args, spec: dict | None = None):
        fut = self.pool.submit(fn, *args)
        if spec is not None:
            self.pending[fut] = spec
        return fut

    def finished(self):
        from concurrent.futures import FIRST_COMPLETED, wait

        while self.pending:
            done, _ = wait(self.pending, return_when=FIRST_COMPLETED)
            for fut in done:
                yield self.pending.pop(fut), fut.result()

    def close(self) -> None:
        import sys

        self.pool.shutdown(wait=True, cancel_futures=True)
        sys.setswitchinterval(self.interval)


def _timed(fn: Callable, *args):
    t = time.perf_counter()
    return fn(*args), time.perf_counter() - t


def run_board(choices: Sequence[str], suite: Suite | None = None, *,
              checkpoint: Path | None = None, base: ExperimentConfig | None = None,
              log: Callable[[str], None] = print, executor=None,
              options: dict | None = None, threads: int | None = None) -> Board:
    """Every controller choice (a registered name, an entry point or a gains file) on the
    suite. Builds every controller first, so a bad choice fails before anything runs. Each
    controller runs the whole suite in one batched plant (:func:`board_point`), here or, with
    an ``executor`` (``armsim.executors``), one point per controller on its workers: the
    same rows either way. Without one, ``threads`` controllers at a time run in this process
    (default: the available cores), the slowest kinds first (laws sampled from Python, then
    the neural ones), the margins computed meanwhile and the hold case last. ``options``:
    choice -> options added to its own (a plant's artifacts and model).

    Raises:
        UserError: a bad controller, option, checkpoint or gains file.
        TrainingError: a controller's point failed on the executor.
    """
    import uuid

    t0 = time.perf_counter()
    suite = suite or Suite()
    base = base or ExperimentConfig()
    cfgs = [for_controller(base, c, checkpoint) for c in choices]
    cfgs = [cfg.with_(options={**cfg.options, **(options or {}).get(c, {})}) if
            (options or {}).get(c) else cfg for c, cfg in zip(choices, cfgs, strict=True)]
    descriptions = [describe(build_controller(cfg, 1)) for cfg in cfgs]
    labels = _labels(choices)
    n_cases = len(suite.cases)
    log(f"scoreboard: {len(choices)} controllers x {n_cases} cases ({len(suite.seeds)} "
        f"reference seeds x payloads x {len(suite.variants)} variants, {suite.duration_s:g} s "
        f"each) + the hold case")
    key, keep = uuid.uuid4().hex, trace_cases(suite)
    specs = [{"index": j, "key": key, "suite": suite, "base": base, "config": cfg,
              "label": label, "keep": keep}
             for j, (label, cfg) in enumerate(zip(labels, cfgs, strict=True))]
    threads = min(len(specs), threads or available_cores())
    pool = _Threads(threads) if executor is None and threads > 1 else None
    hold = None
    done: dict[int, dict] = {}
    try:
        if pool is not None:  # the slowest first; the hold case last, beside the board's tail
            for spec in sorted(specs, key=lambda sp: _cost_rank(sp["config"])):
                pool.submit(board_point, spec, spec=spec)
            if suite.hold is not None:
                hold = pool.submit(_timed, run_hold, cfgs, suite.hold, base)
            points = pool.finished()
        elif executor is None:
            points = ((spec, board_point(spec)) for spec in specs)
        else:
            points = executor.run(board_point, specs, retries=0)
        # the margins here, while the threads run the board (the same numbers)
        nominal_margins = [controller_margins(cfg) for cfg in cfgs]
        for spec, got in points:
            if not isinstance(got, dict):  # armsim.executors.PointFailed
                from armsim.errors import TrainingError

                raise TrainingError(f"scoreboard: {spec['label']}: {got.error}")
            done[spec["index"]] = got
            log(f"[{len(done)}/{len(choices)}] {spec['label']}: {got['wall_s']:.1f} s")
        if suite.hold is not None:
            hold_rows, hold_s = hold.result() if hold is not None else \
                _timed(run_hold, cfgs, suite.hold, base)
    finally:
        if pool is not None:
            pool.close()
        with _SUITE_LOCK:
            _SUITE_CASES.clear()
            _SUITE_PLANTS.clear()
    entries = [Entry(label, choice, cfg, descriptions[j], done[j]["rows"], [],
                     done[j]["traces"], done[j]["wall_s"], nominal_margins[j])
               for j, (choice, label, cfg) in enumerate(zip(choices, labels, cfgs,
                                                              strict=True))]
    if suite.hold is not None:
        for e, rows in zip(entries, hold_rows, strict=True):
            e.hold = rows
        log(f"hold case: {len(cfgs)} controllers in {hold_s:.1f} s")
    return Board(suite, entries, time.perf_counter() - t0)


def _cost_rank(cfg: ExperimentConfig) -> int:
    """Which controllers to start first so that two threads end together (the longest
    first): 0 for a law sampled from Python, 1 for a neural one (the slowest compiled laws
    measured), 2 for the others."""
    from armsim.plant import compiled_law

    if compiled_law(build_controller(cfg, 1)) is None:
        return 0
    return 1 if cfg.controller.startswith(("ann", "neural", "rl")) else 2


def controller_margins(cfg: ExperimentConfig) -> dict | None:
    """The margins of ``cfg``'s controller on its (the nominal) plant, linearised hanging at
    rest (``armsim.experiments.margins``); None for a law with no linear form."""
    from armsim.experiments.margins import LAWS, analyse

    if cfg.controller not in LAWS:
        return None
    m = analyse(build_controller(cfg, 1), cfg.controller, cfg.arm, cfg.motor, cfg.sensor,
                cfg.sim.control_dt_s).margins
    return {"Ms": m.sensitivity_peak, "delay_margin_s": m.delay_margin_s,
            "gain_margin_db": m.gain_margin_db, "phase_margin_deg": m.phase_margin_deg,
            "closed_loop_stable": m.closed_loop_stable}


def limit_cycle_counts(entry: Entry, suite: Suite) -> dict[str, tuple[int, int]]:
    """Per variant, (cases with a limit cycle, cases where the metric is defined)."""
    out = {}
    for v in suite.variants:
        vals = [r.get("LimitCycle", math.nan) for r in entry.cases if r["variant"] == v.name]
        vals = [x for x in vals if x is not None and math.isfinite(x)]
        out[v.name] = (int(sum(x > 0 for x in vals)), len(vals))
    return out


def run_hold(cfgs: Sequence[ExperimentConfig], hold: HoldCase, base: ExperimentConfig
             ) -> list[list[dict]]:
    """The hold case for every controller, side by side in one plant (one arm each)."""
    config = replace(base.sim, duration_s=hold.duration_s, initial_angle_rad=hold.angle_rad)
    cases = cases_of([(replace(base.arm, payload_kg=0.0), base.motor, base.sensor)] * len(cfgs),
                     [StepReference(hold.angle_rad, hold.angle_rad, 0.0)] * len(cfgs), config,
                     payload_events=hold.events)
    parts = [build_controller(cfg, 1) for cfg in cfgs]
    ev = evaluate(Stacked(parts, [1] * len(parts)) if len(parts) > 1 else parts[0], cases,
                  metrics=False)
    out = []
    for k in range(len(cfgs)):
        rows = change_response(ev.trajectory.arm(k), [(0.0, 0.0), *hold.events],
                               band_rad=hold.band_rad)
        out.append([{"event": "pick-up" if r["payload_to_kg"] > 0 else "drop", **r}
                    for r in rows[1:]])
    return out


# -- summaries -------------------------------------------------------------------------------
def worst_of(metric: str, values: np.ndarray) -> float:
    """The worst of the finite values (the largest; the smallest if higher is better)."""
    v = values[np.isfinite(values)]
    if not v.size:
        return math.nan
    return float(v.min() if metric in HIGHER_IS_BETTER else v.max())


def aggregate(rows: list[dict], metric: str) -> dict:
    v = np.array([r.get(metric, math.nan) for r in rows], dtype=float)
    finite = v[np.isfinite(v)]
    return {"mean": float(finite.mean()) if finite.size else math.nan,
            "worst": worst_of(metric, v), "defined": int(finite.size), "cases": len(rows)}


def summarize(rows: list[dict], suite: Suite) -> dict:
    """``{variant: {metric: {mean, worst, defined, cases}}}`` over seeds and payloads;
    ``"all variants"`` over every case of the seen variants at the suite's payloads (variants
    with payloads of their own left out) and ``"all unseen"`` over every case of the unseen
    variants."""
    out = {}
    for v in suite.variants:
        sel = [r for r in rows if r["variant"] == v.name]
        out[v.name] = {m: aggregate(sel, m) for m in METRICS}
    main = {v.name for v in suite.variants if v.payloads_kg is None and not v.unseen}
    out["all variants"] = {m: aggregate([r for r in rows if r["variant"] in main], m)
                           for m in METRICS}
    unseen = {v.name for v in suite.variants if v.unseen}
    if unseen:
        out["all unseen"] = {m: aggregate([r for r in rows if r["variant"] in unseen], m)
                             for m in METRICS}
    return out


HEADLINE = (  # (column, metric, variant, statistic)
    ("ReferenceModelMSE (rad^2)", "ReferenceModelMSE", "nominal", "mean"),
    ("worst case, any seen variant (rad^2)", "ReferenceModelMSE", "all variants", "worst"),
    ("HoldOffset (rad)", "HoldOffset", "nominal", "mean"),
    ("MSE to the reference (rad^2)", "MSE", "nominal", "mean"),
    ("WrongWayFraction", "WrongWayFraction", "nominal", "mean"),
    ("WrongWayKick, worst (rad)", "WrongWayKick", "nominal", "worst"),
    ("VoltageTotalVariation (V/s)", "VoltageTotalVariation", "nominal", "mean"),
    ("PeakCurrent (A)", "PeakCurrent", "nominal", "worst"),
    ("TimeAtCurrentLimit", "TimeAtCurrentLimit", "nominal", "mean"),
    ("LimitCycleFraction", "LimitCycleFraction", "nominal", "mean"),
)


def headline_rows(board: Board) -> list[dict]:
    """The headline table: one row per controller (nominal means unless the column says)."""
    summary = board.summary()
    variant0 = "nominal" if "nominal" in summary[board.entries[0].label] \
        else board.suite.variants[0].name
    best = min((summary[e.label][variant0]["ReferenceModelMSE"]["mean"]
                for e in board.entries), default=math.nan)
    rows = []
    for e in board.entries:
        s = summary[e.label]
        row = {"controller": e.label}
        for col, metric, variant, stat in HEADLINE:
            if variant not in s and variant != "nominal":
                continue  # e.g. no unseen variant on this board
            row[col] = s[variant0 if variant == "nominal" else variant][metric][stat]
            if col.startswith("ReferenceModelMSE"):  # a ratio of squares, and of their roots
                row["x best (MSE)"] = row[col] / best if best > 0 else math.nan
                row["x best (RMS)"] = math.sqrt(row["x best (MSE)"])
        unseen = [v.name for v in board.suite.variants if v.unseen]
        if unseen:  # each variant alike: the geometric mean of the variants' means
            means = np.array([s[v]["ReferenceModelMSE"]["mean"] for v in unseen])
            row[UNSEEN_COLUMN] = float(np.exp(np.mean(np.log(means)))) \
                if np.all(means > 0) else math.nan
        row[MS_COLUMN] = math.nan if e.margins is None else e.margins["Ms"]
        row[DELAY_MARGIN_COLUMN] = math.nan if e.margins is None else \
            1e3 * e.margins["delay_margin_s"]
        for h in e.hold:
            row[f"{h['event']}: peak deviation (rad)"] = h["peak_deviation_rad"]
            row[f"{h['event']}: recovery into {board.suite.hold.band_rad * 1e3:g} mrad (s)"] = \
                h["recovery_time_s"]
        rows.append(row)
    return rows


# -- writing ---------------------------------------------------------------------------------
def _plain(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_plain(v) for v in x]
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return _plain(float(x))
    return x


def metrics_markdown() -> str:
    """The table of every metric with its unit and definition (the README embeds it:
    ``tests/test_scoreboard.py`` checks that it is the same)."""
    lines = ["| metric | unit | definition |", "|---|---|---|"]
    lines += [f"| {k} | {METRIC_UNITS[k]} | {METRIC_DESCRIPTIONS[k].replace('|', chr(92) + '|')} |"
              for k in METRIC_UNITS]  # a | inside a cell is written \|
    return "\n".join(lines)


UNSEEN_COLUMN = "unseen dynamics, geometric mean over variants (rad^2)"
MS_COLUMN = "Ms (nominal)"
DELAY_MARGIN_COLUMN = "delay margin (ms, nominal)"
SHORT_HEADLINE = ("controller", "ReferenceModelMSE (rad^2)", "x best (MSE / RMS)",
                  "worst case, any seen variant (rad^2)", UNSEEN_COLUMN,
                  "HoldOffset (rad)", "WrongWayKick, worst (rad)", "PeakCurrent (A)",
                  MS_COLUMN, DELAY_MARGIN_COLUMN)


def margins_markdown(board: Board) -> str:
    """The sampled loop's margins on the nominal plant per controller (n/a: a law analyze
    cannot linearise)."""
    from armsim.results import markdown_table

    rows = []
    for e in board.entries:
        m = e.margins or {}
        rows.append({"controller": e.label, "Ms": m.get("Ms", math.nan),
                     "delay margin (ms)": 1e3 * m["delay_margin_s"] if m else math.nan,
                     "gain margin (dB)": m.get("gain_margin_db", math.nan),
                     "phase margin (deg)": m.get("phase_margin_deg", math.nan)})
    return markdown_table(rows)


def limit_cycle_markdown(board: Board) -> str:
    """Limit-cycling cases (k of n) per variant (rows) and controller (columns)."""
    from armsim.results import markdown_table

    counts = {e.label: limit_cycle_counts(e, board.suite) for e in board.entries}
    return markdown_table([{"variant": v.name, **{lab: f"{c[v.name][0]}/{c[v.name][1]}"
                                                  if c[v.name][1] else "n/a"
                                                  for lab, c in counts.items()}}
                           for v in board.suite.variants])


def reader_sections(board: Board) -> list[str]:
    """The per-variant winners and their margins, the two means of the unseen dynamics where
    they rank differently, and the tracking of the raw steps (``armsim.experiments.summaries``)."""
    from armsim.experiments.summaries import raw_tracking, two_means, variant_winners
    from armsim.results import markdown_table

    summary, variants = board.summary(), [v.name for v in board.suite.variants]
    lines = ["## Per variant: the best and its margin (mean ReferenceModelMSE)", "",
             markdown_table(variant_winners(summary, variants)), ""]
    both = two_means(summary, [v.name for v in board.suite.variants if v.unseen])
    if both:
        lines += ["## Unseen dynamics: two means, two orders", "",
                  markdown_table(both[0]), "", both[1], ""]
    nominal = "nominal" if "nominal" in variants else variants[0]
    lines += [f"## Tracking the raw steps ({nominal})", "",
              "ReferenceModelMSE scores following the reference model, not the steps; this is "
              "each controller's error to the steps themselves.", "",
              markdown_table(raw_tracking(summary, variant=nominal)), ""]
    return lines


def markdown(board: Board, command: str = "python scripts/scoreboard.py") -> str:
    """The scoreboard as markdown: a short headline (10 columns), the full headline, the claims
    table, every metric per variant (mean / worst), the margins and limit-cycling cases, the
    hold case."""
    from armsim.experiments.summaries import exports_to_c
    from armsim.results import markdown_table

    suite, summary = board.suite, board.summary()
    labels = [e.label for e in board.entries]
    rows = headline_rows(board)
    several = len([v for v in suite.variants if v.payloads_kg is None]) > 1
    lines = [
        "# Controller scoreboard", "",
        f"`{command}` ({board.wall_s:.0f} s). References: seeds "
        f"{', '.join(map(str, suite.seeds))} (levels +-0.7 rad held 1-3 s, "
        f"{suite.duration_s:g} s each); payloads {', '.join(f'{p:g}' for p in suite.payloads_kg)}"
        f" kg; {len(suite.variants)} plant variant{'s' if len(suite.variants) > 1 else ''}; "
        f"{len(suite.cases)} cases per controller. Tuning may only use the training seeds "
        f"{TRAIN_SEEDS[0]}-{TRAIN_SEEDS[-1]}. ReferenceModelMSE: mean (angle - the "
        f"controller's reference model)^2; x best: over the lowest (MSE) and its square root "
        f"(RMS).", ""]
    if suite.uses_train_seeds:
        lines += [f"**Warning: seeds {suite.uses_train_seeds} are training seeds; tuned "
                  f"controllers have seen them.**", ""]
    both = [{**r, "x best (MSE / RMS)": f"{format_cell(r['x best (MSE)'])} / "
                                        f"{format_cell(r['x best (RMS)'])}"} for r in rows]
    short = [k for k in SHORT_HEADLINE if k in both[0] and (several or "any seen variant" not in k)]
    lines += ["## Headline (nominal plant, mean over seeds and payloads)", "",
              markdown_table(both, short), "", "## Every headline column", "",
              markdown_table(rows), "",
              *reader_sections(board), "## Controllers", "",
              markdown_table([{"controller": e.label, "is": e.config.controller,
                               "from": e.choice, "options": ", ".join(
                                   f"{k}={format_cell(v)}" for k, v in e.config.options.items()),
                               "exports to C": "yes" if exports_to_c(e.config.controller)
                               else "no"}
                              for e in board.entries]), "", "## Plant variants", "",
              markdown_table([{"variant": v.name, "what": v.description,
                               "seen in training or tuning": "no (unseen)" if v.unseen
                               else "yes"} for v in suite.variants]), "",
              "## Every metric, per variant: mean / worst case over seeds and payloads", "",
              "Worst: the largest value (the smallest for SettledFraction); means over the "
              "cases where a metric is defined.", ""]
    seen = [v.name for v in suite.variants if not v.unseen] + (["all variants"] if several
                                                               else [])
    unseen = [v.name for v in suite.variants if v.unseen]
    unseen += ["all unseen"] if len(unseen) > 1 else []
    for title, variants in (("", seen), ("unseen dynamics: ", unseen)):
        if not variants:
            continue
        if title:
            lines += ["## Unseen dynamics: every metric, per variant (mean / worst)", "",
                      "Each variant has at least one parameter outside every range that any "
                      "training, tuning or selection in the project uses "
                      "(`tests/test_unseen.py`): no controller here has seen these plants.",
                      ""]
        for m in METRICS:
            lines += [f"### {title}{m} ({METRIC_UNITS[m]}): {METRIC_DESCRIPTIONS[m]}", "",
                      "| controller | " + " | ".join(variants) + " |",
                      "|---|" + "---:|" * len(variants)]
            for lab in labels:
                cells = [f"{format_cell(summary[lab][v][m]['mean'])} / "
                         f"{format_cell(summary[lab][v][m]['worst'])}" for v in variants]
                lines.append(f"| {lab} | " + " | ".join(cells) + " |")
            lines.append("")
    lines += ["## Margins (nominal plant) and limit-cycling cases per variant", "",
              "Margins of the sampled loop linearised at 0 rad and 0.5 kg (`armsim analyze`; "
              "n/a: a law with no linear form); then, per variant, the cases whose error holds "
              "a sustained oscillation (LimitCycle), of the cases where it is defined.", "",
              margins_markdown(board), "", limit_cycle_markdown(board), ""]
    if suite.hold is not None:
        h = suite.hold
        lines += [f"## Hold at {h.angle_rad:g} rad: {h.pick_up_kg:g} kg picked up at "
                  f"{h.pick_up_s:g} s, dropped at {h.drop_s:g} s", "",
                  markdown_table([{"controller": e.label, **r} for e in board.entries
                                  for r in e.hold]), "",
                  f"Recovery: back inside {h.band_rad * 1e3:g} mrad of the reference for good "
                  f"(0: it never left the band; n/a: never back before the next change).", ""]
    lines += ["![scoreboard](scoreboard.png)", "", "![after a step](step_detail.png)", ""]
    return "\n".join(lines)


def write_board(board: Board, out: Path, command: str = "python scripts/scoreboard.py",
                extra_manifest: dict | None = None, figures: bool = True) -> list[Path]:
    """scoreboard.{md,csv,json}, cases.{csv,json}, scoreboard.png, step_detail.png and
    manifest.json in ``out``."""
    import csv
    import io

    from armsim.io import atomic_write_json, atomic_write_text
    from armsim.results import manifest

    out = Path(out)
    summary = board.summary()
    files = [out / "scoreboard.md", out / "scoreboard.csv", out / "scoreboard.json",
             out / "cases.csv", out / "cases.json"]
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["controller", "variant", "metric", "unit", "mean", "worst", "defined", "cases"])
    for lab, by_v in summary.items():
        for v, by_m in by_v.items():
            for m, a in by_m.items():
                w.writerow([lab, v, m, METRIC_UNITS[m], repr(a["mean"]), repr(a["worst"]),
                            a["defined"], a["cases"]])
    atomic_write_text(files[1], buf.getvalue())
    atomic_write_json(files[2], _plain({
        "command": command, "wall_s": board.wall_s, "suite": board.suite.to_dict(),
        "metrics": {m: {"unit": METRIC_UNITS[m], "description": METRIC_DESCRIPTIONS[m]}
                    for m in METRICS},
        "controllers": {e.label: {"choice": e.choice, "controller": e.config.controller,
                                  "options": e.config.options, "describe": e.description}
                        for e in board.entries},
        "headline": headline_rows(board), "summary": summary,
        "margins": {e.label: e.margins for e in board.entries},
        "limit_cycles": {e.label: {v: list(c) for v, c in
                                   limit_cycle_counts(e, board.suite).items()}
                         for e in board.entries},
        "hold": {e.label: e.hold for e in board.entries}}))
    rows = [r for e in board.entries for r in e.cases]
    keys = list(rows[0]) if rows else []
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(files[3], buf.getvalue())
    atomic_write_json(files[4], _plain(rows))
    from armsim.experiments.claims import (
        SavedBoard,
        bars,
        claims_markdown,
        family_claims,
        study_claims,
    )

    read = SavedBoard(out)
    claims = study_claims(read) + family_claims(read) + bars(read)
    atomic_write_text(files[0], markdown(board, command).replace(
        "## Every headline column", ("## Claims\n\n" + claims_markdown(claims) + "\n\n"
                                     if claims else "") + "## Every headline column"))
    if figures:
        files += [out / "scoreboard.png", out / "step_detail.png"]
        plot_board(board, files[-2])
        plot_step_detail(board, files[-1])
    files.append(out / "manifest.json")
    atomic_write_json(files[-1], _plain(manifest({"command": command,
                                                  "suite": board.suite.to_dict()},
                                                 **(extra_manifest or {}))))
    return files


# -- figures ---------------------------------------------------------------------------------
PANELS = (("ReferenceModelMSE", True), ("HoldOffset", True), ("WrongWayFraction", False),
          ("VoltageTotalVariation", True), ("TimeAtCurrentLimit", False),
          ("LimitCycleFraction", False))


def plot_board(board: Board, path: Path) -> None:
    """Bars per metric and variant: each controller's mean over seeds and payloads, a tick at
    its worst case."""
    plots.bars(path, board.summary(), [v.name for v in board.suite.variants], PANELS,
               f"scoreboard: bars = mean over {len(board.suite.seeds)} references x "
               f"{len(board.suite.payloads_kg)} payloads, black ticks = worst case (lower is "
               f"better)")


def plot_step_detail(board: Board, path: Path) -> None:
    """Every controller right after a step, at 0.5 kg and at the lightest payload."""
    cases, where = board.suite.cases, trace_cases(board.suite)
    plots.after_a_step(path, {
        f"{title}: {cases[where[key]].payload_kg:g} kg, seed {cases[where[key]].seed}, "
        f"{cases[where[key]].variant.name}": {e.label: e.traces[key] for e in board.entries}
        for key, title in (("mid", "payload near 0.5 kg"), ("light", "lightest payload"))})
