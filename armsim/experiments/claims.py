"""Claims computed from a scoreboard: every sentence of REPORT.md and of the README's headline
that compares controllers is built here from ``scoreboard.json`` and ``cases.json``, never
written by hand.

Every comparison names the metric, the cases (variant, reference seeds, payloads) and the
baseline with its tuning (from its gains file). Two numbers within :data:`TIE` of each other
(a factor 1.25) are called a tie. The study's three claims are judged one by one
(:func:`study_claims`) with "holds" or "does not hold" on this plant and the numbers behind
the verdict. Issue 12's bars for the new neural controller ``ann`` are judged the same way
(:func:`issue12_bars`), each against the best tuned 2-DOF PID of its cell.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from armsim.experiments.scoreboard import NEW_ANN, STUDY_ANN, TWO_DOF_BASELINES

TIE = 1.25  # within this factor, two values are a tie
ROLES = {"study_pid": "pid", "tuned_pid": "pid-tuned", "tuned_2dof": "pid2dof-tuned",
         "ann": STUDY_ANN, "new_ann": NEW_ANN, "tuned_2dof_ff": "pid2dof-ff-tuned",
         "robust_2dof_ff": "pid2dof-ff-robust"}
# issue 12's bars
HOLD_OFFSET_BAR_RAD = 1e-3
KICK_BAR_RAD = 2e-3
PEAK_CURRENT_BAR_A = 3.0
RECOVERY_BAR_S = 1.5
CHANGED_DYNAMICS = ("friction-x2", "resistance+30%", "friction-x2+resistance+30%")


def fmt(x, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}g}"


class Board:
    """A scoreboard folder, read back: the summary, the per-case rows and the controllers."""

    def __init__(self, folder: Path | str) -> None:
        folder = Path(folder)
        self.data = json.loads((folder / "scoreboard.json").read_text())
        self.cases = json.loads((folder / "cases.json").read_text())
        self.summary = self.data["summary"]
        self.suite = self.data["suite"]
        self.labels = list(self.data["controllers"])

    def has(self, *labels: str) -> bool:
        return all(lab in self.summary for lab in labels)

    def stat(self, label: str, metric: str, variant: str = "nominal", which: str = "mean"):
        v = self.summary[label][variant][metric][which]
        return math.nan if v is None else v

    def rows(self, label: str, variant: str = "nominal", payloads=None) -> list[dict]:
        return [c for c in self.cases if c["controller"] == label and c["variant"] == variant
                and (payloads is None or c["payload_kg"] in payloads)]

    def mean(self, label: str, metric: str, variants=("nominal",), payloads=None) -> float:
        vals = [r[metric] for v in variants for r in self.rows(label, v, payloads)
                if r.get(metric) is not None]
        return float(np.mean(vals)) if vals else math.nan

    def cases_text(self, variant: str = "nominal", payloads=None) -> str:
        s, p = self.suite["seeds"], payloads or self.suite["payloads_kg"]
        n = len(s) * len(p)
        pay = (f"{min(p):g}-{max(p):g} kg" if len(p) > 2 else
               " and ".join(f"{x:g}" for x in p) + " kg")
        return (f"{n} held-out cases of the {variant} plant: random-step reference seeds "
                f"{', '.join(map(str, s))} x payloads {pay}, {self.suite['duration_s']:g} s "
                f"each")

    def gains(self, label: str):
        from armsim.experiments import gains

        try:
            return gains.lookup(self.data["controllers"][label]["choice"])
        except Exception:  # noqa: BLE001 - a file gone since the run: say what is known
            return None

    def main_variants(self) -> list[str]:
        """The variants at the suite's payloads (not those with payloads of their own)."""
        return [v["name"] for v in self.suite["variants"] if v.get("payloads_kg") is None]

    def own_payload_variants(self) -> list[str]:
        return [v["name"] for v in self.suite["variants"] if v.get("payloads_kg") is not None]

    def cell(self, label: str, metric: str, variant: str, payload: float,
             how: str = "mean") -> float:
        """A metric over the seeds of one (variant, payload): their mean or their worst."""
        vals = [r[metric] for r in self.rows(label, variant, [payload])
                if r.get(metric) is not None]
        if not vals:
            return math.nan
        return float(np.mean(vals) if how == "mean" else np.max(vals))

    def payloads_of(self, variant: str) -> list[float]:
        for v in self.suite["variants"]:
            if v["name"] == variant and v.get("payloads_kg") is not None:
                return list(v["payloads_kg"])
        return list(self.suite["payloads_kg"])

    def training(self, label: str) -> dict | None:
        """The tuning metric and training cases of a controller from a gains file."""
        g = self.gains(label)
        if g is None:
            return None
        return {"metric": g.data.get("metric"), **g.data.get("training_cases", {})}

    def tuning_text(self, label: str) -> str:
        """How a controller's gains were found (its gains file), or its fixed gains."""
        c = self.data["controllers"][label]
        opts = ", ".join(f"{k} {fmt(v, 4)}" for k, v in c["options"].items())
        g = self.gains(label)
        if g is None:
            d = c.get("describe", {})
            fixed = ", ".join(f"{k[:2]} {fmt(d[k], 4)}" for k in
                              ("kp_v_per_rad", "ki_v_per_rad_s", "kd_v_s_per_rad") if k in d)
            if "hidden" in d:
                ckpt = Path(d["checkpoint"]).name if d.get("checkpoint") else "checkpoint"
                fixed = (f"{ckpt}, {d['hidden']} hidden neurons, "
                         f"{fmt(d.get('sample_time_s'))} s sample time")
            return f"`{c['controller']}`" + (f" ({opts})" if opts else
                                             f" (its defaults{': ' + fixed if fixed else ''})")
        d, tc = g.data, g.data.get("training_cases", {})
        opt = d.get("optimiser", {})
        if tc.get("kind") == "randomized":
            n = tc.get("distribution", {}).get("n_cases")
            return (f"`{c['controller']}` tuned on {d.get('metric')} by differential evolution "
                    f"({opt.get('generations')} generations of {opt.get('population')} "
                    f"candidates) on the {n} randomised cases the neural controller `ann` is "
                    f"tuned on ({opts}; `{d.get('command')}`)")
        return (f"`{c['controller']}` tuned on {d.get('metric')} by differential evolution "
                f"({opt.get('generations')} generations of {opt.get('population')} candidates) "
                f"on training seeds {', '.join(map(str, tc.get('seeds', [])))} x payloads "
                f"{', '.join(f'{x:g}' for x in tc.get('payloads_kg', []))} kg ({opts}; "
                f"`{d.get('command')}`)")


def times(r: float) -> str:
    """A ratio for prose: 2 significant digits below 10, whole numbers above."""
    return f"{r:.2g}" if r < 10 else f"{r:.0f}"


def versus(a: float, b: float, name_a: str, name_b: str) -> str:
    """'A beats B (x lower)' / 'B beats A' / 'A and B tie', lower being better."""
    if not (a > 0 and b > 0):
        return f"{name_a} {fmt(a)} vs {name_b} {fmt(b)}"
    r = a / b
    if 1 / TIE <= r <= TIE:
        return f"{name_a} and {name_b} tie ({fmt(a)} vs {fmt(b)}, within {TIE - 1:.0%})"
    if r < 1:
        return f"{name_a} beats {name_b} ({fmt(a)} vs {fmt(b)}, {times(1 / r)}x lower)"
    return f"{name_b} beats {name_a} ({fmt(b)} vs {fmt(a)}, {times(r)}x lower)"


def names(b: Board) -> dict[str, str]:
    """What a sentence calls each baseline: the controller and how its gains were found."""
    out = {ROLES["study_pid"]: "the PID with the study's gains (25/17/11, untuned)",
           ROLES["ann"]: "the study's ANN", ROLES["new_ann"]: "the new neural controller",
           "rl": "the RL policy"}
    for role, what in (("tuned_pid", "the PID"), ("tuned_2dof", "the 2-DOF PID"),
                       ("tuned_2dof_ff", "the 2-DOF PID with linear feedforward"),
                       ("robust_2dof_ff", "the 2-DOF PID with linear feedforward")):
        lab = ROLES[role]
        tc = b.training(lab) if b.has(lab) else None
        if tc and tc.get("kind") == "randomized":
            out[lab] = f"{what} tuned on {tc['metric']} over the randomised training cases"
        elif tc:
            seeds = ", ".join(map(str, tc["seeds"]))
            kgs = ", ".join(f"{x:g}" for x in tc["payloads_kg"])
            out[lab] = f"{what} tuned on {tc['metric']} (training seeds {seeds} x {kgs} kg)"
        else:
            out[lab] = f"{what} ({lab})"
    return out


def baselines_text(b: Board) -> list[str]:
    """One line per controller: what it is and where its gains come from."""
    nm = names(b)
    return [f"{nm.get(lab, lab)}: {b.tuning_text(lab)}." for lab in b.labels]


def comparisons(b: Board) -> list[str]:
    """'X beats Y' sentences: metric, cases and baseline in each."""
    ann = ROLES["ann"]
    if not b.has(ann):
        return []
    nm = names(b)
    out = []
    baselines = [lab for lab in (ROLES["study_pid"], ROLES["tuned_pid"], ROLES["tuned_2dof"])
                 if b.has(lab)]
    for lab in baselines:
        out.append(f"On ReferenceModelMSE (mean over the {b.cases_text()}), "
                   + versus(b.stat(ann, "ReferenceModelMSE"), b.stat(lab, "ReferenceModelMSE"),
                            nm[ann], nm[lab]) + ".")
    for lab in baselines:
        out.append("On the offset from the reference model at the end of holds (HoldOffset, "
                   "rad, same cases), " + versus(b.stat(ann, "HoldOffset"),
                                                  b.stat(lab, "HoldOffset"), nm[ann], nm[lab])
                   + ".")
    if b.has(ROLES["study_pid"]):
        lab = ROLES["study_pid"]
        out.append("Against the raw reference instead of the reference model (MSE, rad^2, same "
                   "cases), " + versus(b.stat(ann, "MSE"), b.stat(lab, "MSE"), nm[ann], nm[lab])
                   + ".")
    for lab in baselines:
        n_all = len(b.suite["variants"]) * len(b.suite["seeds"]) * len(b.suite["payloads_kg"])
        out.append("In the worst case over every plant variant (noise, friction, resistance), "
                   f"seed and payload (ReferenceModelMSE, {n_all} cases each), " + versus(
                       b.stat(ann, "ReferenceModelMSE", "all variants", "worst"),
                       b.stat(lab, "ReferenceModelMSE", "all variants", "worst"),
                       nm[ann], nm[lab]) + ".")
    noisy = "noise-5e-3"
    if noisy in b.summary[ann]:
        for lab in baselines:
            tv_a = b.stat(ann, "VoltageTotalVariation", noisy)
            tv_b = b.stat(lab, "VoltageTotalVariation", noisy)
            out.append(f"With 5e-3 rad of sensor noise ({b.cases_text(noisy)}), on voltage "
                       f"chatter (VoltageTotalVariation, V/s) " + versus(tv_a, tv_b, nm[ann],
                                                                        nm[lab])
                       + f"; time at the current limit (TimeAtCurrentLimit): the ANN "
                       f"{fmt(100 * b.stat(ann, 'TimeAtCurrentLimit', noisy))} %, "
                       f"{nm[lab]} {fmt(100 * b.stat(lab, 'TimeAtCurrentLimit', noisy))} %.")
    return out


def ann_faults(b: Board, figure: bool = True) -> list[str]:
    """What the ANN does that no tracking table shows, with the 2-DOF PID's numbers beside."""
    ann, two = ROLES["ann"], ROLES["tuned_2dof"]
    if not b.has(ann):
        return []
    rows = b.rows(ann)
    steps = sum(r["Steps"] for r in rows)
    wrong = sum(round(r["WrongWayFraction"] * r["Steps"]) for r in rows
                if r["WrongWayFraction"] is not None)
    med = float(np.median([r["WrongWayKickMedian"] for r in rows
                           if r["WrongWayKickMedian"] is not None] or [math.nan]))
    other = ""
    if b.has(two):
        r2 = b.rows(two)
        w2 = sum(round(r["WrongWayFraction"] * r["Steps"]) for r in r2
                 if r["WrongWayFraction"] is not None)
        other = f" (the tuned 2-DOF PID: {w2} of {sum(r['Steps'] for r in r2)})"
    out = [f"Wrong-way kick (WrongWayFraction; {b.cases_text()}): on {wrong} of {steps} "
           f"reference steps the ANN first moves away from the new target by more than 1 mrad"
           f"{other}; the median of the per-case median kicks is {fmt(med * 1e3)} mrad and the "
           f"largest kick {fmt(b.stat(ann, 'WrongWayKick', which='worst') * 1e3)} mrad."]
    tv, lim = b.stat(ann, "VoltageTotalVariation"), b.stat(ann, "TimeAtCurrentLimit")
    text = (f"Chatter (same cases): the ANN's voltage varies by {fmt(tv)} V/s on average "
            f"(VoltageTotalVariation) and its current sits at the 10 A drive limit "
            f"{fmt(100 * lim)} % of the time (TimeAtCurrentLimit)")
    if b.has(two):
        text += (f"; the tuned 2-DOF PID: {fmt(b.stat(two, 'VoltageTotalVariation'))} V/s and "
                 f"{fmt(100 * b.stat(two, 'TimeAtCurrentLimit'))} %, peak current "
                 f"{fmt(b.stat(two, 'PeakCurrent', which='worst'))} A")
    out.append(text + (". The figure below shows the ANN's voltage and current right after a "
                       "step." if figure else "."))
    light = min(b.suite["payloads_kg"])
    lc = b.mean(ann, "LimitCycleFraction", payloads=[light])
    freq = b.mean(ann, "LimitCycleFrequency", payloads=[light])
    amp = b.mean(ann, "LimitCycleCurrentAmplitude", payloads=[light])
    lc_all = b.stat(ann, "LimitCycleFraction")
    out.append(f"Limit cycles (LimitCycleFraction, nominal plant, seeds "
               f"{', '.join(map(str, b.suite['seeds']))}): at {light:g} kg the ANN holds a "
               f"sustained oscillation in {fmt(100 * lc)} % of the analysed holds "
               f"(median {fmt(freq)} Hz, current amplitude {fmt(amp)} A); over every payload "
               f"{fmt(100 * lc_all)} %" + (
                   f" (the tuned 2-DOF PID: {fmt(100 * b.stat(two, 'LimitCycleFraction'))} %)"
                   if b.has(two) else "") + ".")
    sf = b.stat(ann, "SettledFraction")
    out.append(f"SettlingTime describes only the settled steps: {fmt(100 * sf)} % of the ANN's "
               f"steps settle into the 2 % band before the next step (SettledFraction; "
               f"{b.cases_text()})" + (
                   f"; the tuned 2-DOF PID's {fmt(100 * b.stat(two, 'SettledFraction'))} %"
                   if b.has(two) else "") + ".")
    return out


def study_claims(b: Board, sweep_trend: dict | None = None, train_range=None) -> list[dict]:
    """The study's claims, one by one: ``{"claim", "verdict", "evidence"}``."""
    out = []
    ann = ROLES["ann"]
    nm = names(b)
    baselines = [lab for lab in (ROLES["study_pid"], ROLES["tuned_pid"], ROLES["tuned_2dof"])
                 if b.has(lab)]
    if b.has(ann) and baselines:
        a = b.stat(ann, "ReferenceModelMSE")
        within = {lab: a <= TIE * b.stat(lab, "ReferenceModelMSE") for lab in baselines}
        holds = all(within.values())
        ok = [nm[lab] for lab, w in within.items() if w]
        worse = [f"{nm[lab]} ({times(a / b.stat(lab, 'ReferenceModelMSE'))}x lower than the "
                 f"ANN)" for lab, w in within.items() if not w]
        evidence = "; ".join(f"{nm[lab]} {fmt(b.stat(lab, 'ReferenceModelMSE'))}"
                             for lab in baselines)
        out.append({
            "claim": "The ANN controller performs comparably to (can replace) the PID.",
            "verdict": "holds" if holds else "does not hold",
            "evidence": (f"ReferenceModelMSE over the {b.cases_text()}. The ANN {fmt(a)} "
                         f"rad^2; {evidence}. The ANN is as good (within {TIE - 1:.0%}) or "
                         f"better than " + ("; ".join(ok) if ok else "none of them") + "."
                         + (" It is not as good as " + "; ".join(worse) + "." if worse
                            else ""))})
    if b.has(ann) and baselines:
        variants = [v for v in CHANGED_DYNAMICS if v in b.summary[ann]]
        lo, hi = train_range or (0.0, 1.0)
        outside = [p for p in b.suite["payloads_kg"] if p > hi]
        parts, scores = [], {}
        for lab in [ann, *baselines]:
            changed = b.mean(lab, "ReferenceModelMSE", variants) if variants else math.nan
            heavy = b.mean(lab, "ReferenceModelMSE", payloads=outside) if outside else math.nan
            nominal = b.mean(lab, "ReferenceModelMSE",
                             payloads=[p for p in b.suite["payloads_kg"] if lo <= p <= hi])
            nominal_all = b.mean(lab, "ReferenceModelMSE")
            scores[lab] = np.nanmean([changed, heavy])
            parts.append(f"{nm[lab]} {fmt(changed)} with changed friction/resistance "
                         f"(x{changed / nominal_all:.2f} its nominal plant's), "
                         f"{fmt(heavy)} at payloads outside the ANN's training range "
                         f"({', '.join(f'{p:g}' for p in outside)} kg), {fmt(nominal)} on the "
                         f"nominal plant inside it")
        better = all(scores[ann] < scores[lab] for lab in baselines)
        beaten = [nm[lab] for lab in baselines if scores[ann] < scores[lab]]
        out.append({
            "claim": "The ANN copes better with unknown or changed dynamics than the PID.",
            "verdict": "holds" if better else "does not hold",
            "evidence": ("ReferenceModelMSE (rad^2), mean over seeds " + ", ".join(
                map(str, b.suite["seeds"])) + f" and the variants {', '.join(variants)} at "
                "every payload, or over the nominal plant's payloads: " + "; ".join(parts)
                + ". The ANN is lower on these cases than " + (", ".join(beaten) or "none of "
                                                                "the baselines") + ".")})
    if sweep_trend:
        t = sweep_trend

        def verdict(key: str) -> tuple[str, str]:
            ratio = t.get(key + "_ratio_smallest_to_largest")
            size = f"MSE of the largest over the smallest network x{ratio:.2f}" if ratio else ""
            if not t.get(key):
                return "does not hold", size
            if t.get(key + "_beyond_spread"):
                return "holds", size
            return "does not hold", (size + "; the mean falls, but each step is smaller than "
                                     "the spread over seeds")

        v1, e1 = verdict("plant_model_mse")
        v2, e2 = verdict("mujoco_reference_model_mse")
        out.append({
            "claim": "A bigger network gives a lower MSE (the study's Table 2: 4.34, 0.21, "
                     "0.0015 for 5, 10, 15 hidden neurons).",
            "verdict": "holds" if "holds" == v1 == v2 else "does not hold",
            "evidence": f"In the plant model: {v1} ({e1}); in the MuJoCo loop: {v2} ({e2}) "
                        f"(scripts/sweep_network_size.py, table below)." + (
                            f" Over all sizes, the mean MSE in the plant model comes within the "
                            f"spread over seeds of the best from "
                            f"{t['plant_model_mse_floor_begins_at']} hidden neurons on: that "
                            f"is where the floor begins."
                            if t.get("plant_model_mse_floor_begins_at") is not None else "")})
    return out


def _mrad(x: float) -> str:
    return f"{fmt(x * 1e3)} mrad"


def issue12_bars(b: Board, new: str = NEW_ANN) -> list[dict]:
    """Issue 12's bars for the new neural controller, one by one: ``{"bar", "verdict",
    "evidence"}``, verdict "holds" or "does not hold" on this scoreboard's cases. The
    ReferenceModelMSE bar compares every (variant, payload) cell, the mean over the seeds,
    with the best of the tuned 2-DOF PIDs on the board (:data:`TWO_DOF_BASELINES`); the other
    bars take the worst case over the seeds."""
    if not b.has(new):
        return []
    nm = names(b)
    two = [lab for lab in TWO_DOF_BASELINES if b.has(lab)]
    main, extra = b.main_variants(), b.own_payload_variants()
    pays = list(b.suite["payloads_kg"])
    seeds = ", ".join(map(str, b.suite["seeds"]))
    out = []

    def verdict(ok: bool) -> str:
        return "holds" if ok else "does not hold"

    if two:
        ratios = []
        for v in main:
            for p in pays:
                best = min(two, key=lambda lab: b.cell(lab, "ReferenceModelMSE", v, p))
                ratios.append((b.cell(new, "ReferenceModelMSE", v, p)
                               / b.cell(best, "ReferenceModelMSE", v, p), v, p, best))
        lost = [r for r in ratios if not r[0] <= 1.0]
        worst = max(ratios)
        per_variant = "; ".join(
            f"{v} {fmt(min(r[0] for r in ratios if r[1] == v), 2)}-"
            f"{fmt(max(r[0] for r in ratios if r[1] == v), 2)}" for v in main)
        text = (f"ReferenceModelMSE of {nm[new]} over that of the best tuned 2-DOF PID of "
                f"each cell (mean over seeds {seeds}; {len(ratios)} cells: {len(main)} plant "
                f"variants x payloads {', '.join(f'{p:g}' for p in pays)} kg; baselines: "
                + ", ".join(nm[lab] for lab in two) + f"): {per_variant}. Highest: "
                f"{fmt(worst[0], 3)} ({worst[1]}, {worst[2]:g} kg, against {nm[worst[3]]}).")
        if lost:
            text += " Above the baseline in: " + "; ".join(
                f"{v} at {p:g} kg (x{fmt(r, 3)})" for r, v, p, _ in lost) + "."
        out.append({"bar": "ReferenceModelMSE at most the tuned 2-DOF PID's at every payload "
                           "0-1.5 kg and under every robustness variant",
                    "verdict": verdict(not lost), "evidence": text})

    def worst_by_variant(label: str, metric: str, variants) -> dict:
        return {v: max((r[metric] for r in b.rows(label, v) if r.get(metric) is not None),
                       default=math.nan) for v in variants}

    def best_baseline(metric: str, variants) -> tuple[str, dict]:
        lab = min(two, key=lambda x: max(worst_by_variant(x, metric, variants).values()))
        return lab, worst_by_variant(lab, metric, variants)

    for metric, bar, limit, what in (
            ("HoldOffsetMax", "Offset from the reference model at the end of holds at most "
                              "1 mrad", HOLD_OFFSET_BAR_RAD,
             "the largest offset at the end of a single hold (HoldOffsetMax: mean |y - "
             "y_model| over the last 0.2 s of the hold)"),
            ("WrongWayKick", "Wrong-way kick at most 2 mrad", KICK_BAR_RAD,
             "the largest wrong-way kick after a step (WrongWayKick, true angle, less the "
             "model's own)")):
        w = worst_by_variant(new, metric, main + extra)
        bad = [v for v, x in w.items() if not x <= limit]
        text = (f"{what[0].upper() + what[1:]}, worst case over seeds {seeds} and payloads, "
                f"per variant: " + "; ".join(f"{v} {_mrad(x)}" for v, x in w.items()) + ".")
        if metric == "HoldOffsetMax":
            mean = worst_by_variant(new, "HoldOffset", main + extra)
            text += (" Its mean over the holds of a case (HoldOffset), worst case: "
                     + "; ".join(f"{v} {_mrad(x)}" for v, x in mean.items()) + ".")
        if two:
            lab, wb = best_baseline(metric, main + extra)
            text += (f" The best 2-DOF PID here, {nm[lab]}: "
                     + "; ".join(f"{v} {_mrad(x)}" for v, x in wb.items()) + ".")
        if bad:
            text += f" Above {_mrad(limit)} in: {', '.join(bad)}."
        out.append({"bar": bar, "verdict": verdict(not bad), "evidence": text})

    noise_free = [v["name"] for v in b.suite["variants"] if not v.get("noise_std_rad")]
    noisy = [v for v in main if v not in noise_free]
    for group, label in ((noise_free, "the noise-free variants"), (noisy, "sensor noise")):
        if not group:
            continue
        heavy = max(max(b.payloads_of(v)) for v in group)
        rows = [r for v in group for r in b.rows(new, v)]
        hits = [r for r in rows if r.get("LimitCycle") == 1.0]
        text = (f"LimitCycle (the scoreboard's detector) on {label} ({', '.join(group)}; "
                f"payloads up to {heavy:g} kg, seeds {seeds}): {len(hits)} of {len(rows)} "
                f"cases")
        if hits:
            amp = float(np.median([r["LimitCycleAmplitude"] for r in hits]))
            freq = float(np.median([r["LimitCycleFrequency"] for r in hits]))
            text += (f" (median amplitude {_mrad(amp)}, {fmt(freq)} Hz; in "
                     + ", ".join(sorted({f"{r['variant']} at {r['payload_kg']:g} kg"
                                         for r in hits})) + ")")
        text += "."
        for lab in two:
            rb = [r for v in group for r in b.rows(lab, v)]
            text += (f" {nm[lab][0].upper() + nm[lab][1:]}: "
                     f"{sum(r.get('LimitCycle') == 1.0 for r in rb)} of {len(rb)}.")
        out.append({"bar": f"No limit cycle at 0-2 kg ({label})",
                    "verdict": verdict(not hits), "evidence": text})

    if "nominal" in main:
        peaks = {p: b.cell(new, "PeakCurrent", "nominal", p, "max") for p in pays}
        bad = [p for p, x in peaks.items() if not x <= PEAK_CURRENT_BAR_A]
        text = ("PeakCurrent on the random steps of the nominal plant, worst over seeds "
                f"{seeds}, per payload: " + ", ".join(f"{p:g} kg {fmt(x)} A"
                                                      for p, x in peaks.items()) + ".")
        if two:
            lab = min(two, key=lambda x: max(b.cell(x, "PeakCurrent", "nominal", p, "max")
                                             for p in pays))
            text += (f" {nm[lab][0].upper() + nm[lab][1:]}: " + ", ".join(
                f"{p:g} kg {fmt(b.cell(lab, 'PeakCurrent', 'nominal', p, 'max'))} A"
                for p in pays) + ".")
        if bad:
            from armsim.params import ArmParams, MotorParams

            level = 0.7
            hold = {p: ArmParams().gravity_moment_nm(p) * math.sin(level)
                    / MotorParams().joint_torque_per_amp_nm_per_a for p in bad}
            text += (f" Above {fmt(PEAK_CURRENT_BAR_A)} A at {', '.join(f'{p:g}' for p in bad)}"
                     f" kg, where holding the payload still at {level:g} rad (the references' "
                     f"largest level) takes " + ", ".join(f"{fmt(x)} A" for x in hold.values())
                     + " against gravity alone (N eta Kt per amp, friction aside): no "
                     "controller that follows the model can stay under the bar there.")
        for v in noisy:
            text += (f" With sensor noise ({v}): up to "
                     f"{fmt(max(r['PeakCurrent'] for r in b.rows(new, v)))} A.")
        out.append({"bar": "Peak current at most 3 A on random steps",
                    "verdict": verdict(not bad), "evidence": text})

    holds = b.data.get("hold", {}).get(new)
    if holds:
        h = b.suite["hold"]

        def after(r: dict) -> str:
            rec = r.get("recovery_time_s")
            return "never" if rec is None else f"{fmt(rec)} s"

        ok = all(r.get("recovery_time_s") is not None
                 and r["recovery_time_s"] <= RECOVERY_BAR_S for r in holds)
        parts = [f"{r['event']}: peak deviation {_mrad(r['peak_deviation_rad'])}, back inside "
                 f"{fmt(h['band_rad'] * 1e3)} mrad after {after(r)}" for r in holds]
        text = (f"Holding {h['angle_rad']:g} rad, {h['pick_up_kg']:g} kg picked up at "
                f"{h['pick_up_s']:g} s and dropped at {h['drop_s']:g} s (nominal plant): "
                + "; ".join(parts) + ".")
        for lab in two:
            rows = b.data["hold"].get(lab) or []
            text += (f" {nm[lab][0].upper() + nm[lab][1:]}: "
                     + "; ".join(f"{r['event']} {after(r)}" for r in rows) + ".")
        out.append({"bar": "Through the pick-up and the drop while holding, back inside a "
                           "2 mrad band within 1.5 s", "verdict": verdict(ok),
                    "evidence": text})
    return out


def headline_markdown(folder: Path | str) -> str:
    """The scoreboard's headline table (markdown) with the cases it covers."""
    from armsim.experiments.results import markdown_table

    b = Board(folder)
    return markdown_table(b.data["headline"])


README_COLUMNS = ("controller", "ReferenceModelMSE (rad^2)", "x best",
                  "worst case, any variant (rad^2)", "HoldOffset (rad)",
                  "MSE to the reference (rad^2)", "WrongWayFraction", "WrongWayKick, worst (rad)",
                  "VoltageTotalVariation (V/s)", "PeakCurrent (A)", "TimeAtCurrentLimit",
                  "LimitCycleFraction", "pick-up: recovery into 2 mrad (s)")


def readme_headline(folder: Path | str, others: list[Path] | None = None) -> str:
    """The README's headline block from a scoreboard folder: the headline table (the main
    columns; every column and metric in the folder's scoreboard.md), issue 12's bars for the
    new neural controller, the study's first two claims judged, the ReferenceModelMSE
    comparisons and the study's ANN's faults. ``others``: more scoreboard folders (e.g.
    ``--seeds`` runs), each a short table under its command with the bars' verdicts."""
    from armsim.experiments.results import markdown_table

    b = Board(folder)

    def table(board: Board) -> str:
        return markdown_table([{k: r[k] for k in README_COLUMNS if k in r}
                               for r in board.data["headline"]])

    n_var = len(b.suite["variants"]) - 1
    lines = [f"**The controller scoreboard** (`{b.data['command']}`, {b.data['wall_s']:.0f} s): "
             f"every controller on the same {b.cases_text()}, and on {n_var} more plant "
             f"variants; nominal means unless a column says otherwise (all metrics, variants "
             f"and worst cases: the run's `scoreboard.md`).", "", table(b), "",
             "Issue 12's bars for the new neural controller `ann`, each against the best "
             "tuned 2-DOF PID:", ""]
    for c in issue12_bars(b):
        lines.append(f"- *{c['bar']}.* **{c['verdict'].capitalize()}.** {c['evidence']}")
    lines += ["", "The study's claims, for its ANN (`ann-mrc`):", ""]
    for c in study_claims(b, None)[:2]:
        lines.append(f"- *{c['claim']}* **{c['verdict'].capitalize()} on this plant.** "
                     f"{c['evidence']}")
    lines += [f"- {s}" for s in comparisons(b)
              if s.startswith(("On ReferenceModelMSE", "With 5e-3"))]
    lines += [f"- {s}" for s in ann_faults(b, figure=False)]
    for path in others or ():
        o = Board(path)
        lines += ["", f"The same on other references (`{o.data['command']}`, "
                      f"{o.data['wall_s']:.0f} s):", "", table(o), "",
                  "Issue 12's bars there: " + "; ".join(
                      f"{c['bar']}: **{c['verdict']}**" for c in issue12_bars(o)) + "."]
    return "\n".join(lines)
