"""Margins and limit cycles on the board: the scoreboard's Ms and delay-margin columns are
analyze's, its limit-cycle counts are the cases', and the results box passes over a controller
that limit-cycles on an unseen variant unless asked to rank by the metric alone."""

from __future__ import annotations

import json
import math

import pytest

from armsim.experiments import report
from armsim.experiments import scoreboard as sb
from armsim.experiments.margins import analyse
from armsim.params import ArmParams, MotorParams, SensorParams
from controllers import registry


@pytest.fixture(scope="module")
def small_board():
    suite = sb.Suite(seeds=(900,), payloads_kg=(0.5,), duration_s=4.0, hold=None,
                     variants=(sb.VARIANT_BY_NAME["nominal"],
                               sb.VARIANT_BY_NAME["flexible-joint"]))
    return sb.run_board(["pid2dof-ff-tuned", "rl"], suite, log=lambda _: None)


def test_margins_columns_are_analyze_s(small_board):
    rows = {r["controller"]: r for r in sb.headline_rows(small_board)}
    c = registry.choice("pid2dof-ff-tuned")
    m = analyse(registry.make_controller(c.controller, 1e-3, 24.0, 1, c.options), c.controller,
                ArmParams(), MotorParams(), SensorParams(), 1e-3).margins
    assert rows["pid2dof-ff-tuned"][sb.MS_COLUMN] == pytest.approx(m.sensitivity_peak)
    assert rows["pid2dof-ff-tuned"][sb.DELAY_MARGIN_COLUMN] == pytest.approx(
        1e3 * m.delay_margin_s)
    assert math.isnan(rows["rl"][sb.MS_COLUMN])  # no linear form: n/a
    text = sb.markdown(small_board)
    assert "| rl | n/a | n/a | n/a | n/a |" in text


def test_limit_cycle_counts_are_the_cases(small_board):
    for e in small_board.entries:
        counts = sb.limit_cycle_counts(e, small_board.suite)
        for v, (k, n) in counts.items():
            rows = [r for r in e.cases if r["variant"] == v]
            assert n == len(rows) and k == sum(r["LimitCycle"] > 0 for r in rows)
    # pid2dof-ff-tuned has no margin on the 15 Hz joint (tests/test_analyze.py): it rings
    ff = next(e for e in small_board.entries if e.label == "pid2dof-ff-tuned")
    assert sb.limit_cycle_counts(ff, small_board.suite)["flexible-joint"] == (1, 1)
    assert sb.limit_cycle_counts(ff, small_board.suite)["nominal"] == (0, 1)


def _fake_board(folder, mse: dict, rings: dict):
    """A scoreboard folder with the fields the results box reads."""
    variants = [{"name": "nominal"}, {"name": "flexible-joint", "unseen": True}]
    summary = {lab: {v["name"]: {"ReferenceModelMSE": {"mean": m}, "MSE": {"mean": 10 * m}}
                     for v in variants} for lab, m in mse.items()}
    cases = [{"controller": lab, "variant": v["name"], "payload_kg": 0.0,
              "ReferenceModelMSE": m,
              "LimitCycle": float(v["name"] == "flexible-joint" and lab in rings)}
             for lab, m in mse.items() for v in variants]
    folder.mkdir()
    (folder / "scoreboard.json").write_text(json.dumps({
        "summary": summary, "suite": {"variants": variants, "seeds": [900],
                                      "payloads_kg": [0.0]},
        "controllers": {lab: {"controller": lab} for lab in mse}}))
    (folder / "cases.json").write_text(json.dumps(cases))


def test_the_results_box_passes_over_a_ringing_controller(tmp_path, monkeypatch):
    _fake_board(tmp_path / "scoreboard", {"pid2dof-ff-tuned": 1e-9, "pid2dof-tuned": 4e-9,
                                          "pid": 1e-3, "pid-tuned": 2e-3},
                rings={"pid2dof-ff-tuned", "pid", "pid-tuned"})
    monkeypatch.setattr(report, "RESULTS", tmp_path)
    box = report.results_box()
    line = next(ln for ln in box.splitlines() if ln.startswith("| 2-DOF PID"))
    assert "`pid2dof-tuned`" in line and "| none |" in line
    pid = next(ln for ln in box.splitlines() if ln.startswith("| PID"))
    assert "`pid`" in pid and "flexible-joint 1/1" in pid  # all ring: the best of all, marked
    by_metric = report.results_box(rank_by_metric=True)
    line = next(ln for ln in by_metric.splitlines() if ln.startswith("| 2-DOF PID"))
    assert "`pid2dof-ff-tuned`" in line and "flexible-joint 1/1" in line
