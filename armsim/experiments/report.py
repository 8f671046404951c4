"""REPORT.md of ``armsim reproduce``: our tables and figures beside the study's, and the claims
table; every number read from the results folders, never written by hand."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from armsim.experiments.claims import (
    SavedBoard,
    bars,
    claims_markdown,
    family_claims,
    fmt,
    study_claims,
)
from armsim.experiments.sweep import STUDY_TABLE2
from armsim.io import atomic_write_text, read_json
from armsim.results import markdown_table

HEADLINE = ("controller", "ReferenceModelMSE (rad^2)", "x best (MSE)", "x best (RMS)",
            "worst case, any seen variant (rad^2)", "HoldOffset (rad)", "WrongWayKick, worst (rad)",
            "PeakCurrent (A)")


def _load(path: Path):
    return read_json(path, what="results file")


def write_report(out: Path, commands: list[str], quick: bool, timings: dict) -> Path:
    """REPORT.md from the sub-folders scoreboard/, step/, load/, sweep/ and the PID figure."""
    board = SavedBoard(out / "scoreboard")
    trend = _load(out / "sweep" / "manifest.json").get("trend_holds", {})
    step = _load(out / "step" / "step_metrics.json")
    grid = _load(out / "load" / "payload_grid.json")
    change = _load(out / "load" / "payload_change.json")
    pid = _load(out / "fig4_pid_step.json")
    pid_rows = [{"model": k, **v} for k, v in (("MuJoCo + motor model", pid["sim"]),
                                               ("python-control linear model", pid["linear"]))]
    keys = ["reference", "controller", "RiseTime", "SettlingTime", "Overshoot",
            "SteadyStateError", "MSE", "ReferenceModelMSE", "PeakCurrent"]
    gkeys = ["controller", "payload_kg", "RiseTime", "SettlingTime", "Overshoot",
             "SteadyStateError", "ReferenceModelMSE", "PeakCurrent"]
    lines = [
        "# Reproducing \"On replacing PID controller with ANN controller for DC motor position "
        "control\" on an honest plant", "",
        f"`python scripts/reproduce_paper.py{' --quick' if quick else ''}` "
        f"({'quick: shorter training and grids, a first look only' if quick else 'full'}); "
        "wall time (s): " + ", ".join(f"{k} {v:.0f}" for k, v in timings.items()) + ".", "",
        "Plant: maxon RE 40 + GP 42 C 43:1 on a 0.3 m, 0.2 kg link with a tip payload, "
        "24 V, 10 A drive limit, 1 ms step (`arm_models/README.md`). The study used MATLAB's "
        "robot-arm example (a torque input, no motor).", "",
        "## The scoreboard (held-out references)", "",
        f"`{board.data['command']}`; nominal means unless a column says otherwise; every "
        "metric and variant: [scoreboard/scoreboard.md](scoreboard/scoreboard.md).", "",
        markdown_table(board.data["headline"], [k for k in HEADLINE
                                                if k in board.data["headline"][0]]), "",
        "![scoreboard](scoreboard/scoreboard.png)", "",
        "## Claims", "",
        claims_markdown(study_claims(board, trend) + family_claims(board) + bars(board)), "",
        "## Network size against MSE (the study's Table 2)", "",
        markdown_table(_load(out / "sweep" / "table2.json")), "",
        "![sweep](sweep/table2.png)", "",
        "MSE in the plant model: the controller's best validation MSE between the plant "
        "model's output and the reference model's (what MATLAB's training reports). MSE in "
        "the MuJoCo loop: ReferenceModelMSE on the real plant, 0.5 kg, three random-step "
        "references it was not trained on. The study: "
        + ", ".join(f"{h} neurons {v:g}" for h, v in STUDY_TABLE2.items()) + ".", "",
        "## PID step response (cf. the study's Figure 4)", "",
        "![PID step](fig4_pid_step.png)", "", markdown_table(pid_rows), "",
        "## Step and random steps (cf. Figure 9)", "",
        "![random steps](step/overlay_random.png)", "", "![single step](step/overlay_step.png)",
        "", markdown_table([{k: r[k] for k in keys} for r in step]), "",
        "## Load robustness", "", "![payload grid](load/payload_grid.png)", "",
        markdown_table([{k: r[k] for k in gkeys} for r in grid]), "",
        "![payload change](load/payload_change.png)", "", markdown_table(change), "",
        "## Commands", "", "```bash", *commands, "```", ""]
    path = out / "REPORT.md"
    atomic_write_text(path, "\n".join(lines))
    return path


# -- tables the docs embed (tests/test_docs.py checks that the docs hold them as written) ----
def gains_table() -> str:
    """Every shipped gains file: its controller, options, what it was tuned on and the
    command that rewrites it."""
    from controllers import registry

    rows = []
    for name, path in registry.shipped_gains().items():
        g = registry.read_gains(path)
        tc = g.data.get("training_cases", {})
        kinds = {"randomized": "randomised cases",
                 "robust": "randomised cases on training structures ("
                           + ", ".join(dict.fromkeys(st["name"] for st in tc.get("structures", [])))
                           + ")"}
        cases = kinds.get(tc.get("kind")) or \
            (f"seeds {', '.join(map(str, tc.get('seeds', [])))} x "
             f"{', '.join(f'{x:g}' for x in tc.get('payloads_kg', []))} kg")
        if "margin" in tc:
            cases += f"; Ms <= {tc['margin']['max_ms']:g} on the linearised training structures"
        rows.append({"gains file": f"`{name}`", "controller": f"`{g.controller}`",
                     "options": ", ".join(f"{k} {v:.4g}" for k, v in g.options.items()),
                     "tuned on": f"{g.data.get('metric')}, {cases}",
                     "command": f"`{g.data.get('command')} --out {path.relative_to(ROOT)} "
                                f"--overwrite`"})
    return markdown_table(rows)


ROOT = Path(__file__).resolve().parents[2]


def env_options_table() -> str:
    """The numeric options of ArmPosition-v0, from their declarations (``ArmPositionConfig``)."""
    from armsim.envs.task import ArmPositionConfig
    from armsim.quantity import table

    return table(ArmPositionConfig)


def metrics_table() -> str:
    from armsim.experiments.scoreboard import metrics_markdown

    return metrics_markdown()


RESULTS = ROOT / "results"  # the shipped results folders the docs quote


def ringing(b: SavedBoard, label: str, variants) -> dict[str, str]:
    """The variants of ``variants`` on which ``label`` limit-cycles in at least one case:
    variant -> "k/n" (cases with LimitCycle, cases where it is defined)."""
    out = {}
    for v in variants:
        vals = b.values(label, "LimitCycle", [v])
        hits = sum(1 for x in vals if x > 0)
        if hits:
            out[v] = f"{hits}/{len(vals)}"
    return out


def strongest(b: SavedBoard, family: str, rank_by_metric: bool = False) -> str | None:
    """A family's strongest member: the lowest nominal score among its members that never
    limit-cycle on an unseen variant (all of them ring: the lowest of all); with
    ``rank_by_metric`` the lowest of all, ringing or not."""
    from armsim.experiments.claims import FAMILIES

    members = [lab for lab in FAMILIES[family] if b.has(lab)
               and math.isfinite(b.score(lab, ["nominal"]))]
    quiet = [lab for lab in members if not ringing(b, lab, b.unseen_variants())]
    pool = members if rank_by_metric or not quiet else quiet
    return min(pool, key=lambda lab: b.score(lab, ["nominal"])) if pool else None


def results_box(rank_by_metric: bool = False) -> str:
    """README's first table: the winner and the strongest member of every family on the
    shipped scoreboard (``results/scoreboard``), the ratios as MSE and RMS, the unseen
    variants each limit-cycles on, the cases. A controller that limit-cycles on an unseen
    variant is neither its family's strongest nor the winner while one that does not exists
    (:func:`strongest`); ``rank_by_metric``: by the metric alone."""
    from armsim.experiments.claims import FAMILIES
    from armsim.experiments.summaries import exports_to_c, two_means, variant_winners

    b = SavedBoard(RESULTS / "scoreboard")
    seen, unseen = b.main_variants(), b.unseen_variants()
    best = {f: strongest(b, f, rank_by_metric) for f in FAMILIES}
    nominal = {lab: b.stat(lab, "ReferenceModelMSE") for lab in best.values() if lab}
    rings = {lab: ringing(b, lab, unseen) for lab in nominal}
    quiet = [lab for lab in nominal if not rings[lab]]
    winner = min(quiet if quiet and not rank_by_metric else nominal, key=nominal.get)
    rows = []
    for family, lab in sorted(best.items(), key=lambda kv: nominal.get(kv[1], math.inf)):
        if lab is None:
            continue
        ratio = nominal[lab] / nominal[winner]
        rows.append({"family": family, "strongest": f"`{lab}`",
                     "nominal (rad^2)": fmt(nominal[lab]),
                     "x winner (MSE / RMS)": f"{fmt(ratio)} / {fmt(math.sqrt(ratio))}",
                     "seen variants (rad^2)": fmt(b.score(lab, seen)),
                     "unseen dynamics (rad^2)": fmt(b.score(lab, unseen)) if unseen else "-",
                     "limit cycles (unseen)": ", ".join(f"{v} {n}" for v, n in
                                                        rings[lab].items()) or "none",
                     "MSE to the raw steps (rad^2)": fmt(b.stat(lab, "MSE")),
                     "exports to C": "yes" if exports_to_c(
                         b.data["controllers"][lab]["controller"]) else "no"})
    s, p = b.suite["seeds"], b.suite["payloads_kg"]
    variants = [x["name"] for x in b.suite["variants"]]
    per_variant = [{"variant": r["variant"], "best": f"`{r['best']}`",
                    "mean (rad^2)": fmt(r["its ReferenceModelMSE"]),
                    "runner-up": f"`{r['runner-up']}`",
                    "x runner-up / best": fmt(r["x runner-up / best"])}
                   for r in variant_winners(b.summary, variants)]
    both = two_means(b.summary, unseen, [r["strongest"].strip("`") for r in rows])
    lines = [markdown_table(rows), "", "Per variant, over every controller on the board:", "",
             markdown_table(per_variant), ""]
    if both:
        lines += ["The unseen dynamics ranked by the two means:", "",
                  markdown_table([{k: fmt(v) if isinstance(v, float) else v
                                   for k, v in r.items()} for r in both[0]]), "", both[1], ""]
    return "\n".join(lines + [
        f"ReferenceModelMSE: mean (angle - reference model)^2, the reference model wn = 3 "
        f"rad/s, zeta = 1; nominal: the mean over test seeds {', '.join(map(str, s))} x "
        f"payloads {min(p):g}-{max(p):g} kg (20 s of random steps each); seen and unseen: the "
        f"geometric mean over {len(seen)} seen variants and {len(unseen)} unseen-dynamics "
        f"variants of each variant's mean; mean over cases: over every case of the unseen "
        f"variants. MSE to the raw steps: mean (angle - reference)^2, nominal. The strongest "
        f"of a family: the lowest nominal mean among its controllers on the board"
        + (" (ranked by the metric alone, limit cycles or not)." if rank_by_metric else
           " that limit-cycle on no unseen variant (if all do, the lowest of all); limit "
           "cycles: the unseen variants with a sustained oscillation in k of n cases "
           "(LimitCycle).")])


def adaptive_table() -> str:
    """docs/adaptive.md's table: ann-adaptive beside ann and both tuned ctff-adaptive on every
    variant of the shipped scoreboard, with the bars (a seen variant: every payload cell at
    most ann's and ctff-adaptive-tuned's; an unseen one: at most half of
    ctff-adaptive-tuned's mean)."""
    b = SavedBoard(RESULTS / "scoreboard")
    new, ann, tuned, robust = labs = ("ann-adaptive", "ann", "ctff-adaptive-tuned",
                                      "ctff-adaptive-robust")
    unseen = set(b.unseen_variants())
    rows = []
    for v in [x["name"] for x in b.suite["variants"]]:
        m = {lab: b.stat(lab, "ReferenceModelMSE", v) for lab in labs}
        if v in unseen:
            met = "yes" if m[new] <= 0.5 * m[tuned] else "no"
        else:
            cells = {}
            for c in b.cases:
                if c["variant"] == v and c["controller"] in (new, ann, tuned):
                    cells.setdefault(c["payload_kg"], {}).setdefault(c["controller"], []).append(
                        c["ReferenceModelMSE"])
            miss = [f"{p:g}" for p, by in sorted(cells.items())
                    if np.mean(by[new]) > min(np.mean(by[ann]), np.mean(by[tuned]))]
            met = f"no ({', '.join(miss)} kg)" if miss else "yes"
        rows.append({"variant": v, "kind": "unseen" if v in unseen else "seen",
                     **{lab: fmt(m[lab]) for lab in labs},
                     f"{new} / {tuned}": fmt(m[new] / m[tuned], 2), "bar met": met})
    return markdown_table(rows)


def margins_table() -> str:
    """docs/analyze.md's table: the sampled loop's margins of every shipped gains file whose
    law has a linear form, on the nominal plant and on the 15 Hz flexible joint (linearised
    hanging at rest, 0.5 kg, 1 ms), computed now from the code (``armsim.experiments.
    margins``), and the frequency the unstable loops are predicted to ring at."""
    from armsim.experiments.margins import LAWS, analyse
    from armsim.params import ArmParams, MotorParams, SensorParams
    from controllers import registry

    plants = (("nominal", ArmParams()), ("flexible joint 15 Hz",
                                         ArmParams().with_flexible_joint()))
    rows = []
    for name in ["pid", *registry.shipped_gains(), "ann", "ann-adaptive", "ann-structural",
                 "ann-adaptive-structural"]:
        c = registry.choice(name)
        if c.controller not in LAWS:
            continue
        ctrl = registry.make_controller(c.controller, 1e-3, MotorParams().supply_voltage_v, 1,
                                        c.options)
        for plant, arm in plants:
            m = analyse(ctrl, c.controller, arm, MotorParams(), SensorParams(), 1e-3).margins
            rows.append({"controller": f"`{c.label}`", "plant": plant,
                         "gain margin (dB)": fmt(m.gain_margin_db),
                         "phase margin (deg)": fmt(m.phase_margin_deg),
                         "delay margin (ms)": fmt(1e3 * m.delay_margin_s),
                         "Ms": fmt(m.sensitivity_peak) if m.closed_loop_stable else "inf",
                         "bandwidth (Hz)": fmt(m.bandwidth_hz),
                         "stable": "yes" if m.closed_loop_stable else "no",
                         "rings at (Hz)": "-" if m.closed_loop_stable
                         else fmt(m.worst_margin_hz)})
    return markdown_table(rows)


def variants_table() -> str:
    from armsim.experiments.scoreboard import VARIANTS

    return markdown_table([{"variant": f"`{v.name}`", "what": v.description,
                            "unseen": "yes" if v.unseen else "no"} for v in VARIANTS])


def bench_table() -> str:
    """The shipped bench run (``results/bench/bench.json``)."""
    data = _load(RESULTS / "bench" / "bench.json")
    rows = [{"benchmark": k, "value": fmt(r["value"], 4), "unit": r["unit"],
             "x bare mj_step": "" if r.get("ratio_to_bare") is None
             else fmt(r["ratio_to_bare"], 3)} for k, r in data["results"].items()]
    machine = data.get("machine", {})
    return markdown_table(rows) + ("\n\n" + ", ".join(f"{k}: {v}" for k, v in machine.items())
                                   if machine else "")


def run_time() -> str:
    """The README's time of one default run with its video, from the shipped bench
    (``results/bench/bench.json``): the frames at the bench's render rate, the steps at its
    coupled ann loop, the cached compile."""
    from armsim.params import SimConfig

    r = _load(RESULTS / "bench" / "bench.json")["results"]
    sim, fps = SimConfig(), 30.0  # run_arm's defaults (--duration, --fps)
    frames = round(sim.duration_s * fps)
    render = r["render + encode, 640x480, with on-screen text"]["value"]
    steps = r["coupled loop, ann (neural feedforward)"]["value"]
    total = frames / render + sim.n_steps / steps + \
        r["compile: the same, cached (every later run)"]["value"]
    return (f"Then one run, about {total:.0f} s of work including the video (on the bench's "
            f"machine, `results/bench`: {frames} frames rendered at {render:.0f} frames/s, "
            f"{sim.duration_s:g} s simulated at {steps / 1e3:.0f} k steps/s), plus Python's "
            f"start-up:")


def servo_tables(name: str) -> str:
    """The shipped servo fit ``results/NAME`` (``fit_servo.py``): its verdict, its parameters
    and its per-record table, from its fit.md."""
    text = (RESULTS / name / "fit.md").read_text(encoding="utf-8")
    verdict = next(line for line in text.splitlines() if line.startswith("Friction model"))
    params = text.split("## Parameters\n\n", 1)[1].split("\n\n", 1)[0]
    errors = text.split("## RMS angle error per record\n\n", 1)[1].split("\n\n", 1)[0]
    search = next(line for line in text.splitlines() if line.startswith("CMA-ES:"))
    return f"{verdict}\n\n{errors}\n\n{params}\n\n{search}"


PLANT_BOARDS = (("re40", "scoreboard"), ("xl330", "scoreboard-xl330"))  # plant, results/ folder


def plants_table() -> str:
    """Per plant (its shipped board, :data:`PLANT_BOARDS`), the strongest controller of each
    family (:func:`strongest`) and its score on the nominal, seen and unseen variants."""
    from armsim.experiments.claims import FAMILIES

    rows = []
    for plant, folder in PLANT_BOARDS:
        b = SavedBoard(RESULTS / folder)
        seen, unseen = b.main_variants(), b.unseen_variants()
        best = {f: strongest(b, f) for f in FAMILIES}
        for family, lab in sorted(((f, lab) for f, lab in best.items() if lab),
                                  key=lambda kv: b.score(kv[1], ["nominal"])):
            rows.append({"plant": plant, "family": family, "strongest": f"`{lab}`",
                         "nominal (rad^2)": fmt(b.score(lab, ["nominal"])),
                         "seen variants (rad^2)": fmt(b.score(lab, seen)),
                         "unseen dynamics (rad^2)": fmt(b.score(lab, unseen)) if unseen
                         else "-",
                         "limit cycles (unseen)": ", ".join(
                             f"{v} {n}" for v, n in ringing(b, lab, unseen).items()) or "none"})
    return "\n".join([markdown_table(rows), "", "Each plant's board: "
                      + ", ".join(f"{p} `results/{f}`" for p, f in PLANT_BOARDS)
                      + "; seen and unseen: the geometric mean over the variants of each "
                        "variant's mean ReferenceModelMSE; the strongest as in the results "
                        "box."])


def plant_claims() -> str:
    """The study's claims and the families' on every plant's shipped board (each board's
    claims table names the cases and how every baseline was tuned)."""
    rows = []
    for plant, folder in PLANT_BOARDS:
        b = SavedBoard(RESULTS / folder)
        rows += [{"plant": plant, **r} for r in study_claims(b) + family_claims(b)]
    return markdown_table(rows, ["plant", "claim", "values", "holds"])


BLOCKS = {"servo fit table": lambda: servo_tables("xl330"), "adaptive table": adaptive_table,
          "bench table": bench_table, "run time": run_time, "gains table": gains_table,
          "margins table": margins_table, "metrics table": metrics_table,
          "results box": results_box, "plants table": plants_table,
          "plant claims": plant_claims, "env options table": env_options_table,
          "variants table": variants_table}
_BLOCK = re.compile(r"(<!-- (?P<name>[a-z ]+):[^>]*-->\n)(?P<body>.*?)(<!-- /(?P=name) -->)",
                    re.S)


def filled(text: str, rank_by_metric: bool = False) -> str:
    """``text`` with every generated block (``<!-- NAME: ... -->`` to ``<!-- /NAME -->``,
    NAME one of :data:`BLOCKS`) written anew from its source (``rank_by_metric``: the results
    box's ranking, :func:`results_box`)."""
    def block(name: str) -> str:
        if name == "results box":
            return results_box(rank_by_metric)
        return BLOCKS[name]()

    return _BLOCK.sub(lambda m: m.group(1) + block(m.group("name")).rstrip("\n") + "\n"
                      + m.group(4), text)


def doc_files() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
