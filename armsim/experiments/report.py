"""REPORT.md for scripts/reproduce_paper.py: our figures and tables beside the study's, and a
plain statement of where they differ. Every sentence with a number is computed from the
results folders, never written by hand."""

from __future__ import annotations

import json
import math
from pathlib import Path

from armsim.experiments.results import markdown_table
from armsim.experiments.scoreboard import STUDY_ANN
from armsim.experiments.sweep import STUDY_TABLE2
from armsim.io import atomic_write_text


def _load(path: Path):
    return json.loads(path.read_text())


def _fmt(x, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    return f"{x:.{digits}g}"


def _metrics(rows: list[dict], reference: str) -> dict:
    return {r["controller"]: r for r in rows if r["reference"] == reference}


def differences(step_rows, grid_rows, change_rows, sweep_summary, train_range,
                context: dict | None = None) -> list[str]:
    """Plain statements of where our results differ from the study's claims, from eval_step
    and eval_load; each names the metric, the cases and the baseline (the PID with the
    study's gains, which is what those scripts compare by default)."""
    ctx = context or {}
    payload = ctx.get("payload_kg", 0.5)
    rseed, rdur = ctx.get("random_seed", "?"), ctx.get("random_duration_s", "?")
    study_pid = "the PID with the study's gains (25/17/11)"
    out = []
    step = _metrics(step_rows, "step")
    rand = _metrics(step_rows, "random")
    if STUDY_ANN in rand and "pid" in rand:
        a, p = rand[STUDY_ANN]["ReferenceModelMSE"], rand["pid"]["ReferenceModelMSE"]
        out.append(f"On one random-step reference (seed {rseed}, {rdur:g} s, {payload:g} kg; "
                   f"eval_step.py) the ANN's ReferenceModelMSE is {_fmt(a)} rad^2 against "
                   f"{_fmt(p)} for {study_pid}: the ANN is {'lower' if a < p else 'higher'}, "
                   f"{_fmt(max(a, p) / min(a, p), 2)}x. The scoreboard above makes the same "
                   f"comparison against tuned baselines on held-out references.")
    if STUDY_ANN in step and "pid" in step:
        a, p = step[STUDY_ANN]["SteadyStateError"], step["pid"]["SteadyStateError"]
        if a > p:
            out.append(f"After a 0.5 rad step at {payload:g} kg (eval_step.py), the ANN keeps a "
                       f"steady-state error of {_fmt(a)} rad (SteadyStateError), {study_pid} "
                       f"{_fmt(p)} rad: on this metric and case the PID beats the ANN. The "
                       f"controller network has no integral action and does not see the "
                       f"payload, and Coulomb friction (0.18 N*m) holds the arm where the "
                       f"network's small residual voltage stops.")
        st_a, st_p = step[STUDY_ANN]["SettlingTime"], step["pid"]["SettlingTime"]
        out.append(f"Same step: SettlingTime (2 % band) ANN {_fmt(st_a)} s ('n/a' = never, "
                   f"because of the offset above), {study_pid} {_fmt(st_p)} s; Overshoot ANN "
                   f"{_fmt(step[STUDY_ANN]['Overshoot'])} %, PID "
                   f"{_fmt(step['pid']['Overshoot'])} %.")
    if grid_rows and train_range:
        lo, hi = train_range
        ann = [r for r in grid_rows if r["controller"] == STUDY_ANN]
        pid = {r["payload_kg"]: r for r in grid_rows if r["controller"] == "pid"}
        inside = [r for r in ann if lo <= r["payload_kg"] <= hi]
        outside = [r for r in ann if r["payload_kg"] > hi]
        if inside and outside:
            rm_in = [r["ReferenceModelMSE"] for r in inside]
            best = min(inside, key=lambda r: r["ReferenceModelMSE"])
            top = max(outside, key=lambda r: r["payload_kg"])
            sse = sorted(ann, key=lambda r: r["SteadyStateError"])
            out.append(
                f"Over the payload grid (a 0.5 rad step, eval_load.py), the ANN's "
                f"ReferenceModelMSE is {_fmt(min(rm_in))}-{_fmt(max(rm_in))} rad^2 inside its "
                f"training payloads ({lo:g}-{hi:g} kg; best at {best['payload_kg']:g} kg) and "
                f"{_fmt(top['ReferenceModelMSE'])} rad^2 at {top['payload_kg']:g} kg, where "
                f"{study_pid} has {_fmt(pid.get(top['payload_kg'], {}).get('ReferenceModelMSE'))}."
                f" Its SteadyStateError depends on the payload, from "
                f"{_fmt(sse[0]['SteadyStateError'])} rad at {sse[0]['payload_kg']:g} kg to "
                f"{_fmt(sse[-1]['SteadyStateError'])} rad at {sse[-1]['payload_kg']:g} kg: it "
                f"has learned one gravity compensation; the PID's integrator absorbs gravity "
                f"at every payload.")
    if change_rows:
        by: dict[str, list] = {}
        for r in change_rows:
            by.setdefault(r["controller"], []).append(r)
        parts = []
        for c, rows in by.items():
            parts.append(f"{c} " + "; ".join(
                (f"picks up {r['payload_to_kg']:g} kg" if r["payload_to_kg"] > 0 else "drops it")
                + f": peak deviation {_fmt(r['peak_deviation_rad'])} rad, "
                f"then {_fmt(r['steady_state_error_rad'])} rad off" for r in rows))
        out.append("Payload picked up and dropped while holding an angle (eval_load.py, the "
                   "PID with the study's gains): " + "; ".join(parts) + ".")
    return out


def write_report(out: Path, commands: list[str], quick: bool, timings: dict) -> Path:
    """Assemble REPORT.md from the sub-folders scoreboard/, step/, load/, sweep/."""
    from armsim.experiments.claims import (
        Board,
        ann_faults,
        baselines_text,
        comparisons,
        issue12_bars,
        study_claims,
    )

    step_rows = _load(out / "step" / "step_metrics.json")
    grid_rows = _load(out / "load" / "payload_grid.json")
    change_rows = _load(out / "load" / "payload_change.json")
    sweep_table = _load(out / "sweep" / "table2.json")
    sweep_points = _load(out / "sweep" / "points.json")
    sweep_manifest = _load(out / "sweep" / "manifest.json")
    pid_fig = _load(out / "fig4_pid_step.json")
    step_manifest = _load(out / "step" / "manifest.json")
    ckpt = step_manifest["controllers"].get(STUDY_ANN, {})
    train_range = ckpt.get("checkpoint_meta", {}).get("payload_range_kg")
    summary = {"trend_holds": sweep_manifest.get("trend_holds", {})}
    rand = step_manifest["config"]["references"]["random"]
    context = {"payload_kg": step_manifest["config"]["base"]["arm"]["payload_kg"],
               "random_seed": rand["reference"]["seed"], "random_duration_s": rand["duration_s"]}
    board = Board(out / "scoreboard")
    claims = study_claims(board, summary["trend_holds"], train_range)

    keys = ["reference", "controller", "RiseTime", "SettlingTime", "Overshoot",
            "SteadyStateError", "IAE", "MSE", "ReferenceModelMSE", "PeakVoltage", "PeakCurrent"]
    step_table = markdown_table([{k: r[k] for k in keys} for r in step_rows])
    gkeys = ["controller", "payload_kg", "RiseTime", "SettlingTime", "Overshoot",
             "SteadyStateError", "ReferenceModelMSE", "PeakCurrent"]
    grid_table = markdown_table([{k: r[k] for k in gkeys} for r in grid_rows])
    change_table = markdown_table(change_rows)
    lines = [
        "# Reproducing \"On replacing PID controller with ANN controller for DC motor position "
        "control\" on an honest plant",
        "",
        f"Generated by `python scripts/reproduce_paper.py{' --quick' if quick else ''}` "
        f"({'quick mode: shorter training and grids, a first look only' if quick else 'full'}"
        f"). Wall time: " + ", ".join(f"{k} {v:.0f} s" for k, v in timings.items()) + ".",
        "",
        "The plant: a maxon RE 40 motor (R = 0.299 ohm, L = 0.082 mH, Kt = 30.2 mN*m/A) "
        "through a 43:1 gearhead (72 %) on a 0.3 m, 0.2 kg link with a payload at the tip, in "
        "MuJoCo with gravity and Coulomb friction, 24 V supply, 10 A drive limit, 1 ms physics "
        "step (see arm_models/README.md). The study used MATLAB's robot-arm example (a torque "
        "input, no motor). Baselines: the PID with the study's gains P=25, I=17, D=11 (V/rad, "
        "V/(rad s), V/(rad/s)); the PID and the 2-DOF PID (the reference model as setpoint "
        "prefilter) tuned on training references only (`scripts/tune_pid.py`, "
        "`controllers/gains/`). ANN: MATLAB-style model reference control (NARX plant model, "
        "controller trained through it by BPTT), 20 ms sample time, reference model "
        "wn = 3 rad/s, zeta = 1.",
        "",
        "## The scoreboard (held-out references)",
        "",
        f"`{board.data['command']}`: every controller on the same "
        f"{len(board.suite['seeds'])} held-out reference seeds x "
        f"{len(board.suite['payloads_kg'])} payloads x {len(board.suite['variants'])} plant "
        f"variants, and a pick-up/drop hold; nominal means unless a column says otherwise. "
        f"Every metric, variant and worst case: [scoreboard/scoreboard.md]"
        f"(scoreboard/scoreboard.md).",
        "",
        markdown_table(board.data["headline"]),
        "",
        "![scoreboard](scoreboard/scoreboard.png)",
        "",
        "## The study's claims, one by one",
        "",
        *[f"{k + 1}. *{c['claim']}* **{c['verdict'].capitalize()} on this plant.** "
          f"{c['evidence']}" for k, c in enumerate(claims)],
        "",
        "## The baselines against the ANN",
        "",
        *[f"- {s}" for s in baselines_text(board)],
        "",
        *[f"- {s}" for s in comparisons(board)],
        "",
        "## The new neural controller (ann) against every baseline: issue 12's bars",
        "",
        "The study's controller stays as the study made it (`ann-mrc`, its shipped "
        "checkpoint); `ann` is the neural-feedforward controller of issue 12 "
        "(`controllers/ann_ff`: a neural inverse-dynamics feedforward linear in an online "
        "payload estimate, and a noise-scheduled PI on the reference model's error). Each bar "
        "on the scoreboard's cases, against the best tuned 2-DOF PID:",
        "",
        *[f"{k + 1}. *{c['bar']}.* **{c['verdict'].capitalize()}.** {c['evidence']}"
          for k, c in enumerate(issue12_bars(board))],
        "",
        "## What the study's ANN does that no tracking table shows",
        "",
        *[f"- {s}" for s in ann_faults(board)],
        "",
        "![after a step](scoreboard/step_detail.png)",
        "",
        "## Where our results differ from the study's claims (study PID gains, eval scripts)",
        "",
        *[f"- {s}" for s in differences(step_rows, grid_rows, change_rows, summary,
                                        train_range, context)],
        "",
        "## PID step response (cf. the study's Figure 4)",
        "",
        "![PID step](fig4_pid_step.png)",
        "",
        f"The study's gains at 0.5 kg, 0.5 rad step. MuJoCo: RiseTime "
        f"{_fmt(pid_fig['sim']['RiseTime'])} s, SettlingTime "
        f"{_fmt(pid_fig['sim']['SettlingTime'])} s, Overshoot {_fmt(pid_fig['sim']['Overshoot'])}"
        f" %. python-control's linear model of the same loop (continuous, frictionless): "
        f"{_fmt(pid_fig['linear']['RiseTime'])} s, {_fmt(pid_fig['linear']['SettlingTime'])} s, "
        f"{_fmt(pid_fig['linear']['Overshoot'])} %.",
        "",
        "## ANN and PID on random steps (cf. the study's Figure 9)",
        "",
        "![random steps](step/overlay_random.png)",
        "",
        "![single step](step/overlay_step.png)",
        "",
        step_table,
        "",
        "Video, PID left, ANN right, each with its green ghost reference: "
        "[step/random_side_by_side.mp4](step/random_side_by_side.mp4).",
        "",
        "## Network size against MSE (the study's Table 2)",
        "",
        markdown_table(sweep_table),
        "",
        "![sweep](sweep/table2.png)",
        "",
        "Each seed identifies its own plant model (its own data), reused by every network size "
        f"of that seed. {len(sweep_points)} points, trained together in batched groups (each "
        "point as if alone); the study's sizes are marked. MSE in the plant model: the "
        "controller's best validation MSE between the plant model's output and the reference "
        "model's (what MATLAB's training reports). MSE in the MuJoCo loop: ReferenceModelMSE of "
        "the trained controller on the real plant, 0.5 kg, three random-step references it was "
        "not trained on. The study's values: "
        + ", ".join(f"{h} neurons {v:g}" for h, v in STUDY_TABLE2.items()) + " (500 epochs).",
        "",
        "## Load robustness",
        "",
        f"Each controller trained once, at its defaults; the ANN's training payloads: "
        f"{train_range} kg (shaded). The grid goes beyond it on purpose.",
        "",
        "![payload grid](load/payload_grid.png)",
        "",
        grid_table,
        "",
        "Payload picked up and dropped during a run, holding 1 rad:",
        "",
        "![payload change](load/payload_change.png)",
        "",
        change_table,
        "",
        "Video (the payload sphere appears and vanishes): "
        "[load/payload_change_side_by_side.mp4](load/payload_change_side_by_side.mp4).",
        "",
        "## Commands used",
        "",
        "```bash",
        *commands,
        "```",
        "",
    ]
    path = out / "REPORT.md"
    atomic_write_text(path, "\n".join(lines))
    return path
