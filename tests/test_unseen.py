"""The scoreboard's unseen-dynamics suite lies outside every plant that training, tuning or a
selection gate sees (:func:`seen_plants`, read from the training code's own objects), and the
seen variants inside.

An unseen variant must leave every seen family of plants (some parameter outside that
family's range): the robust forms' structures (``armsim.training.cases.TRAINING_STRUCTURES``,
a flexible joint at 7 and 32 Hz, 0.2 mrad free play, a 3 ms delay) bracket the unseen
structural values, so the hull of all families would contain them; no single family does."""

from __future__ import annotations

import math
from dataclasses import asdict, replace

import pytest

from armsim.experiments.scoreboard import PAYLOADS_KG, SEEN_VARIANTS, UNSEEN_VARIANTS
from armsim.params import ArmParams, MotorParams, SensorParams
from armsim.training.cases import ROBUST_CASES, TRAINING_STRUCTURES, TUNING_CASES
from armsim.training.neural_fly import STRUCTURES as NEURAL_FLY_STRUCTURES

# every structure a training or tuning runs on: the robust forms' and neural-fly's
ALL_STRUCTURES = TRAINING_STRUCTURES + NEURAL_FLY_STRUCTURES


def plant_values(arm, motor, sensor) -> dict[str, float]:
    """Every numeric parameter of a plant by name; a rigid joint's stiffness (None) is inf."""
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
    from armsim.training import ann, population
    from armsim.training.ann_mrc.data import ExcitationConfig
    from armsim.training.ann_mrc.train import AnnMrcTrainConfig
    from armsim.training.rl import RLTrainConfig
    from armsim.training.tuning import DEFAULT_PAYLOADS_KG

    arm, motor, sensor = ArmParams(), MotorParams(), SensorParams()
    out = {}
    for name, d in (("armsim.training.cases.TUNING_CASES", TUNING_CASES),
                    ("armsim.training.ann.IDENT_CASES", ann.IDENT_CASES)):
        out[name] = _box(arm, motor, sensor, d.payload_kg, d.friction_factor,
                         d.resistance_factor, d.noise_std_rad)
    gate_p = (min(population.GATE_PAYLOADS_KG), max(population.GATE_PAYLOADS_KG))
    out["armsim.training.population gates"] = _box(
        arm, motor, sensor, gate_p,
        (min(population.GATE_FRICTION), max(population.GATE_FRICTION)),
        (min(population.GATE_RESISTANCE), max(population.GATE_RESISTANCE)))
    out["armsim.training.tuning (suite cases)"] = _box(
        arm, motor, sensor, (min(DEFAULT_PAYLOADS_KG), max(DEFAULT_PAYLOADS_KG)))
    for name, rng in (("armsim.training.ann_mrc data", ExcitationConfig().payload_range_kg),
                      ("armsim.training.ann_mrc training", AnnMrcTrainConfig().payload_range_kg)):
        out[name] = _box(arm, motor, sensor, rng)
    env = RLTrainConfig().env
    from armsim.envs.task import ArmPositionConfig

    cfg = ArmPositionConfig(**env)
    p = cfg.payload_kg if isinstance(cfg.payload_kg, tuple) else (cfg.payload_kg,) * 2
    out["armsim.training.rl (ArmPosition-v0)"] = _box(arm, motor, sensor, p,
                                                      noise_std_rad=(cfg.noise_std_rad,) * 2)
    from armsim.training.rl import structure_options

    structural = ArmPositionConfig(**env, structures=structure_options())
    for k, st in enumerate(structural.structures):  # rl-structural's arms (--structures)
        st_arm, st_sensor = structural.arm_structure(k, sensor)
        out[f"armsim.training.rl --structures training ({dict(st)['name']})"] = _box(
            st_arm, motor, st_sensor, p, noise_std_rad=(cfg.noise_std_rad,) * 2)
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


STRUCTURAL = ("joint_stiffness_nm_per_rad", "joint_damping_nm_s_per_rad", "backlash_rad",
              "delay_s")


def values(variant, payload_kg: float) -> dict[str, float]:
    return plant_values(*variant.params(replace(ArmParams(), payload_kg=payload_kg),
                                        MotorParams(), SensorParams()))


def inside(variant) -> dict[float, list[str]]:
    """Per payload of the variant, the seen families whose every range holds it."""
    families = seen_plants()
    out = {}
    for p in variant.payloads_kg or PAYLOADS_KG:
        v = values(variant, p)
        out[p] = [name for name, box in families.items()
                  if all(box[k][0] <= x <= box[k][1] for k, x in v.items())]
    return out


def outside_hull(variant) -> dict[float, list[str]]:
    """Per payload of the variant, the parameters outside the hull of every seen range."""
    hull = seen_ranges()
    out = {}
    for p in variant.payloads_kg or PAYLOADS_KG:
        v = values(variant, p)
        out[p] = [k for k, x in v.items() if not hull[k][0] <= x <= hull[k][1]]
    return out


def test_the_seen_plants_come_from_every_trainer():
    sources = seen_plants()
    assert len(sources) >= 6
    assert any("ROBUST_CASES" in name for name in sources)
    assert any("neural_fly.DATA_CASES" in name for name in sources)
    hull = seen_ranges()
    assert hull["payload_kg"] == (0.0, 2.0)  # the ann gate's 2 kg is the heaviest seen
    assert hull["coulomb_friction_nm"][1] == pytest.approx(2.5 * 0.18)


@pytest.mark.parametrize("variant", UNSEEN_VARIANTS, ids=lambda v: v.name)
def test_every_unseen_variant_leaves_every_seen_family(variant):
    assert variant.unseen
    for payload, families in inside(variant).items():
        assert not families, f"{variant.name} at {payload} kg lies inside {families}"


@pytest.mark.parametrize("variant", UNSEEN_VARIANTS, ids=lambda v: v.name)
def test_no_structural_training_value_is_an_unseen_one(variant):
    """The robust forms' flexible joints, free play and delay differ from every unseen
    variant's own value of that parameter (not only some other parameter)."""
    unseen = {k: x for k, x in values(variant, PAYLOADS_KG[0]).items() if k in STRUCTURAL}
    nominal = plant_values(ArmParams(), MotorParams(), SensorParams())
    changed = {k: x for k, x in unseen.items() if x != nominal[k]}
    for st in ALL_STRUCTURES:
        st_arm, st_sensor = st.apply(ArmParams(), SensorParams())
        seen = plant_values(st_arm, MotorParams(), st_sensor)
        for k, x in changed.items():
            assert seen[k] != pytest.approx(x, rel=0.1), (variant.name, st.name, k)


def test_the_rl_training_structures_are_the_robust_forms_ones():
    """``train rl --structures training`` puts arm k on TRAINING_STRUCTURES[k % 6] with the
    values Structure.apply gives (so the checks on ALL_STRUCTURES cover rl-structural)."""
    from armsim.envs.task import ArmPositionConfig
    from armsim.training.rl import structure_options

    cfg = ArmPositionConfig(structures=structure_options())
    assert len(cfg.structures) == len(TRAINING_STRUCTURES)
    for k in range(2 * len(TRAINING_STRUCTURES)):
        st = TRAINING_STRUCTURES[k % len(TRAINING_STRUCTURES)]
        assert cfg.arm_structure(k, SensorParams()) == st.apply(ArmParams(), SensorParams())


def test_the_training_structures_stay_off_the_unseen_spans():
    """Flexible joints outside the unseen 10-25 Hz, free play below the unseen 0.5 mrad,
    delays none of the unseen 1, 2, 4 ms: the check can fail (a 15 Hz structure would)."""
    for st in ALL_STRUCTURES:
        assert st.flex_hz is None or not 10.0 <= st.flex_hz <= 25.0, st
        assert st.backlash_rad < 0.3e-3, st
        assert all(abs(st.delay_s - d) > 0.4e-3 for d in (1e-3, 2e-3, 4e-3)), st
    for structures in (TRAINING_STRUCTURES, NEURAL_FLY_STRUCTURES):
        assert {st.flex_hz is not None for st in structures} == {True, False}


@pytest.mark.parametrize("variant", SEEN_VARIANTS, ids=lambda v: v.name)
def test_the_seen_variants_are_seen(variant):
    """The check can fail: the board's other variants lie inside the training ranges."""
    assert not variant.unseen
    assert all(not names for names in outside_hull(variant).values()), outside_hull(variant)
    assert all(inside(variant).values()), inside(variant)


def test_the_suite_has_at_least_seven_unseen_variants():
    assert len(UNSEEN_VARIANTS) >= 7
