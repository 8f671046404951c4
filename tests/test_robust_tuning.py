"""The robust forms' tuning cases (issue 32): randomised plants on the training structures,
a loss that a ringing loop pays for, and shipped gains files that say how they were made."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from armsim.errors import UserError
from armsim.evaluate import evaluate, model_outputs, reference_model_of
from armsim.training.cases import (
    LIMIT_CYCLE_WEIGHT,
    ROBUST_CASES,
    TRAINING_STRUCTURES,
    UNSTABLE_LOSS,
    robust_cases,
    robust_loss,
    tracking_loss,
)
from armsim.training.tuning import ROBUST_METRIC, TuningSpec
from controllers import registry

ROBUST_FORMS = ("pid2dof-ff-structural", "ctff-structural", "ctff-adaptive-structural")


def test_every_case_carries_its_structure():
    cases = robust_cases()
    assert cases.n == ROBUST_CASES.n_cases
    for j, (arm, sensor, label) in enumerate(zip(cases.arms, cases.sensors, cases.labels,
                                                 strict=True)):
        st = TRAINING_STRUCTURES[j % len(TRAINING_STRUCTURES)]
        assert label["structure"] == st.name
        assert arm.flexible == (st.flex_hz is not None)
        assert arm.backlash_rad == st.backlash_rad and sensor.delay_s == st.delay_s
        if st.flex_hz is not None:  # the scoreboard's convention: k against 0.5 kg
            assert arm.locked_motor_frequency_hz(0.5) == pytest.approx(st.flex_hz)
    assert {label["structure"] for label in cases.labels} == {st.name
                                                              for st in TRAINING_STRUCTURES}


def test_the_robust_cases_take_their_own_metric():
    with pytest.raises(UserError, match="RobustLoss"):
        TuningSpec("pid2dof", cases="robust", metric="TrackingLoss")
    spec = TuningSpec("pid2dof", cases="robust", metric=ROBUST_METRIC)
    assert spec.n_cases == ROBUST_CASES.n_cases


def test_a_loop_that_rings_on_the_training_joint_pays_for_it():
    """A PI at kp ~ 200 (pid2dof-ff-tuned's) limit-cycles on the 7 Hz training joint; one at
    kp 20 does not: the first pays the limit-cycle penalty there, the second nowhere."""
    cases = robust_cases()
    n = cases.n
    tiled = cases.tiled(2)
    ctrl = registry.make_controller("pid2dof", tiled.config.control_dt_s,
                                    tiled.motors[0].supply_voltage_v, tiled.n, {"kd": 0.0},
                                    per_arm={"kp": np.repeat([197.0, 20.0], n),
                                             "ki": np.repeat([400.0, 40.0], n)})
    y_model = model_outputs(tiled, reference_model_of(ctrl))
    traj = evaluate(ctrl, tiled, tiled.plant(islands=True), y_model=y_model,
                    metrics=False).trajectory
    parts = robust_loss(tiled, traj, y_model)
    ring = parts["RingingFraction"].reshape(2, n)
    flex7 = np.array([lab["structure"] == "flexible-joint-7Hz" for lab in cases.labels])
    assert ring[0, flex7].max() >= 0.5  # the high gain rings there
    assert ring[1].max() == 0.0  # the low gain nowhere
    track = tracking_loss(tiled, traj, y_model)["loss"]
    finite = np.isfinite(track)
    np.testing.assert_allclose((parts["loss"] - track)[finite],
                               LIMIT_CYCLE_WEIGHT * parts["RingingFraction"][finite])
    loss = parts["loss"].reshape(2, n)
    assert loss[0, flex7].mean() > loss[1, flex7].mean()


def test_a_run_that_diverges_costs_the_unstable_loss():
    cases = robust_cases().subset(slice(0, 2))
    steps = cases.config.n_steps
    cols = {"angle_rad": np.full((steps, 2), 1e-3), "voltage_v": np.zeros((steps, 2)),
            "current_a": np.zeros((steps, 2))}
    cols["angle_rad"][steps // 2:, 1] = np.nan
    loss = robust_loss(cases, SimpleNamespace(columns=cols), np.zeros((steps, 2)))["loss"]
    assert np.isfinite(loss[0]) and loss[0] < UNSTABLE_LOSS
    assert loss[1] == UNSTABLE_LOSS


@pytest.mark.parametrize("name", ROBUST_FORMS)
def test_the_robust_forms_were_tuned_on_the_robust_cases(name):
    d = registry.read_gains(registry.shipped_gains()[name]).data
    assert d["metric"] == ROBUST_METRIC
    assert d["training_cases"]["kind"] == "robust"
    assert d["training_cases"]["distribution"] == ROBUST_CASES.to_dict()
    assert [s["name"] for s in d["training_cases"]["structures"]] == \
        [st.name for st in TRAINING_STRUCTURES]
    assert d["command"].startswith("python scripts/tune_pid.py") and "--cases robust" in \
        d["command"] and f"--name {name}" in d["command"]
    assert json.dumps(d)  # plain JSON
