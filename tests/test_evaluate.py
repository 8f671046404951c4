"""The batched evaluations give the numbers of single runs, faults and all."""

import json

import pytest

from armsim.config import ExperimentConfig
from armsim.experiments.experiment import payload_grid, run_experiment
from armsim.faults import SupplySag, TorqueImpulse
from armsim.params import SimConfig
from armsim.references import StepReference


@pytest.mark.parametrize("faults", [(SupplySag(0.0, 2.0, 0.0),),  # a dead supply, all run
                                    (TorqueImpulse(0.8, 0.1, 2.0),)])
def test_payload_grid_runs_the_faults_of_a_single_run(faults):
    base = ExperimentConfig(reference=StepReference(0.0, 0.5, 0.2),
                            sim=SimConfig(duration_s=2.0), faults=faults)
    rows = payload_grid(base, ["pid"], [0.0, 1.0])
    for row in rows:
        single = run_experiment(base.with_(arm={"payload_kg": row["payload_kg"]})).metrics
        for key in ("MSE", "PeakVoltage", "PeakCurrent", "ReferenceModelMSE"):
            assert row[key] == pytest.approx(single[key], rel=1e-6, abs=1e-12), key
    if faults[0].kind == "supply_sag":
        assert all(r["PeakVoltage"] == 0.0 for r in rows)  # no volts from a dead supply


def test_eval_load_with_a_fault_flag_reports_the_faulted_numbers(tmp_path, armsim_run):
    def grid(out, *flags):
        code, _, err = armsim_run("eval_load.py", "--controllers", "pid", "--payloads", "0.5",
                                  "--grid-duration", "2", "--change-duration", "3",
                                  "--pick-up", "1", "1", "--drop-at", "2", "--no-video",
                                  "--out", out, *flags)
        assert code == 0, err
        return json.loads((out / "payload_grid.json").read_text())[0]

    clean = grid(tmp_path / "clean")
    sagged = grid(tmp_path / "sag", "--supply-sag", "0:2:0")
    assert clean["PeakVoltage"] > 3 and sagged["PeakVoltage"] == 0.0
    assert sagged["MSE"] == pytest.approx(0.1875)  # held at 0 rad under a 0.5 rad step
    assert clean["MSE"] < 0.03
