"""What a reader of the results meets: the best of each variant and its margin, both means of
the unseen dynamics where they rank differently (with the reason), the raw-step tracking
beside ReferenceModelMSE, which controllers export to C; on a summary made up here and on a
small board."""

import math

import pytest

from armsim.experiments import cli
from armsim.experiments.summaries import exports_to_c, raw_tracking, two_means, variant_winners


def _cell(mean, n=4):
    return {"mean": mean, "worst": mean * 2, "defined": n, "cases": n}


def _summary(table):
    """label -> variant -> ReferenceModelMSE mean (every other metric made from it); the
    ``all unseen`` row the mean over the cases of the variants named ``u*``."""
    out = {}
    for lab, by_v in table.items():
        out[lab] = {v: {"ReferenceModelMSE": _cell(m), "MSE": _cell(10 * m + 1e-2),
                        "SettlingTime": _cell(1.0), "SettledFraction": _cell(0.5)}
                    for v, m in by_v.items()}
        unseen = [m for v, m in by_v.items() if v.startswith("u")]
        out[lab]["all unseen"] = {"ReferenceModelMSE": _cell(sum(unseen) / len(unseen))}
    return out


# "a" is far better on u1 and a little worse on u2, where every error is large
FLIP = _summary({"a": {"u1": 1e-8, "u2": 1e-4}, "b": {"u1": 1e-6, "u2": 5e-5},
                 "c": {"u1": 1e-3, "u2": 1e-3}})


def test_each_variant_names_its_best_and_the_margin_over_the_runner_up():
    rows = {r["variant"]: r for r in variant_winners(FLIP, ["u1", "u2"])}
    assert (rows["u1"]["best"], rows["u1"]["runner-up"]) == ("a", "b")
    assert rows["u1"]["x runner-up / best"] == pytest.approx(100)
    assert (rows["u2"]["best"], rows["u2"]["runner-up"]) == ("b", "a")
    assert rows["u2"]["x runner-up / best"] == pytest.approx(2)


def test_two_means_that_disagree_are_shown_with_the_reason():
    rows, reason = two_means(FLIP, ["u1", "u2"])
    ranks = {r["controller"]: (r["rank over variants"], r["rank over cases"]) for r in rows}
    assert ranks == {"a": (1, 2), "b": (2, 1), "c": (3, 3)}
    assert rows[0]["geometric mean over variants (rad^2)"] == pytest.approx(1e-6)
    assert "`a` ranks above `b` over variants and below it over cases" in reason
    assert "u2 makes 100 % of `a`'s mean over cases" in reason and "x2 `b`'s" in reason


def test_two_means_that_agree_are_not_shown():
    same = _summary({"a": {"u1": 1e-8, "u2": 1e-5}, "b": {"u1": 1e-6, "u2": 5e-5}})
    assert two_means(same, ["u1", "u2"]) is None


def test_raw_tracking_sits_beside_reference_model_mse():
    rows = {r["controller"]: r for r in raw_tracking(FLIP, variant="u1")}
    assert rows["a"]["ReferenceModelMSE (rad^2)"] == 1e-8
    assert rows["a"]["MSE to the raw steps (rad^2)"] == pytest.approx(1e-2 + 1e-7)
    assert rows["a"]["x best (MSE to the steps)"] == pytest.approx(1.0)
    assert rows["c"]["x best (MSE to the steps)"] > 1.0
    assert not math.isnan(rows["c"]["SettlingTime (s)"])


def test_which_controllers_export():
    assert exports_to_c("pid2dof") and exports_to_c("ann")
    assert exports_to_c("ctff-adaptive") and exports_to_c("ann-adaptive") and exports_to_c("ctff")
    assert exports_to_c("c:ctff-adaptive") and exports_to_c("c:ann-adaptive")
    assert not exports_to_c("rl") and not exports_to_c("voltage") and not exports_to_c("c:rl")


def test_the_scoreboard_markdown_holds_the_reader_sections(tmp_path):
    out = tmp_path / "board"
    assert cli.run(["--controllers", "pid", "pid2dof-tuned", "--seeds", "900", "--payloads",
                    "0.5", "--duration", "3", "--no-figures", "--out", str(out)],
                   "scoreboard.py") == 0
    md = (out / "scoreboard.md").read_text()
    section = md.split("## Per variant: the best and its margin", 1)[1].split("\n## ", 1)[0]
    assert "| nominal | pid2dof-tuned |" in section
    assert "## Tracking the raw steps (nominal)" in md and "MSE to the raw steps" in md
    controllers = md.split("## Controllers", 1)[1].split("\n## ", 1)[0]
    assert "exports to C" in controllers and "| yes |" in controllers
