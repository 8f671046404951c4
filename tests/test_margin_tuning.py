"""The tuners' margin constraint: the sensitivity peak of a candidate's feedback law on the
linearised training structures (never an unseen variant), the penalty it pays beyond the
bound, and the shipped forms that were tuned with it."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from armsim.errors import UserError
from armsim.experiments.scoreboard import VARIANTS
from armsim.linear import margins
from armsim.params import ArmParams, MotorParams, SensorParams
from armsim.training.cases import ROBUST_CASES, TRAINING_STRUCTURES, robust_cases
from armsim.training.loop_laws import (
    MARGIN_PAYLOADS_KG,
    feedback_law,
    margin_penalty,
    margin_plants,
    sensitivity_peak,
    sensitivity_peaks,
)
from armsim.training.population import PopulationObjective
from armsim.training.tuning import MS_UNSTABLE_LOSS, MS_WEIGHT, Objective, TuningSpec
from controllers import registry

DT_S = 1e-3
MARGIN_FORMS = ("pid-structural", "pid2dof-ff-structural", "ctff-structural", "ann-structural",
                "ann-adaptive-structural")


def ctff(kp: float, ki: float):
    return registry.make_controller("ctff", DT_S, MotorParams().supply_voltage_v, 1,
                                    {"kp": kp, "ki": ki})


def test_the_margin_plants_are_the_training_structures_only():
    """Each plant is a training structure (tests/test_unseen.py keeps those off every unseen
    variant) at a payload of the robust cases' range: the flexible joints' frequencies and the
    delays are the structures' own, none an unseen variant's."""
    plants = margin_plants(DT_S)
    flex = {round(a.locked_motor_frequency_hz(0.5), 6) for _, a, _ in plants if a.flexible}
    assert flex == {st.flex_hz for st in TRAINING_STRUCTURES if st.flex_hz is not None}
    delays = {round(p.nstates - plants[0][2].nstates) for lab, a, p in plants
              if not a.flexible}  # a 3 ms delay at 1 ms adds three states
    assert delays == {0, 3}
    assert {a.payload_kg for _, a, _ in plants} == set(MARGIN_PAYLOADS_KG)
    unseen = [v.params(ArmParams(), MotorParams(), SensorParams()) for v in VARIANTS
              if v.unseen]
    unseen_hz = {round(a.locked_motor_frequency_hz(0.5), 6) for a, _, _ in unseen
                 if a.flexible}
    assert unseen_hz and not flex & unseen_hz
    assert 3e-3 not in {s.delay_s for _, _, s in unseen}


@pytest.mark.parametrize("flex_hz", [None, 7.0])
def test_the_grid_peak_is_the_analysis_ms(flex_hz):
    """The tuner's Ms (one grid, every frequency at once) is analyze's (grid and refinement)
    to the grid's resolution, rigid and on a lightly damped joint."""
    arm = ArmParams() if flex_hz is None else ArmParams().with_flexible_joint(flex_hz)
    plants = [p for p in margin_plants(DT_S, payloads_kg=(0.5,))
              if p[1].flexible == (flex_hz is not None) and not p[0].startswith("delay")]
    c = ctff(8.0, 20.0)
    law, _ = feedback_law(c, "ctff", arm, 0.0)
    import control as ct

    loop = ct.series(plants[0][2], law)
    ms = margins(loop).sensitivity_peak
    assert sensitivity_peak(loop, np.logspace(-2, math.log10(math.pi / DT_S), 4000)[:-1]) \
        == pytest.approx(ms, rel=2e-3)


def test_a_candidate_beyond_the_bound_pays_and_one_inside_does_not():
    """ctff at kp 200 (ctff-tuned's gain) is unstable on the 7 Hz training joint; at kp 5,
    ki 10 its worst Ms is under 2; one at kp 20, ki 100 is stable with Ms between 2 and 10."""
    spec = TuningSpec("ctff", cases="robust", metric="RobustLoss", max_ms=2.0,
                      bounds={"kp": (0, 200), "ki": (0, 400)})
    obj = Objective(spec)
    x = np.array([[200.0, 5.0, 20.0], [400.0, 10.0, 100.0]])
    ms = obj.worst_ms(x)
    assert math.isinf(ms[0]) and ms[1] < 2.0 and 2.0 < ms[2] < 10.0
    base = TuningSpec("ctff", cases="robust", metric="RobustLoss",
                      bounds={"kp": (0, 200), "ki": (0, 400)})
    assert Objective(base).margin_plants is None
    obj.metrics = lambda x: np.zeros((np.shape(x)[1], 1))  # the tracking part set aside
    np.testing.assert_allclose(obj(x), [MS_UNSTABLE_LOSS, 0.0, MS_WEIGHT * (ms[2] - 2.0)])


@pytest.mark.parametrize("bad", [1.0, 0.5, math.inf])
def test_bad_margin_bounds_are_refused(bad):
    with pytest.raises(UserError, match="above 1"):
        TuningSpec("ctff", bounds={"kp": (0, 200)}, max_ms=bad)


def made_by(name: str) -> str:
    """The command a shipped form was made by (its gains file's or its checkpoint's)."""
    c = registry.choice(name)
    if c.gains is not None:
        return c.gains.data["command"]
    return json.loads(registry.default_artifact(name).read_text())["command"]


@pytest.mark.parametrize("name", MARGIN_FORMS)
def test_the_margin_forms_keep_their_bound(name):
    """A shipped form made with --max-ms 2 has Ms <= 2 on every training plant, recomputed
    here from the controller it builds (a gains file also records the values)."""
    assert "--max-ms 2" in made_by(name) and "--cases robust" in made_by(name)
    c = registry.choice(name)
    ctrl = registry.make_controller(c.controller, DT_S, MotorParams().supply_voltage_v, 1,
                                    c.options)
    plants = margin_plants(DT_S)
    ms = sensitivity_peaks(ctrl, c.controller, plants)
    assert max(ms) <= 2.0
    if c.gains is not None:
        margin = c.gains.data["training_cases"]["margin"]
        assert margin["max_ms"] == 2.0
        assert list(margin["ms_at_result"]) == [lab for lab, _, _ in plants]
        np.testing.assert_allclose(list(margin["ms_at_result"].values()), ms, rtol=1e-9)


def test_the_neural_options_are_checked():
    from armsim.training import ann, ann_adaptive

    for bad in ({"cases": "rigid"}, {"max_ms": 0.9},
                {"bounds": {**ann.BOUNDS, "kp": (50.0, 10.0, False)}},
                {"bounds": {"kp": (1.0, 10.0, False)}}):
        with pytest.raises(UserError):
            ann.AnnTrainConfig(**bad)
    for bad in ({"cases": "rigid"}, {"max_ms": 1.0}):
        with pytest.raises(UserError):
            ann_adaptive.AnnAdaptiveTrainConfig(**bad)


def test_the_neural_tuning_holds_its_law_to_the_margin():
    """ann's shipped scalars (kp 197) are unstable on the 7 Hz training joint, a kp of 5
    with ki 20 is not: the first pays MS_UNSTABLE_LOSS on top of its robust loss."""
    from armsim.training import ann
    from controllers.ann import DEFAULT_CHECKPOINT
    from controllers.ann.checkpoint import read_checkpoint

    meta, net, _ = read_checkpoint(DEFAULT_CHECKPOINT)
    cfg = ann.AnnTrainConfig(cases="robust", max_ms=2.0,
                          tuning=replace(ROBUST_CASES, n_cases=6))
    cases = robust_cases(dist=cfg.tuning)
    assert {lab["structure"] for lab in cases.labels} == {st.name for st in
                                                          TRAINING_STRUCTURES}
    factory = ann.TunedLaw(net, cfg.fixed, cases.config.control_dt_s,
                           cases.motors[0].supply_voltage_v)
    objective = PopulationObjective(ann.tuning_problem(cases, factory, ann.TUNED, robust=True))
    penalty, screen = ann.margin_screen(factory, "ann", ann.TUNED, cases.config.control_dt_s,
                                        cfg.max_ms)
    shipped = [meta["scalars"][k] for k in ann.TUNED]
    low = [5.0, 20.0, *shipped[2:]]
    values = np.array([shipped, low])
    ms = np.array([screen(dict(zip(ann.TUNED, row, strict=True))) for row in values])
    assert math.isinf(ms[0]) and ms[1] < 10.0
    cost = ann.mean_loss(objective, penalty)(values)
    loss = objective.last.mean(axis=1)
    np.testing.assert_allclose(cost - loss, margin_penalty(ms, 2.0))
    assert cost[0] - loss[0] == MS_UNSTABLE_LOSS
