"""The tuner: deterministic (same command, same file, byte for byte), training seeds only, a
real optimiser over a batched population, and gains files every script reads."""

import json

import numpy as np
import pytest

from armsim.errors import UserError
from armsim.experiments import cli
from armsim.training import tuning
from armsim.training.cases import TEST_SEEDS, TRAIN_SEEDS, suite_reference
from armsim.training.tuning import Objective, TuningSpec, tune_gains
from controllers import registry

# seed 113 steps at 1.14 s (the training seeds' first steps come at 1.1-3 s)
TINY = ["--seeds", "113", "--payloads", "0.5", "--duration", "2.5", "--maxiter", "2",
        "--popsize", "3", "--quiet"]


def _run(argv):
    return cli.run([str(a) for a in argv], "tune_pid.py")


def test_same_command_same_file_byte_for_byte(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a, b = tmp_path / "a" / "mine.json", tmp_path / "b" / "mine.json"
    assert _run(["--controller", "pid2dof", *TINY, "--out", str(a)]) == 0
    assert _run(["--controller", "pid2dof", *TINY, "--out", str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()
    data = json.loads(a.read_text())
    # the command recorded is the one that regenerates it (wherever --out points), with the
    # name it took from the file
    assert data["name"] == "mine"
    assert data["command"] == ("python scripts/tune_pid.py --controller pid2dof "
                               + " ".join(TINY[:-1]) + " --name mine")  # no --out, --quiet
    assert set(data["options"]) == {"kp", "ki", "kd"}
    assert data["training_cases"]["seeds"] == [113]
    assert data["optimiser"]["method"] == "scipy.optimize.differential_evolution"
    assert "created_utc" not in a.read_text() and "git_commit" not in a.read_text()


def test_the_optimiser_improves_and_reports_the_best_candidate():
    spec = TuningSpec("pid", seeds=(113,), payloads_kg=(0.5,), duration_s=2.5, maxiter=3,
                      popsize=4)
    res = tune_gains(spec, log=None)
    assert [h["generation"] for h in res.history] == [1, 2, 3]
    best = [h["best"] for h in res.history]
    assert all(b2 <= b1 for b1, b2 in zip(best, best[1:], strict=False))
    for k, (lo, hi) in spec.bounds.items():
        assert lo <= res.options[k] <= hi
    # the reported value is the objective of the reported gains
    x = np.array([[res.options[k]] for k in spec.tuned])
    again = Objective(spec)(np.repeat(x, spec.population, axis=1))  # same batch size
    assert again[0] == pytest.approx(res.value, rel=1e-9)


def test_a_population_runs_in_one_batched_plant():
    spec = TuningSpec("pid", seeds=(100, 101), payloads_kg=(0.0, 1.0), duration_s=1.0,
                      maxiter=1, popsize=2)
    obj = Objective(spec)
    x = np.array([[10.0, 25.0, 40.0], [5.0, 17.0, 30.0], [1.0, 11.0, 3.0]])
    m = obj.metrics(x)
    assert m.shape == (3, 4)
    assert obj.population.plant_of(3).n_arms == 12
    # candidate 1 is the study PID: its cost equals the study PID's own runs, case by case
    from armsim.metrics import tracking_metrics
    from armsim.params import ArmParams, SimConfig
    from armsim.plant import Plant
    from armsim.reference_model import ReferenceModel

    for j, (s, p) in enumerate((c["seed"], c["payload_kg"]) for c in obj.cases.labels):
        plant = Plant(ArmParams(payload_kg=p), config=SimConfig(duration_s=1.0))
        tr = plant.run(registry.make_controller("pid", 1e-3, 24.0), suite_reference(s))
        ym = ReferenceModel().simulate(tr.reference_rad, 1e-3, y0=0.0)
        want = tracking_metrics(tr.time_s, tr.reference_rad, tr.angle_rad, y_model=ym)
        assert m[1, j] == pytest.approx(want["ReferenceModelMSE"], rel=1e-6)


def test_tuning_never_sees_a_test_seed(monkeypatch):
    with pytest.raises(UserError, match="test seeds"):
        TuningSpec(seeds=(100, TEST_SEEDS[0]))
    with pytest.raises(UserError, match="not training seeds"):
        TuningSpec(seeds=(5,))
    # and the references actually run are training seeds only
    seen = []
    real = tuning.suite_reference

    def spy(seed):
        seen.append(seed)
        return real(seed)

    monkeypatch.setattr(tuning, "suite_reference", spy)
    tune_gains(TuningSpec(seeds=(102, 103), payloads_kg=(0.5,), duration_s=2.0, maxiter=1,
                    popsize=2), log=None)
    assert seen and set(seen) <= set(TRAIN_SEEDS) and not set(seen) & set(TEST_SEEDS)


def test_spec_checks():
    with pytest.raises(UserError, match="unknown metric"):
        TuningSpec(metric="Happiness")
    with pytest.raises(UserError, match="has no option 'kff_vel'"):
        TuningSpec("pid", bounds={"kff_vel": (0, 1)})
    with pytest.raises(UserError, match="not vectorised"):
        TuningSpec("voltage", bounds={"volts": (0, 1)})
    with pytest.raises(UserError, match="nothing to tune"):
        TuningSpec(bounds={"kp": (3, 3)})
    s = TuningSpec("pid2dof", bounds={"kp": (0, 100), "ki": (0, 100), "kd": (0, 0)})
    assert s.tuned == ["kp", "ki"] and s.fixed_bounds == {"kd": 0.0}


def test_maximised_metric_is_negated():
    spec = TuningSpec("pid", metric="SettledFraction", seeds=(113,), payloads_kg=(0.5,),
                      duration_s=2.5, maxiter=1, popsize=2)
    obj = Objective(spec)
    cost = obj(np.array([[25.0, 100.0], [17.0, 200.0], [11.0, 0.0]]))
    assert np.all(np.isfinite(obj.last))
    np.testing.assert_array_equal(cost, -obj.last[:, 0])


def test_gains_file_read_by_every_script(tmp_path, capsys):
    f = tmp_path / "g.json"
    assert _run(["--controller", "pid", *TINY, "--name", "mine", "--out", str(f)]) == 0
    g = registry.read_gains(f)
    assert (g.name, g.controller) == ("mine", "pid")
    out = tmp_path / "run"
    assert cli.run(["--gains", str(f), "--duration", "1", "--no-video", "--out", str(out)],
                   "run_arm.py") == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["config"]["options"] == g.options
    assert "HoldOffset" in json.loads((out / "metrics.json").read_text())


def test_shipped_gains_files_are_valid_and_say_how_they_were_made():
    shipped = registry.shipped_gains()
    assert {"pid-tuned", "pid2dof-tuned"} <= set(shipped)
    budgets = set()
    for name in ("pid-tuned", "pid2dof-tuned"):
        g = registry.read_gains(shipped[name])
        d = g.data
        assert g.name == name and d["metric"] == "ReferenceModelMSE"
        assert d["command"].startswith("python scripts/tune_pid.py")
        assert set(d["training_cases"]["seeds"]) <= set(TRAIN_SEEDS)
        budgets.add((json.dumps(d["bounds"]), d["optimiser"]["maxiter"],
                     d["optimiser"]["popsize"], d["optimiser"]["seed"],
                     json.dumps(d["training_cases"])))
    assert len(budgets) == 1  # the same budget, bounds and cases for both: a fair comparison


def test_the_plants_per_generation_set_the_numbers_not_the_workers():
    """--shards fixes the layout (groups of candidates, one plant each); where the groups run
    (this process, two worker processes) leaves every bit."""
    from armsim.executors import LocalExecutor

    spec = TuningSpec("pid", seeds=(113,), payloads_kg=(0.5,), duration_s=1.5, maxiter=1,
                      popsize=2)
    x = np.array([[10.0, 25.0, 40.0, 60.0], [5.0, 17.0, 30.0, 2.0], [1.0, 11.0, 3.0, 0.5]])
    here = Objective(spec, shards=2)(x)
    pool = LocalExecutor(2)
    there = Objective(spec, shards=2, executor=pool)(x)
    np.testing.assert_array_equal(here, there)
    assert np.all(np.isfinite(here))


def test_where_it_ran_is_no_part_of_the_recorded_command():
    from armsim.experiments.cli import EXECUTOR_FLAGS, OUTPUT_FLAGS, command_line

    line = command_line("tune_pid.py", ["--maxiter", "2", "--executor", "ray", "--address",
                                        "auto", "--jobs=4", "--shards", "2", "--out", "x.json"],
                        OUTPUT_FLAGS + EXECUTOR_FLAGS)
    assert line == "python scripts/tune_pid.py --maxiter 2 --shards 2"
