"""Claims computed from a scoreboard: every sentence of REPORT.md and of the README's headline
that compares controllers is built here from ``scoreboard.json`` and ``cases.json``, never
written by hand.

Every comparison names the metric, the cases (variant, reference seeds, payloads) and the
baseline with its tuning (from its gains file). Two numbers within :data:`TIE` of each other
(a factor 1.25) are called a tie. The study's three claims are judged one by one
(:func:`study_claims`) with "holds" or "does not hold" on this plant and the numbers behind
the verdict.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from armsim.experiments.scoreboard import STUDY_ANN

TIE = 1.25  # within this factor, two values are a tie
ROLES = {"study_pid": "pid", "tuned_pid": "pid-tuned", "tuned_2dof": "pid2dof-tuned",
         "ann": STUDY_ANN}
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
           ROLES["ann"]: "the study's ANN"}
    for role, what in (("tuned_pid", "the PID"), ("tuned_2dof", "the 2-DOF PID")):
        lab = ROLES[role]
        tc = b.training(lab) if b.has(lab) else None
        if tc:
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


def headline_markdown(folder: Path | str) -> str:
    """The scoreboard's headline table (markdown) with the cases it covers."""
    from armsim.experiments.results import markdown_table

    b = Board(folder)
    return markdown_table(b.data["headline"])


README_COLUMNS = ("controller", "ReferenceModelMSE (rad^2)", "x best",
                  "worst case, any variant (rad^2)", "HoldOffset (rad)",
                  "MSE to the reference (rad^2)", "WrongWayFraction",
                  "VoltageTotalVariation (V/s)", "TimeAtCurrentLimit", "LimitCycleFraction")


def readme_headline(folder: Path | str, others: list[Path] | None = None) -> str:
    """The README's headline block from a scoreboard folder: the headline table (the main
    columns; every column and metric in the folder's scoreboard.md), the study's first two
    claims judged, the ReferenceModelMSE comparisons and the ANN's faults. ``others``: more
    scoreboard folders (e.g. ``--seeds`` runs), each a short table under its command."""
    from armsim.experiments.results import markdown_table

    b = Board(folder)

    def table(board: Board) -> str:
        return markdown_table([{k: r[k] for k in README_COLUMNS if k in r}
                               for r in board.data["headline"]])

    lines = [f"**The controller scoreboard** (`{b.data['command']}`, {b.data['wall_s']:.0f} s): "
             f"every controller on the same {b.cases_text()}, and on five plant variants; "
             f"nominal means unless a column says otherwise (all metrics, variants and worst "
             f"cases: the run's `scoreboard.md`).", "", table(b), ""]
    for c in study_claims(b, None)[:2]:
        lines.append(f"- *{c['claim']}* **{c['verdict'].capitalize()} on this plant.** "
                     f"{c['evidence']}")
    lines += [f"- {s}" for s in comparisons(b)
              if s.startswith(("On ReferenceModelMSE", "With 5e-3"))]
    lines += [f"- {s}" for s in ann_faults(b, figure=False)]
    for path in others or ():
        o = Board(path)
        lines += ["", f"The same on other references (`{o.data['command']}`, "
                      f"{o.data['wall_s']:.0f} s):", "", table(o)]
    return "\n".join(lines)
