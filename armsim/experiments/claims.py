"""Claims judged from a scoreboard, as a table: claim | metric | cases | baseline (and how it was
tuned) | values | holds?

Every row is computed from the folder's ``scoreboard.json`` and ``cases.json``, never written
by hand. Two numbers within :data:`TIE` (a factor 1.25) are a tie. The study's claims are
judged for its ANN (``ann-mrc``), on the seen variants and on the unseen-dynamics suite; the
families (:data:`FAMILIES`) are compared by their best member; the neural controller ``ann``'s
bars are judged against the strongest tuned baseline of each cell (2-DOF PIDs and
model-based controllers).

A family's score on a set of variants is the geometric mean over the variants of each
variant's mean ReferenceModelMSE (over seeds and payloads), so that every variant weighs
alike whatever its scale.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from armsim.errors import UserError, cut
from armsim.io import read_json
from armsim.results import markdown_table

TIE = 1.25
MAX_CASES_BYTES = 200_000_000  # every case of every controller (about 0.5 MB per controller)
CHANGED_DYNAMICS = ("friction-x2", "resistance+30%", "friction-x2+resistance+30%")
TWO_DOF = ("pid2dof-tuned", "pid2dof-ff-tuned", "pid2dof-ff-robust", "pid2dof-ff-structural")
MODEL_BASED = ("ctff-tuned", "ctff-structural", "ctff-adaptive-tuned", "ctff-adaptive-robust",
               "ctff-adaptive-structural", "ctff-adaptive-ringsafe", "ctff", "ctff-adaptive")
STUDY_BASELINES = ("pid", "pid-tuned", "pid2dof-tuned")
FAMILIES = {"PID": ("pid", "pid-tuned", "pid-structural"), "2-DOF PID": TWO_DOF,
            "model-based": MODEL_BASED, "neural": ("ann", "ann-adaptive", "ann-structural",
                                                       "ann-adaptive-structural", "neural-fly",
                                                       "ann-mrc"),
            "reinforcement learning": ("rl", "rl-structural")}
# the adaptive model-based controller, tuned on the training seeds and on the randomised cases:
# per variant the better of the two is the baseline
ADAPTIVE_BASELINES = ("ctff-adaptive-tuned", "ctff-adaptive-robust")
BARS = {"HoldOffsetMax": 1e-3, "WrongWayKick": 2e-3, "PeakCurrent": 3.0, "recovery_s": 1.5}


def fmt(x, digits: int = 3) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else \
        f"{x:.{digits}g}"


class SavedBoard:
    """A scoreboard folder, read back."""

    def __init__(self, folder: Path | str) -> None:
        folder = Path(folder)
        self.data = read_json(folder / "scoreboard.json", what="scoreboard file")
        self.cases = read_json(folder / "cases.json", what="scoreboard cases file",
                               max_bytes=MAX_CASES_BYTES)
        if not (isinstance(self.data, dict) and isinstance(self.data.get("summary"), dict)
                and "suite" in self.data and isinstance(self.cases, list)):
            raise UserError(f"{cut(folder)}: not a scoreboard folder (scoreboard.json needs "
                            f"\"summary\" and \"suite\", cases.json a list)")
        self.summary, self.suite = self.data["summary"], self.data["suite"]

    def has(self, *labels: str) -> bool:
        return all(lab in self.summary for lab in labels)

    def stat(self, label: str, metric: str, variant: str = "nominal", which: str = "mean"):
        v = self.summary[label][variant][metric][which]
        return math.nan if v is None else v

    def values(self, label: str, metric: str, variants=("nominal",), payloads=None) -> list:
        return [c[metric] for c in self.cases if c["controller"] == label
                and c["variant"] in variants and c.get(metric) is not None
                and (payloads is None or c["payload_kg"] in payloads)]

    def mean(self, label: str, metric: str, variants=("nominal",), payloads=None) -> float:
        v = self.values(label, metric, variants, payloads)
        return float(np.mean(v)) if v else math.nan

    def score(self, label: str, variants) -> float:
        """Geometric mean over ``variants`` of the mean ReferenceModelMSE (module docstring)."""
        means = [self.stat(label, "ReferenceModelMSE", v) for v in variants]
        means = [m for m in means if math.isfinite(m) and m > 0]
        return float(np.exp(np.mean(np.log(means)))) if len(means) == len(variants) else \
            math.nan

    def best_of(self, family: str, variants) -> tuple[str | None, float]:
        """The family's member on the board with the lowest :meth:`score`."""
        members = [lab for lab in FAMILIES[family] if self.has(lab)]
        scored = [(self.score(lab, variants), lab) for lab in members]
        scored = [(v, lab) for v, lab in scored if math.isfinite(v)]
        return (min(scored)[1], min(scored)[0]) if scored else (None, math.nan)

    def tuning(self, label: str) -> str:
        """How a controller's options were found (its gains file's command), or 'untuned'."""
        c = self.data["controllers"][label]
        if c["choice"] == c["controller"]:
            return "its defaults" if not c["options"] else "options given"
        from controllers import registry

        choice = c["choice"]  # a plant's gains file: relative to the repository
        if choice.endswith(".json") and (registry.ROOT / choice).is_file():
            choice = str(registry.ROOT / choice)
        try:
            g = registry.choice(choice).gains
        except Exception:  # noqa: BLE001 - a gains file gone since the run
            return f"gains file {c['choice']}"
        tc = g.data.get("training_cases", {})
        where = "the randomised training cases" if tc.get("kind") == "randomized" else \
            f"training seeds {', '.join(map(str, tc.get('seeds', [])))}"
        return f"tuned on {g.data.get('metric')} over {where} (`{g.data.get('command')}`)"

    def main_variants(self) -> list[str]:
        """The seen variants at the suite's payloads."""
        return [v["name"] for v in self.suite["variants"]
                if v.get("payloads_kg") is None and not v.get("unseen")]

    def unseen_variants(self) -> list[str]:
        return [v["name"] for v in self.suite["variants"] if v.get("unseen")]

    def cases_text(self, variants=("nominal",)) -> str:
        s, p = self.suite["seeds"], self.suite["payloads_kg"]
        return (f"{'/'.join(variants)}; seeds {', '.join(map(str, s))} x {min(p):g}-{max(p):g} "
                f"kg")


def _row(claim: str, metric: str, cases: str, baseline: str, values: str, holds) -> dict:
    verdict = "n/a" if holds is None else ("yes" if holds else "no")
    return {"claim": claim, "metric": metric, "cases": cases, "baseline": baseline,
            "values": values, "holds": verdict}


def study_claims(b: SavedBoard, sweep_trend: dict | None = None) -> list[dict]:
    """The study's three claims for its ANN (``ann-mrc``)."""
    out, ann = [], "ann-mrc"
    base = [lab for lab in STUDY_BASELINES if b.has(lab)]
    if b.has(ann) and base:
        a = b.stat(ann, "ReferenceModelMSE")
        vals = {lab: b.stat(lab, "ReferenceModelMSE") for lab in base}
        out.append(_row("the ANN performs comparably to (can replace) the PID",
                        "ReferenceModelMSE (rad^2), mean; comparable = within x1.25",
                        b.cases_text(), "; ".join(f"{lab}: {b.tuning(lab)}" for lab in base),
                        f"ann-mrc {fmt(a)}; " + "; ".join(f"{k} {fmt(v)}"
                                                          for k, v in vals.items()),
                        all(a <= TIE * v for v in vals.values())))
        changed = [v for v in CHANGED_DYNAMICS if v in b.summary[ann]]
        if changed:
            score = {lab: b.mean(lab, "ReferenceModelMSE", changed) for lab in (ann, *base)}
            out.append(_row("the ANN copes better with changed dynamics than the PID",
                            "ReferenceModelMSE (rad^2), mean", b.cases_text(changed),
                            ", ".join(base),
                            "; ".join(f"{k} {fmt(v)}" for k, v in score.items()),
                            all(score[ann] < score[lab] for lab in base)))
    if sweep_trend:
        t = sweep_trend
        ok = all(t.get(k) and t.get(k + "_beyond_spread")
                 for k in ("plant_model_mse", "mujoco_reference_model_mse"))
        out.append(_row("a bigger network gives a lower MSE (Table 2: 4.34, 0.21, 0.0015 for "
                        "5, 10, 15 neurons)", "MSE in the plant model and in the MuJoCo loop, "
                        "each decrease beyond the spread over seeds",
                        f"sizes {', '.join(map(str, t.get('judged_sizes', [])))}", "-",
                        "largest/smallest network: plant model x"
                        f"{fmt(t.get('plant_model_mse_ratio_smallest_to_largest'))}, MuJoCo x"
                        f"{fmt(t.get('mujoco_reference_model_mse_ratio_smallest_to_largest'))}",
                        ok))
    return out


def family_claims(b: SavedBoard) -> list[dict]:
    """The best neural controller against the best of every other family, on the seen
    variants and on the unseen-dynamics suite; the study's "copes better with unknown
    dynamics" for its ANN and for ``ann`` against the tuned adaptive model-based controller,
    variant by variant."""
    out = []
    groups = [("seen dynamics", b.main_variants()), ("unseen dynamics", b.unseen_variants())]
    for where, variants in groups:
        if not variants:
            continue
        neural, score = b.best_of("neural", variants)
        if neural is None:
            continue
        for family in FAMILIES:
            if family == "neural":
                continue
            other, theirs = b.best_of(family, variants)
            if other is None:
                continue
            out.append(_row(f"the best neural controller beats the best {family} controller "
                            f"on {where}", "ReferenceModelMSE (rad^2): geometric mean over "
                            "the variants of the mean over seeds and payloads",
                            b.cases_text(variants), f"{other}: {b.tuning(other)}",
                            f"{neural} {fmt(score)}; {other} {fmt(theirs)} (x"
                            f"{fmt(theirs / score, 2)})", score < theirs))
    unseen = b.unseen_variants()
    base = [lab for lab in ADAPTIVE_BASELINES if b.has(lab)]
    if unseen and base:
        for ann in ("ann-mrc", "ann", "ann-adaptive", "neural-fly"):
            if not b.has(ann):
                continue
            ratios = {v: b.stat(ann, "ReferenceModelMSE", v)
                      / min(b.stat(lab, "ReferenceModelMSE", v) for lab in base)
                      for v in unseen}
            wins = [v for v, r in ratios.items() if r < 1.0]
            study = " (the study's claim, for its ANN)" if ann == "ann-mrc" else ""
            out.append(_row(f"{ann} copes better with unknown dynamics than the adaptive "
                            f"model-based controller{study}", "ReferenceModelMSE (rad^2), "
                            "mean per unseen variant over the better baseline's; better = "
                            "lower on every one", b.cases_text(unseen),
                            "; ".join(f"{lab}: {b.tuning(lab)}" for lab in base),
                            f"lower on {len(wins)} of {len(unseen)}; ratio "
                            + ", ".join(f"{v} {fmt(r, 2)}" for v, r in ratios.items()),
                            len(wins) == len(unseen)))
    return out


def bars(b: SavedBoard, new: str = "ann") -> list[dict]:
    """The neural controller's bars, each against the strongest tuned baseline on the board
    (the 2-DOF PIDs and the model-based controllers)."""
    two = [lab for lab in TWO_DOF + MODEL_BASED if b.has(lab)]
    if not (b.has(new) and two):
        return []
    out, main = [], b.main_variants()
    others = [v["name"] for v in b.suite["variants"]
              if v.get("payloads_kg") is not None and not v.get("unseen")]
    ratios = []
    for v in main:
        for p in b.suite["payloads_kg"]:
            best = min(b.mean(lab, "ReferenceModelMSE", [v], [p]) for lab in two)
            ratios.append((b.mean(new, "ReferenceModelMSE", [v], [p]) / best, v, p))
    worst = max(ratios)
    out.append(_row(f"{new} at most the best tuned baseline in every cell",
                    "ReferenceModelMSE, mean over seeds, per variant and payload",
                    f"{len(ratios)} cells: {', '.join(main)}", ", ".join(two),
                    f"ratio {fmt(min(ratios)[0], 2)}-{fmt(worst[0], 2)} (worst {worst[1]}, "
                    f"{worst[2]:g} kg)", worst[0] <= 1.0))
    for metric, what in (("HoldOffsetMax", "offset at the end of a hold"),
                         ("WrongWayKick", "wrong-way kick after a step")):
        w = max(b.values(new, metric, main + others))
        wb = min(max(b.values(lab, metric, main + others)) for lab in two)
        out.append(_row(f"{new}'s {what} at most {BARS[metric] * 1e3:g} mrad",
                        f"{metric} (rad), worst case", b.cases_text(main + others),
                        "best tuned baseline", f"{new} {fmt(w * 1e3)} mrad; baseline "
                                               f"{fmt(wb * 1e3)} mrad", w <= BARS[metric]))
    for group, name in ((["nominal", "friction-x2", "resistance+30%",
                          "friction-x2+resistance+30%", "heavy"], "noise-free"),
                        (["noise-1e-3", "noise-5e-3"], "sensor noise")):
        group = [v for v in group if v in b.summary[new]]
        if group:
            hits = sum(x == 1.0 for x in b.values(new, "LimitCycle", group))
            n = len(b.values(new, "LimitCycle", group))
            base = min(sum(x == 1.0 for x in b.values(lab, "LimitCycle", group)) for lab in two)
            out.append(_row(f"no limit cycle ({name})", "LimitCycle, cases",
                            b.cases_text(group), "best tuned baseline",
                            f"{new} {hits} of {n}; baseline {base} of {n}", hits == 0))
    peak = max(b.values(new, "PeakCurrent"))
    out.append(_row(f"{new}'s peak current at most 3 A on random steps", "PeakCurrent (A), "
                    "worst", b.cases_text(), "-", f"{fmt(peak)} A (holding 1.5 kg at 0.7 rad "
                                                  "takes 3.24 A against gravity alone)",
                    peak <= BARS["PeakCurrent"]))
    hold = b.data.get("hold", {}).get(new)
    if hold:
        rec = [r.get("recovery_time_s") for r in hold]
        out.append(_row(f"{new} back inside 2 mrad within 1.5 s after a pick-up and a drop",
                        "recovery (s; 0: never left the band)", "hold at 0.6 rad, 1.2 kg",
                        "-", ", ".join(f"{r['event']} {fmt(r.get('recovery_time_s'))} s"
                                       for r in hold),
                        all(x is not None and x <= BARS["recovery_s"] for x in rec)))
    return out


def claims_markdown(rows: list[dict]) -> str:
    return markdown_table(rows, ["claim", "metric", "cases", "baseline", "values", "holds"])
