"""Which references and plants training and tuning may see, and the loss they are scored by.

The seeds of ``RandomStepsReference`` are split once:

* :data:`TRAIN_SEEDS` (100-115): the only scoreboard-kind references tuning may use
  (``armsim.training.tuning`` refuses others);
* :data:`TEST_SEEDS` (900-903): the scoreboard's held-out references, never seen by any
  training, tuning or selection;
* :data:`SELECTION_SEEDS` (2000-2015): the neural controller's selection gate;
* :data:`USED_ELSEWHERE`: the defaults of ``RandomStepsReference`` (0), eval_step (2024), the
  study ANN's MuJoCo check and the sweep's evaluation (12345, 23456, 34567).

Randomised cases (``armsim.randomization``) draw their reference seeds from [2^32, 2^62), so
none of these. :data:`TUNING_CASES` are the cases the neural controller's scalars and the
robust baselines are tuned on, scored by :func:`tracking_loss`::

    log10(ReferenceModelMSE) + 0.25 log10(HoldOffset + 2e-5 rad)
        + 0.02 * RMS(dV/dt) / (1000 V/s) + 0.1 * max(0, PeakCurrent - 8 A)

the tracking of the reference model, the offset late in each hold (HoldOffset as
``armsim.metrics`` defines it), a penalty on voltage changes and one on current above 8 A;
logarithms, so that a noise-free case (MSE near 1e-9) and a noisy one (near 1e-6) weigh alike.

:data:`ROBUST_CASES` are the cases of the robust forms: randomised cases like
:data:`TUNING_CASES`, each on one of the plant structures :data:`TRAINING_STRUCTURES` (rigid,
a flexible joint at 7 and 32 Hz, a 0.2 mrad gear free play, a 3 ms measurement delay; 32 Hz
is about the stiffest joint MuJoCo steps stably at 1 ms with no payload), every one of them
outside the scoreboard's unseen variants (flexible joints at 10-25 Hz, free play of 0.5 and
2 mrad, delays of 1, 2 and 4 ms; ``tests/test_unseen.py``), scored by :func:`robust_loss`:
:func:`tracking_loss` plus ``LIMIT_CYCLE_WEIGHT`` times the share of the hold windows in
which the angle or the current oscillates (``armsim.metrics``'s limit-cycle test; the
current's at ``CURRENT_CYCLE_MIN_A``), and a fixed ``UNSTABLE_LOSS`` for a run
that leaves the finite numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from armsim.errors import UserError
from armsim.metrics import HOLD_END_WINDOW_S, detect_limit_cycle, limit_cycle_windows
from armsim.params import ArmParams, MotorParams, SensorParams, SimConfig
from armsim.randomization import CaseDistribution, Cases, draw
from armsim.references import RandomStepsReference

TRAIN_SEEDS = tuple(range(100, 116))
TEST_SEEDS = (900, 901, 902, 903)
SELECTION_SEEDS = tuple(range(2000, 2016))
USED_ELSEWHERE = (0, 2024, 12345, 23456, 34567)
REFERENCE_RANGE_RAD = (-0.7, 0.7)
REFERENCE_HOLD_S = (1.0, 3.0)
TUNING_CASES = CaseDistribution(n_cases=24, seed=2024)
ROBUST_CASES = CaseDistribution(n_cases=12, duration_s=10.0, seed=2032)
LIMIT_CYCLE_WEIGHT = 20.0  # loss per unit share of hold windows that ring
CURRENT_CYCLE_MIN_A = 0.5  # a sustained current oscillation of 0.5 A or more rings
UNSTABLE_LOSS = 10.0  # the loss of a case whose run leaves the finite numbers
LOSS_WEIGHTS = {"hold_offset": 0.25, "hold_offset_floor_rad": 2e-5,
                "voltage_rate_per_kv_s": 0.02, "current_per_a": 0.1, "current_free_a": 8.0}


def suite_reference(seed: int) -> RandomStepsReference:
    """The scoreboard's (and the tuner's) reference for one seed: levels uniform in +-0.7 rad
    held 1-3 s."""
    return RandomStepsReference(seed=seed, low_rad=REFERENCE_RANGE_RAD[0],
                                high_rad=REFERENCE_RANGE_RAD[1], min_hold_s=REFERENCE_HOLD_S[0],
                                max_hold_s=REFERENCE_HOLD_S[1])


def refuse_test_seeds(seeds, what: str = "training") -> None:
    """Raise a UserError naming the scoreboard's test seeds among ``seeds``."""
    test = sorted(set(seeds) & set(TEST_SEEDS))
    if test:
        raise UserError(f"{what}: seeds {test} are the scoreboard's test seeds; training "
                        f"must not see them")


def check_train_seeds(seeds) -> None:
    """Tuning may only use :data:`TRAIN_SEEDS`; a test seed is refused by name."""
    refuse_test_seeds(seeds, "tuning")
    other = sorted(set(seeds) - set(TRAIN_SEEDS))
    if other or not seeds:
        raise UserError(f"tuning: seeds {other or '(none)'} are not training seeds; tuning may "
                        f"only use {TRAIN_SEEDS[0]}-{TRAIN_SEEDS[-1]}")


def tracking_loss(cases: Cases, traj, y_model: np.ndarray) -> dict[str, np.ndarray]:
    """The loss of every arm of a run on ``cases`` (module docstring), with its parts:
    ``ReferenceModelMSE``, ``HoldOffset``, ``VoltageRateRMS`` (V/s), ``PeakCurrent`` (A) and
    ``loss``, each an (n,) array; ``y_model``: the reference model's output on the cases'
    references."""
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


# -- the plants training sees ------------------------------------------------------------------
def plant_values(arm, motor, sensor) -> dict[str, float]:
    """Every numeric parameter of a plant by name; a rigid joint's stiffness (None) is inf."""
    from dataclasses import asdict

    out = {}
    for part in (arm, motor, sensor):
        for k, v in asdict(part).items():
            if v is None and k == "joint_stiffness_nm_per_rad":
                v = math.inf
            if isinstance(v, int | float) and not isinstance(v, bool):
                out[k] = float(v)
    return out


def _box(arm, motor, sensor, payload_kg=(0.0, 0.0), friction=(1.0, 1.0),
         resistance=(1.0, 1.0), noise_std_rad=(0.0, 0.0)) -> dict[str, tuple[float, float]]:
    """Every parameter's range in a family of plants: the nominal values, with the payload,
    the friction factor (on Coulomb and viscous friction), the resistance factor and the
    noise ranging as given."""

    box = {k: (v, v) for k, v in plant_values(arm, motor, sensor).items()}
    for key in ("coulomb_friction_nm", "viscous_damping_nm_s_per_rad"):
        box[key] = (friction[0] * box[key][0], friction[1] * box[key][1])
    r = box["resistance_ohm"]
    box["resistance_ohm"] = (resistance[0] * r[0], resistance[1] * r[1])
    box["payload_kg"], box["noise_std_rad"] = tuple(payload_kg), tuple(noise_std_rad)
    return box


def seen_plants() -> dict[str, dict[str, tuple[float, float]]]:
    """Every family of plants that a training, a tuning or a selection gate of the project
    runs on, by where it is defined: ``{source: {parameter: (low, high)}}``, the parameters
    those of ArmParams, MotorParams and SensorParams (a parameter no source varies is its
    nominal value). Read from the objects the training code uses, so a widened range shows
    here. The identification's random plants (``armsim.training.excite``) are left out: no
    controller is trained or tuned on them (they test the fit)."""
    from armsim.params import ArmParams, MotorParams, SensorParams
    from armsim.training import ann
    from armsim.training.ann_mrc.data import ExcitationConfig
    from armsim.training.ann_mrc.train import TrainConfig as MrcConfig
    from armsim.training.rl import RLTrainConfig
    from armsim.training.tuning import DEFAULT_PAYLOADS_KG

    arm, motor, sensor = ArmParams(), MotorParams(), SensorParams()
    out = {}
    for name, d in (("armsim.training.cases.TUNING_CASES", TUNING_CASES),
                    ("armsim.training.ann.IDENT_CASES", ann.IDENT_CASES)):
        out[name] = _box(arm, motor, sensor, d.payload_kg, d.friction_factor,
                         d.resistance_factor, d.noise_std_rad)
    gate_p = (min(ann.GATE_PAYLOADS_KG), max(ann.GATE_PAYLOADS_KG))
    out["armsim.training.ann gates"] = _box(
        arm, motor, sensor, gate_p, (min(ann.GATE_FRICTION), max(ann.GATE_FRICTION)),
        (min(ann.GATE_RESISTANCE), max(ann.GATE_RESISTANCE)))
    out["armsim.training.tuning (suite cases)"] = _box(
        arm, motor, sensor, (min(DEFAULT_PAYLOADS_KG), max(DEFAULT_PAYLOADS_KG)))
    for name, rng in (("armsim.training.ann_mrc data", ExcitationConfig().payload_range_kg),
                      ("armsim.training.ann_mrc training", MrcConfig().payload_range_kg)):
        out[name] = _box(arm, motor, sensor, rng)
    env = RLTrainConfig().env
    from armsim.envs.task import ArmPositionConfig

    cfg = ArmPositionConfig(**env)
    p = cfg.payload_kg if isinstance(cfg.payload_kg, tuple) else (cfg.payload_kg,) * 2
    out["armsim.training.rl (ArmPosition-v0)"] = _box(arm, motor, sensor, p,
                                                      noise_std_rad=(cfg.noise_std_rad,) * 2)
    d = ROBUST_CASES
    for st in TRAINING_STRUCTURES:
        st_arm, st_sensor = st.apply(arm, sensor)
        out[f"armsim.training.cases.ROBUST_CASES ({st.name})"] = _box(
            st_arm, motor, st_sensor, d.payload_kg, d.friction_factor, d.resistance_factor,
            d.noise_std_rad)
    from armsim.training import neural_fly

    for label, d in (("DATA_CASES", neural_fly.DATA_CASES),
                     ("SELECTION_CASES", neural_fly.SELECTION_CASES)):
        for st in neural_fly.STRUCTURES:
            st_arm, st_sensor = st.apply(arm, sensor)
            box = _box(st_arm, motor, st_sensor, d.payload_kg, d.friction_factor,
                       d.resistance_factor, d.noise_std_rad)
            # Stribeck on some of its cases: static friction up to Fc's top plus the excess
            box["static_friction_nm"] = (0.0, box["coulomb_friction_nm"][1]
                                         + neural_fly.STRIBECK_STATIC_NM[1])
            out[f"armsim.training.neural_fly.{label} ({st.name})"] = box
    return out


def seen_ranges() -> dict[str, tuple[float, float]]:
    """The hull of :func:`seen_plants` per parameter: a value outside it is outside every
    range any training, tuning or selection uses. The robust forms' structures make the
    hull of the structural parameters (joint stiffness and damping, free play, delay) span
    the unseen values between them: a plant is unseen when it lies outside every family of
    :func:`seen_plants` (``tests/test_unseen.py``), not only outside this hull."""
    hull: dict[str, tuple[float, float]] = {}
    for box in seen_plants().values():
        for k, (lo, hi) in box.items():
            a, b = hull.get(k, (lo, hi))
            hull[k] = (min(a, lo), max(b, hi))
    return hull


# -- the robust forms' cases -----------------------------------------------------------------
@dataclass(frozen=True)
class Structure:
    """A plant structure training may see: a flexible joint, a gear free play or a
    measurement delay on the randomised plant (each off by default: the rigid arm).

    Attributes:
        name: a label.
        flex_hz: the flexible joint's locked-motor frequency at the nominal payload (Hz,
            ``ArmParams.with_flexible_joint`` at its default damping ratio); None: rigid.
        backlash_rad: gear free play (rad).
        delay_s: measurement delay (s, a whole number of physics steps).
    """

    name: str
    flex_hz: float | None = None
    backlash_rad: float = 0.0
    delay_s: float = 0.0

    def apply(self, arm: ArmParams, sensor: SensorParams) -> tuple[ArmParams, SensorParams]:
        """``arm`` and ``sensor`` with this structure (the flexible joint's stiffness set
        against the nominal payload, as the scoreboard's variants set theirs)."""
        if self.flex_hz is not None:
            flex = arm.with_flexible_joint(self.flex_hz, payload_kg=ArmParams().payload_kg)
            arm = replace(arm, joint_stiffness_nm_per_rad=flex.joint_stiffness_nm_per_rad,
                          joint_damping_nm_s_per_rad=flex.joint_damping_nm_s_per_rad)
        if self.backlash_rad:
            arm = replace(arm, backlash_rad=self.backlash_rad)
        if self.delay_s:
            sensor = replace(sensor, delay_s=self.delay_s)
        return arm, sensor


TRAINING_STRUCTURES = (
    Structure("rigid"),
    Structure("flexible-joint-7Hz", flex_hz=7.0),
    Structure("flexible-joint-32Hz", flex_hz=32.0),
    Structure("backlash-0.2mrad", backlash_rad=2e-4),
    Structure("delay-3ms", delay_s=3e-3),
    Structure("rigid"),
)


def robust_cases(arm: ArmParams | None = None, motor: MotorParams | None = None,
                 sensor: SensorParams | None = None, config: SimConfig | None = None,
                 dist: CaseDistribution = ROBUST_CASES,
                 structures: tuple[Structure, ...] = TRAINING_STRUCTURES) -> Cases:
    """The cases of ``dist`` (``armsim.randomization.draw``), case j on structure
    ``structures[j % len(structures)]``, labelled with its name."""
    cases = draw(dist, arm, motor, sensor, config)
    arms, sensors, labels = [], [], []
    for j, (a, s) in enumerate(zip(cases.arms, cases.sensors, strict=True)):
        st = structures[j % len(structures)]
        a, s = st.apply(a, s)
        arms.append(a)
        sensors.append(s)
        labels.append({**cases.labels[j], "structure": st.name})
    return replace(cases, arms=arms, sensors=sensors, labels=labels)


def robust_loss(cases: Cases, traj, y_model: np.ndarray) -> dict[str, np.ndarray]:
    """:func:`tracking_loss` with the limit-cycle penalty of the robust forms (module
    docstring): ``RingingFraction`` (the share of each case's hold windows where the angle's
    error to the model, or the current, oscillates) and ``loss``, with tracking_loss's parts,
    each an (n,) array."""
    out = tracking_loss(cases, traj, y_model)
    y, i = traj.columns["angle_rad"], traj.columns["current_a"]
    r, dt = cases.references, cases.config.physics_dt_s
    ringing = np.zeros(cases.n)
    finite = np.all(np.isfinite(y), axis=0) & np.all(np.isfinite(i), axis=0)
    for j in range(cases.n):
        if not finite[j]:
            continue
        windows = limit_cycle_windows(r[:, j], y_model[:, j], dt)
        hits = sum(detect_limit_cycle(y[a:b, j] - y_model[a:b, j], dt)[0]
                   or detect_limit_cycle(i[a:b, j], dt, min_amplitude=CURRENT_CYCLE_MIN_A)[0]
                   for a, b in windows)
        ringing[j] = hits / len(windows) if windows else 0.0
    loss = out["loss"] + LIMIT_CYCLE_WEIGHT * ringing
    out["RingingFraction"] = ringing
    out["loss"] = np.where(finite & np.isfinite(loss), loss, UNSTABLE_LOSS)
    return out
