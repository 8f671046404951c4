"""One evaluation for every experiment: a controller on a set of cases, every case one arm of
a batched plant, and the metrics of each.

:class:`Cases` are the arms' parameters, their references sampled at every physics step,
payload events, faults and sensor-noise seeds, and a label per case (what it is: variant,
seed, payload, ...). :func:`evaluate` runs a controller built for ``cases.n`` arms on them
(or a factory of one per shard, on a ``ShardedPlant``) and measures every arm against the
output of the controller's reference model (``armsim.metrics.tracking_metrics``, the drive's
current limit of each arm), the model simulated once per distinct reference. The scoreboard,
the tuners' objectives, the neural controller's loss and selection gate, the held-out checks,
the sweep's MuJoCo check and the eval commands are all this call on their own cases.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from armsim.faults import Faults
from armsim.metrics import holds, tracking_metrics
from armsim.model import DEFAULT_XML
from armsim.params import ArmParams, MotorParams, SensorParams, SimConfig
from armsim.plant import Plant
from armsim.reference_model import ReferenceModel
from armsim.trajectory import Trajectory


@dataclass
class Cases:
    """N cases, one arm each.

    Attributes:
        arms, motors, sensors: per-case parameters (the starting payload in ``arms``).
        references: (n_steps, N) reference angles at every physics step (rad).
        config: physics step, control period, duration and initial angle.
        labels: per case, what it is (merged into its metrics row).
        payload_events: ``(time_s, payload of every arm from then on)`` pairs.
        faults: plant faults, one Faults for every case or one per case.
        seeds: per-case sensor-noise seeds (default ``config.seed``).
        xml_path: the MJCF scene.
    """

    arms: list[ArmParams]
    motors: list[MotorParams]
    sensors: list[SensorParams]
    references: np.ndarray
    config: SimConfig
    labels: list[dict] = field(default_factory=list)
    payload_events: list = field(default_factory=list)
    faults: Faults | list[Faults] | None = None
    seeds: list[int] | None = None
    xml_path: Path | str = DEFAULT_XML
    _holds: list | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not self.labels:
            self.labels = [{} for _ in self.arms]

    @property
    def n(self) -> int:
        return len(self.arms)

    def column(self, key: str) -> np.ndarray:
        """A label of every case as an (N,) array."""
        return np.array([lab[key] for lab in self.labels])

    def subset(self, sel: slice) -> Cases:
        """The cases of ``sel`` (a slice of the arms)."""
        per = self.faults[sel] if isinstance(self.faults, list) else self.faults
        return Cases(self.arms[sel], self.motors[sel], self.sensors[sel],
                     self.references[:, sel], self.config, self.labels[sel],
                     [(t, np.asarray(p)[sel]) for t, p in self.payload_events], per,
                     None if self.seeds is None else self.seeds[sel], self.xml_path)

    def tiled(self, copies: int) -> Cases:
        """``copies`` copies side by side (case j of copy c is arm c * N + j): the cases of a
        whole population of candidates in one plant."""
        per = self.faults * copies if isinstance(self.faults, list) else self.faults
        return Cases(self.arms * copies, self.motors * copies, self.sensors * copies,
                     np.tile(self.references, (1, copies)), self.config,
                     [dict(lab) for lab in self.labels] * copies,
                     [(t, np.tile(p, copies)) for t, p in self.payload_events], per,
                     None if self.seeds is None else self.seeds * copies, self.xml_path)

    def plant(self, islands: bool = False) -> Plant:
        """The batched plant of these cases (build once, run many times)."""
        return Plant(self.arms, self.motors, self.sensors, self.config, self.xml_path,
                     seeds=self.seeds, islands=islands)

    def run(self, plant, controller) -> Trajectory:
        """One closed-loop run of every case on ``plant`` (from :meth:`plant`, or a
        ``ShardedPlant`` with a controller factory)."""
        return plant.run(controller, self.references, payload_events=self.payload_events,
                         faults=self.faults)

    def hold_ends(self) -> list[list[tuple[int, int]]]:
        """Per case, (start, end) sample indices of each hold that follows a step."""
        if self._holds is None:
            self._holds = [holds(self.references[:, j])[1:] for j in range(self.n)]
        return self._holds


def sampled(references: Sequence, config: SimConfig) -> np.ndarray:
    """References (objects with ``sample(t_s)``) at every physics step, (n_steps, N)."""
    t = np.arange(config.n_steps) * config.physics_dt_s
    return np.column_stack([np.asarray(r.sample(t), dtype=float) for r in references])


def cases_of(params: Sequence[tuple[ArmParams, MotorParams, SensorParams]], references,
             config: SimConfig, labels: Sequence[dict] | None = None, **kwargs) -> Cases:
    """Cases from (arm, motor, sensor) triples and one reference each (objects or the
    (n_steps, N) array)."""
    arms, motors, sensors = (list(x) for x in zip(*params, strict=True))
    refs = references if isinstance(references, np.ndarray) else sampled(references, config)
    return Cases(arms, motors, sensors, refs, config, list(labels or []), **kwargs)


def model_outputs(cases: Cases, model: ReferenceModel) -> np.ndarray:
    """The reference model's output on every case's reference, from rest at the initial
    angle, (n_steps, N); simulated once per distinct reference."""
    cols = {cases.references[:, k].tobytes(): k for k in range(cases.n)}
    first = list(cols.values())
    ys = model.simulate(cases.references[:, first], cases.config.physics_dt_s,
                        y0=cases.config.initial_angle_rad)
    where = {key: j for j, key in enumerate(cols)}
    return ys[:, [where[cases.references[:, k].tobytes()] for k in range(cases.n)]]


@dataclass
class Evaluation:
    """What :func:`evaluate` measured: ``rows`` (per case: its label and every metric), the
    run's trajectory and the reference model's output."""

    cases: Cases
    rows: list[dict]
    trajectory: Trajectory
    y_model: np.ndarray
    reference_model: ReferenceModel


def reference_model_of(controller) -> ReferenceModel:
    """The model a controller follows (its ``reference_model``), else wn = 3 rad/s, zeta = 1."""
    return getattr(controller, "reference_model", None) or ReferenceModel()


def evaluate(controller, cases: Cases, plant=None, *, reference_model: ReferenceModel | None
             = None, y_model: np.ndarray | None = None, metrics: bool = True) -> Evaluation:
    """Run ``controller`` on every case and measure each.

    Args:
        controller: a controller for ``cases.n`` arms, or (on a ``ShardedPlant``) a factory
            called with each shard's slice.
        cases: the cases.
        plant: the plant to run on (default ``cases.plant()``; reuse one across calls).
        reference_model: what ReferenceModelMSE and the hold metrics compare with (default
            the controller's own, else wn = 3 rad/s, zeta = 1).
        y_model: the model's output on the references, if already known.
        metrics: compute ``tracking_metrics`` per case (else ``rows`` is empty: a caller
            that scores the trajectory itself).
    """
    plant = plant or cases.plant()
    traj = cases.run(plant, controller)
    rm = reference_model or reference_model_of(controller)
    if y_model is None:
        y_model = model_outputs(cases, rm)
    rows = []
    if metrics:
        for k in range(cases.n):
            a = traj.arm(k)
            rows.append({**cases.labels[k], **tracking_metrics(
                a.time_s, a.reference_rad, a.angle_rad, a.voltage_v, a.current_a,
                y_model[:, k], current_limit_a=cases.motors[k].current_limit_a)})
    return Evaluation(cases, rows, traj, y_model, rm)

