"""The scoreboard's unseen-dynamics suite lies outside every plant that training, tuning or a
selection gate sees (``armsim.training.cases.seen_plants``, read from the training code's own
objects), and the seen variants inside."""

from __future__ import annotations

from dataclasses import replace

import pytest

from armsim.experiments.scoreboard import PAYLOADS_KG, SEEN_VARIANTS, UNSEEN_VARIANTS
from armsim.params import ArmParams, MotorParams, SensorParams
from armsim.training.cases import plant_values, seen_plants, seen_ranges


def values(variant, payload_kg: float) -> dict[str, float]:
    return plant_values(*variant.params(replace(ArmParams(), payload_kg=payload_kg),
                                        MotorParams(), SensorParams()))


def outside(variant) -> dict[float, list[str]]:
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
    hull = seen_ranges()
    assert hull["payload_kg"] == (0.0, 2.0)  # the ann gate's 2 kg is the heaviest seen
    assert hull["coulomb_friction_nm"][1] == pytest.approx(2.5 * 0.18)


@pytest.mark.parametrize("variant", UNSEEN_VARIANTS, ids=lambda v: v.name)
def test_every_unseen_variant_leaves_every_seen_range(variant):
    assert variant.unseen
    for payload, names in outside(variant).items():
        assert names, f"{variant.name} at {payload} kg lies inside the seen plants"


@pytest.mark.parametrize("variant", SEEN_VARIANTS, ids=lambda v: v.name)
def test_the_seen_variants_are_seen(variant):
    """The check can fail: the board's other variants lie inside the training ranges."""
    assert not variant.unseen
    assert all(not names for names in outside(variant).values()), outside(variant)


def test_the_suite_has_at_least_seven_unseen_variants():
    assert len(UNSEEN_VARIANTS) >= 7
