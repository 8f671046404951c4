"""The scoreboard's unseen-dynamics suite lies outside every plant that training, tuning or a
selection gate sees (``armsim.training.cases.seen_plants``, read from the training code's own
objects), and the seen variants inside.

An unseen variant must leave every seen family of plants (some parameter outside that
family's range): the robust forms' structures (``armsim.training.cases.TRAINING_STRUCTURES``,
a flexible joint at 7 and 32 Hz, 0.2 mrad free play, a 3 ms delay) bracket the unseen
structural values, so the hull of all families would contain them; no single family does."""

from __future__ import annotations

from dataclasses import replace

import pytest

from armsim.experiments.scoreboard import PAYLOADS_KG, SEEN_VARIANTS, UNSEEN_VARIANTS
from armsim.params import ArmParams, MotorParams, SensorParams
from armsim.training.cases import (
    TRAINING_STRUCTURES,
    plant_values,
    seen_plants,
    seen_ranges,
)
from armsim.training.neural_fly import STRUCTURES as NEURAL_FLY_STRUCTURES

# every structure a training or tuning runs on: the robust forms' and neural-fly's
ALL_STRUCTURES = TRAINING_STRUCTURES + NEURAL_FLY_STRUCTURES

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
