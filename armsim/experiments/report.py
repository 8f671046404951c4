"""REPORT.md of ``armsim reproduce``: our tables and figures beside the study's, and the claims
table; every number read from the results folders, never written by hand."""

from __future__ import annotations

import json
from pathlib import Path

from armsim.experiments.claims import Board, bars, claims_markdown, family_claims, study_claims
from armsim.experiments.sweep import STUDY_TABLE2
from armsim.io import atomic_write_text
from armsim.results import markdown_table

HEADLINE = ("controller", "ReferenceModelMSE (rad^2)", "x best (MSE)", "x best (RMS)",
            "worst case, any variant (rad^2)", "HoldOffset (rad)", "WrongWayKick, worst (rad)",
            "PeakCurrent (A)")


def _load(path: Path):
    return json.loads(path.read_text())


def write_report(out: Path, commands: list[str], quick: bool, timings: dict) -> Path:
    """REPORT.md from the sub-folders scoreboard/, step/, load/, sweep/ and the PID figure."""
    board = Board(out / "scoreboard")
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
