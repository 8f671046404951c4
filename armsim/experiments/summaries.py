"""Summaries of a scoreboard for its readers (scoreboard.md and the README's results box):
the best controller of each variant and its margin, the two means of the unseen dynamics
where they rank differently (and why), tracking of the raw steps beside ReferenceModelMSE,
and which controllers export to C. Each takes the board's ``summary``
(``{label: {variant: {metric: {mean, worst, defined, cases}}}}``) and returns table rows.
"""

from __future__ import annotations

import math

import numpy as np

METRIC = "ReferenceModelMSE"
CASES_ROW = "all unseen"  # the summary's mean over every case of the unseen variants


def _mean(summary: dict, label: str, variant: str, metric: str = METRIC) -> float:
    v = summary[label][variant][metric]["mean"]
    return math.nan if v is None else float(v)


def _finite(x: float) -> float:
    return x if math.isfinite(x) else math.inf


def variant_winners(summary: dict, variants: list[str], labels: list[str] | None = None,
                    metric: str = METRIC) -> list[dict]:
    """Per variant: the controller with the lowest mean, that mean, the runner-up and its
    margin (the runner-up's mean over the best's)."""
    labels = labels or list(summary)
    rows = []
    for v in variants:
        ranked = sorted(labels, key=lambda lab: _finite(_mean(summary, lab, v, metric)))
        best = ranked[0]
        b = _mean(summary, best, v, metric)
        row = {"variant": v, "best": best, f"its {metric}": b, "runner-up": "",
               "x runner-up / best": math.nan}
        if len(ranked) > 1:
            r = _mean(summary, ranked[1], v, metric)
            row.update({"runner-up": ranked[1],
                        "x runner-up / best": r / b if b > 0 else math.nan})
        rows.append(row)
    return rows


def geometric_mean(summary: dict, label: str, variants: list[str]) -> float:
    """The geometric mean over ``variants`` of the label's mean (each variant alike)."""
    m = np.array([_mean(summary, label, v) for v in variants])
    return float(np.exp(np.mean(np.log(m)))) if m.size and np.all(m > 0) else math.nan


def two_means(summary: dict, variants: list[str], labels: list[str] | None = None
              ) -> tuple[list[dict], str] | None:
    """The unseen dynamics ranked both ways: the geometric mean over variants (each variant
    alike) and the mean over cases (each case alike, so the variant with the largest errors
    weighs most). None where both give the same order; else the rows (controller, both means,
    both ranks) and the reason: the variant that makes most of the first-by-variants'
    mean over cases, and how that controller and the first-by-cases compare there."""
    labels = [lab for lab in (labels or list(summary)) if CASES_ROW in summary[lab]]
    if len(labels) < 2 or not variants:
        return None
    geo = {lab: geometric_mean(summary, lab, variants) for lab in labels}
    cases = {lab: _mean(summary, lab, CASES_ROW) for lab in labels}
    by_geo = sorted(labels, key=lambda lab: _finite(geo[lab]))
    by_cases = sorted(labels, key=lambda lab: _finite(cases[lab]))
    if by_geo == by_cases:
        return None
    rows = [{"controller": lab, "geometric mean over variants (rad^2)": geo[lab],
             "rank over variants": by_geo.index(lab) + 1,
             "mean over cases (rad^2)": cases[lab], "rank over cases": by_cases.index(lab) + 1}
            for lab in by_geo]
    a, b = by_geo[0], by_cases[0]
    if a == b:  # the first is the same; the order below it differs
        a, b = next((x, y) for x, y in zip(by_geo, by_cases, strict=True) if x != y)
    weight = {v: _mean(summary, a, v) * summary[a][v][METRIC]["defined"] for v in variants}
    top = max(weight, key=lambda v: _finite(weight[v]))
    share = weight[top] / sum(weight.values())
    ratio = _mean(summary, a, top) / _mean(summary, b, top)
    reason = (f"`{a}` ranks above `{b}` over variants and below it over cases: "
              f"{top} makes {100 * share:.3g} % of `{a}`'s mean over cases, and there `{a}` is "
              f"x{ratio:.3g} `{b}`'s; the geometric mean weighs each variant alike.")
    return rows, reason


def raw_tracking(summary: dict, labels: list[str] | None = None, variant: str = "nominal"
                 ) -> list[dict]:
    """Tracking of the raw steps beside ReferenceModelMSE, one row per controller: the MSE to
    the reference itself and its ratio to the best, the mean settling time (over the steps
    that settle) and the share of steps that settle."""
    labels = labels or list(summary)
    best = min((_finite(_mean(summary, lab, variant, "MSE")) for lab in labels),
               default=math.nan)
    return [{"controller": lab, f"{METRIC} (rad^2)": _mean(summary, lab, variant),
             "MSE to the raw steps (rad^2)": _mean(summary, lab, variant, "MSE"),
             "x best (MSE to the steps)": _mean(summary, lab, variant, "MSE") / best
             if best > 0 else math.nan,
             "SettlingTime (s)": _mean(summary, lab, variant, "SettlingTime"),
             "SettledFraction": _mean(summary, lab, variant, "SettledFraction")}
            for lab in labels]


def exports_to_c(controller: str) -> bool:
    """Whether ``c:`` and ``armsim export`` take a registered controller (a gains file's or a
    board entry's ``controller``); ``c:NAME`` is NAME's C, so it exports as NAME does (as
    ``armsim controllers`` lists it)."""
    from armsim.config import COMPILED_PREFIX
    from controllers.cloop import exportable

    return controller.removeprefix(COMPILED_PREFIX) in exportable()
