"""The scoreboard on a tiny suite: every controller and variant in every output, --seeds
replaces the test seeds, the summaries are those of the per-case rows, and the suite's
batched cases are the single runs they stand for."""

import csv
import json
import math

import numpy as np
import pytest

from armsim.experiments import cli
from armsim.experiments import scoreboard as sb
from armsim.training import cases as seeds

pytestmark = pytest.mark.xdist_group("scoreboard")

TINY = ["--payloads", "0", "0.8", "--duration", "3"]


def _board(tmp_path, *extra):
    out = tmp_path / "board"
    assert cli.run([*TINY, *extra, "--out", str(out)], "scoreboard.py") == 0
    return out


@pytest.fixture(scope="module")
def board(tmp_path_factory):
    """The default controllers on one seed, two payloads, every variant, 3 s."""
    return _board(tmp_path_factory.mktemp("sb"), "--seeds", "900")


def test_every_controller_and_variant_in_every_output(board):
    labels = list(sb.DEFAULT_CONTROLLERS)
    variants = [v.name for v in sb.VARIANTS]
    for name in ("scoreboard.md", "scoreboard.csv", "scoreboard.json", "cases.csv",
                 "cases.json", "scoreboard.png", "step_detail.png", "manifest.json"):
        assert (board / name).stat().st_size > 0, name
    data = json.loads((board / "scoreboard.json").read_text())
    assert list(data["controllers"]) == labels
    assert [r["controller"] for r in data["headline"]] == labels
    for lab in labels:
        assert list(data["summary"][lab]) == [*variants, "all variants", "all unseen"]
        for v in variants:
            assert set(data["summary"][lab][v]) == set(sb.METRICS)
        assert [h["event"] for h in data["hold"][lab]] == ["pick-up", "drop"]
    rows = list(csv.DictReader((board / "scoreboard.csv").open()))
    assert len(rows) == len(labels) * (len(variants) + 2) * len(sb.METRICS)
    cases = json.loads((board / "cases.json").read_text())
    own = {v.name: len(v.payloads_kg) for v in sb.VARIANTS if v.payloads_kg is not None}
    assert len(cases) == len(labels) * sum(own.get(v, 2) for v in variants)
    md = (board / "scoreboard.md").read_text()
    for lab in labels:
        assert f"| {lab} |" in md
    for v in variants:
        assert v in md
    for m in sb.METRICS:
        assert f"### {m} (" in md and f"### unseen dynamics: {m} (" in md
    assert "## Claims" in md and "| claim | metric | cases | baseline | values | holds |" in md
    assert data["suite"]["seeds"] == [900]
    # the tuned controllers come from the shipped gains files
    assert data["controllers"]["pid2dof-tuned"]["controller"] == "pid2dof"


def test_summary_is_mean_and_worst_of_the_cases(board):
    data = json.loads((board / "scoreboard.json").read_text())
    cases = json.loads((board / "cases.json").read_text())
    for lab in ("pid", "ann-mrc", "ann"):
        for v in ("nominal", "noise-5e-3"):
            sel = [c for c in cases if c["controller"] == lab and c["variant"] == v]
            for m in ("ReferenceModelMSE", "SettledFraction", "PeakCurrent"):
                vals = [c[m] for c in sel if c[m] is not None]
                s = data["summary"][lab][v][m]
                assert s["mean"] == pytest.approx(np.mean(vals), rel=1e-12)
                worst = min(vals) if m in sb.HIGHER_IS_BETTER else max(vals)
                assert s["worst"] == pytest.approx(worst, rel=1e-12)
                assert s["cases"] == 2


def test_seeds_replace_the_test_seeds(tmp_path):
    out = _board(tmp_path, "--seeds", "7", "8", "--controllers", "pid", "--variants", "nominal",
                 "--no-hold", "--no-figures")
    data = json.loads((out / "scoreboard.json").read_text())
    assert data["suite"]["seeds"] == [7, 8]
    cases = json.loads((out / "cases.json").read_text())
    assert sorted({c["seed"] for c in cases}) == [7, 8]
    assert "--seeds 7 8" in (out / "scoreboard.md").read_text()


def test_batched_cases_equal_single_runs():
    """A case of the batched suite is the single run of its reference, payload and variant."""
    from dataclasses import replace

    from armsim.config import ExperimentConfig
    from armsim.experiments.experiment import run_experiment
    from armsim.params import SimConfig
    from controllers.registry import choice

    suite = sb.Suite(seeds=(901,), payloads_kg=(0.25, 1.5), duration_s=3.0, hold=None,
                     variants=(sb.VARIANT_BY_NAME["noise-5e-3"],
                               sb.VARIANT_BY_NAME["friction-x2+resistance+30%"]))
    board = sb.run_board(["pid-tuned"], suite, log=lambda s: None)
    for row, case in zip(board.entries[0].cases, suite.cases, strict=True):
        base = ExperimentConfig()
        arm, motor, sensor = case.variant.params(replace(base.arm, payload_kg=case.payload_kg),
                                                 base.motor, base.sensor)
        g = choice("pid-tuned")
        cfg = ExperimentConfig(controller=g.controller, options=g.options, arm=arm,
                               motor=motor, sensor=sensor,
                               sim=SimConfig(duration_s=3.0, seed=case.seed),
                               reference=sb.suite_reference(case.seed))
        single = run_experiment(cfg).metrics
        for m in ("ReferenceModelMSE", "HoldOffset", "VoltageTotalVariation", "RMSCurrent"):
            assert row[m] == pytest.approx(single[m], rel=1e-5, abs=1e-12), (case, m)


def test_no_seed_any_training_or_tuning_uses_is_a_test_seed():
    """Gathered from the code that draws references: the tuner's default cases, the neural
    controller's selection gate, the randomised cases (seeds drawn >= 2^32), the study ANN's
    identification and training sequences (generators seeded by the run's seed, not reference
    seeds), the sweep's and eval commands' references."""
    from armsim.experiments.experiment import random_reference
    from armsim.experiments.sweep import SweepConfig
    from armsim.randomization import SEED_LOW, draw
    from armsim.training.ann import AnnTrainConfig
    from armsim.training.tuning import TuningSpec

    test = set(seeds.TEST_SEEDS)
    assert not set(TuningSpec().seeds) & test
    assert set(TuningSpec().seeds) <= set(seeds.TRAIN_SEEDS)
    assert not set(AnnTrainConfig().gate_seeds) & test
    cases = draw(seeds.TUNING_CASES)
    assert min(cases.column("reference_seed")) >= SEED_LOW and min(cases.seeds) >= SEED_LOW
    assert not ({random_reference().seed, *SweepConfig().eval_reference_seeds} & test)
    with pytest.raises(Exception, match="test seeds"):
        TuningSpec(seeds=(seeds.TEST_SEEDS[0],))
    with pytest.raises(Exception, match="test seeds"):
        seeds.refuse_test_seeds([900, 5])


def test_training_seeds_are_flagged(tmp_path, capsys):
    out = _board(tmp_path, "--seeds", str(seeds.TRAIN_SEEDS[0]), "--controllers", "pid",
                 "--variants", "nominal", "--no-hold", "--no-figures")
    assert "training seeds" in capsys.readouterr().err
    assert "Warning" in (out / "scoreboard.md").read_text()


def test_worst_is_the_largest_except_where_higher_is_better():
    v = np.array([0.2, math.nan, 0.9, 0.5])
    assert sb.worst_of("ReferenceModelMSE", v) == 0.9
    assert sb.worst_of("SettledFraction", v) == 0.2
    assert math.isnan(sb.worst_of("HoldOffset", np.array([math.nan])))


def test_the_docs_document_every_metric():
    from pathlib import Path

    docs = (Path(__file__).resolve().parent.parent / "docs" / "scoreboard.md").read_text()
    assert sb.metrics_markdown() in docs


def test_claims_are_a_table_of_metric_cases_baseline_and_verdict(board):
    from armsim.experiments.claims import SavedBoard, bars, claims_markdown, study_claims

    b = SavedBoard(board)
    trend = {"plant_model_mse": True, "plant_model_mse_beyond_spread": False,
             "mujoco_reference_model_mse": False}
    claims = study_claims(b, trend)
    assert [c["claim"].split()[:4] for c in claims][0] == ["the", "ANN", "performs",
                                                          "comparably"]
    assert len(claims) == 3 and claims[2]["holds"] == "no"  # the trend is not beyond spread
    for c in claims + bars(b):
        assert set(c) == {"claim", "metric", "cases", "baseline", "values", "holds"}
        assert c["holds"] in ("yes", "no") and c["metric"] and c["cases"]
    assert "tuned on ReferenceModelMSE over training seeds" in claims[0]["baseline"]
    table = claims_markdown(claims)
    assert table.count("\n") == len(claims) + 1


def test_a_claim_verdict_follows_the_numbers(board, tmp_path):
    """Doctor the board: make ann-mrc 100x better than every PID and the first claim holds."""
    import shutil

    from armsim.experiments.claims import SavedBoard, study_claims

    copy = tmp_path / "copy"
    shutil.copytree(board, copy)
    data = json.loads((copy / "scoreboard.json").read_text())
    assert study_claims(SavedBoard(copy))[0]["holds"] == "no"
    best = min(data["summary"][k]["nominal"]["ReferenceModelMSE"]["mean"]
               for k in ("pid", "pid-tuned", "pid2dof-tuned"))
    data["summary"]["ann-mrc"]["nominal"]["ReferenceModelMSE"]["mean"] = best / 100
    (copy / "scoreboard.json").write_text(json.dumps(data))
    assert study_claims(SavedBoard(copy))[0]["holds"] == "yes"


def test_the_neural_controller_bars_are_judged_one_by_one(board):
    from armsim.experiments.claims import SavedBoard, bars

    rows = bars(SavedBoard(board))
    assert [r["metric"].split()[0] for r in rows] == [
        "ReferenceModelMSE,", "HoldOffsetMax", "WrongWayKick", "LimitCycle,", "LimitCycle,",
        "PeakCurrent", "recovery"]
    assert "heavy" in rows[2]["cases"]  # the kicks up to 2 kg


def test_the_aggregates_hold_the_seen_and_the_unseen_cases(board):
    """"all variants": the seen variants at the suite's payloads (heavy left out); "all
    unseen": every unseen case."""
    data = json.loads((board / "scoreboard.json").read_text())
    cases = json.loads((board / "cases.json").read_text())
    unseen = {v.name for v in sb.VARIANTS if v.unseen}
    pid = [c for c in cases if c["controller"] == "pid"]
    seen = [c for c in pid if c["variant"] != "heavy" and c["variant"] not in unseen]
    assert {c["payload_kg"] for c in cases if c["variant"] == "heavy"} == {1.75, 2.0}
    summary = data["summary"]["pid"]
    assert summary["all variants"]["ReferenceModelMSE"]["cases"] == len(seen)
    assert summary["all unseen"]["ReferenceModelMSE"]["cases"] == len(
        [c for c in pid if c["variant"] in unseen]) > 0


def test_a_plug_in_controller_runs_on_the_board(tmp_path):
    """A user's controller file, not vectorised (one copy per arm), sits beside ours."""
    plug = tmp_path / "mine.py"
    plug.write_text(
        "from controllers.base import Controller\n"
        "class P(Controller):\n"
        "    name = 'p-only'\n"
        "    def __init__(self, dt_s, voltage_limit_v, kp: float = 40.0):\n"
        "        super().__init__(dt_s, voltage_limit_v)\n"
        "        self.kp = kp\n"
        "    def reset(self):\n"
        "        pass\n"
        "    def compute(self, t_s, reference_rad, measured_rad):\n"
        "        u = self.kp * (reference_rad - measured_rad)\n"
        "        return max(-self.voltage_limit_v, min(self.voltage_limit_v, u))\n")
    out = _board(tmp_path, "--seeds", "7", "--controllers", "pid", f"{plug}:P", "--variants",
                 "nominal", "--no-figures", "--payloads", "0.5")
    data = json.loads((out / "scoreboard.json").read_text())
    assert list(data["controllers"]) == ["pid", "p-only"]  # labelled by its class's name
    assert data["controllers"]["p-only"]["choice"] == f"{plug}:P"
    assert data["summary"]["p-only"]["nominal"]["ReferenceModelMSE"]["mean"] > 0


@pytest.mark.slow
def test_worker_processes_give_the_serial_csv_bytes(tmp_path):
    """One point per controller on two local worker processes: the rows of the serial run,
    byte for byte (a two-node Ray cluster: tests/test_ray_cluster.py)."""
    small = ["--controllers", "pid", "pid2dof-tuned", "ctff", "--seeds", "901", "--variants",
             "nominal", "friction-x2", "--no-hold", "--no-figures"]
    serial = _board(tmp_path / "serial", *small)
    pooled = _board(tmp_path / "pooled", *small, "--jobs", "2")
    for name in ("scoreboard.csv", "cases.csv"):
        assert (serial / name).read_bytes() == (pooled / name).read_bytes(), name
    assert "--jobs" not in (pooled / "scoreboard.md").read_text()


def test_threads_give_the_rows_of_one_at_a_time():
    """Controllers two at a time in threads (the default on two cores; a law sampled from
    Python among them, the hold case beside them): every row, hold, margin and trace of one
    at a time, bit for bit."""
    v = sb.VARIANT_BY_NAME
    suite = sb.Suite(seeds=(901,), payloads_kg=(0.0, 1.5), duration_s=2.0,
                     variants=(v["nominal"], v["delay-2ms"]))
    choices = ["pid", "ctff-adaptive-tuned", "neural-fly"]
    one, two = (sb.run_board(choices, suite, log=lambda s: None, threads=k) for k in (1, 2))
    for a, b in zip(one.entries, two.entries, strict=True):
        assert a.label == b.label
        assert json.dumps([a.cases, a.hold, a.margins]) == json.dumps([b.cases, b.hold, b.margins])
        for key in a.traces:
            for col, x in a.traces[key].items():
                assert np.array_equal(x, b.traces[key][col]), (a.label, key, col)
