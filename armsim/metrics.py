"""Tracking metrics from a recorded trajectory.

Step metrics use python-control's ``step_info`` on the recorded data (RiseTime 10-90 %,
SettlingTime into a 2 % band, Overshoot in %), measured relative to the *reference* target of
each step, so a steady-state error shows as such. For a reference with several steps the step
metrics are the median over the steps (robust to tiny steps, whose relative overshoot is
large), ignoring steps that never reach 90 % or never settle before the next step (NaN for
those); ``Steps`` counts the steps and ``StepsSettled`` those that settled.
"""

from __future__ import annotations

import math
import warnings

import control as ct
import numpy as np

METRIC_UNITS = {
    "RiseTime": "s", "SettlingTime": "s", "Overshoot": "%", "SteadyStateError": "rad",
    "IAE": "rad*s", "ISE": "rad^2*s", "MSE": "rad^2", "ReferenceModelMSE": "rad^2",
    "PeakVoltage": "V", "PeakCurrent": "A",
}


def step_segments(t: np.ndarray, r: np.ndarray, min_step_rad: float = 1e-6) -> list[tuple]:
    """(start index, end index, initial, final) of every jump of a piecewise-constant r."""
    jumps = np.nonzero(np.abs(np.diff(r)) > min_step_rad)[0] + 1
    bounds = list(jumps) + [len(r)]
    return [(int(a), int(b), float(r[a - 1]), float(r[a])) for a, b in zip(bounds[:-1],
                                                                         bounds[1:],
                                                                         strict=True)]


def _one_step(t: np.ndarray, y: np.ndarray, initial: float, final: float) -> dict:
    amp = final - initial
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            info = ct.step_info(y - initial, timepts=t - t[0], final_output=amp,
                                SettlingTimeThreshold=0.02, RiseTimeLimits=(0.1, 0.9))
            rise, settle, over = info["RiseTime"], info["SettlingTime"], info["Overshoot"]
        except IndexError:  # never reached 10 % or 90 % of the step
            rise = settle = math.nan
            y_os = np.max(np.sign(amp) * (y - initial))
            over = max(0.0, 100.0 * (y_os - abs(amp)) / abs(amp))
    tail = max(1, len(y) // 10)
    sse = float(np.mean(np.abs(final - y[-tail:])))
    return {"RiseTime": rise, "SettlingTime": settle, "Overshoot": over, "SteadyStateError": sse}


def tracking_metrics(t: np.ndarray, r: np.ndarray, y: np.ndarray, v: np.ndarray | None = None,
                     i: np.ndarray | None = None, y_model: np.ndarray | None = None) -> dict:
    """All metrics of one run; see ``METRIC_UNITS``.

    Args:
        t, r, y: time (s), reference and angle (rad), sampled evenly.
        v, i: voltage (V) and current (A) for the peaks.
        y_model: reference-model output (rad) on the same times, for ReferenceModelMSE.
    """
    t, r, y = (np.asarray(a, dtype=float) for a in (t, r, y))
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    e = r - y
    out = {"RiseTime": math.nan, "SettlingTime": math.nan, "Overshoot": math.nan,
           "SteadyStateError": float(np.mean(np.abs(e[-max(1, len(e) // 10):])))}
    segs = step_segments(t, r)
    if segs:
        per = [_one_step(t[a:b], y[a:b], r0, r1) for a, b, r0, r1 in segs if b - a > 2]
        for key in ("RiseTime", "SettlingTime", "Overshoot", "SteadyStateError"):
            vals = [p[key] for p in per]
            vals = [v for v in vals if not math.isnan(v)]
            out[key] = float(np.median(vals)) if vals else math.nan
        out["Steps"] = len(per)
        out["StepsSettled"] = sum(not math.isnan(p["SettlingTime"]) for p in per)
    out["IAE"] = float(np.sum(np.abs(e)) * dt)
    out["ISE"] = float(np.sum(e**2) * dt)
    out["MSE"] = float(np.mean(e**2))
    if y_model is not None:
        out["ReferenceModelMSE"] = float(np.mean((np.asarray(y_model) - y) ** 2))
    if v is not None:
        out["PeakVoltage"] = float(np.max(np.abs(v)))
    if i is not None:
        out["PeakCurrent"] = float(np.max(np.abs(i)))
    return out


def format_table(rows: dict[str, dict], keys: list[str] | None = None) -> str:
    """A markdown table: one column per run (name -> metrics), one row per metric."""
    names = list(rows)
    keys = keys or [k for k in METRIC_UNITS if any(k in m for m in rows.values())]
    lines = ["| metric | unit | " + " | ".join(names) + " |",
             "|---|---|" + "---:|" * len(names)]
    for k in keys:
        cells = [format_cell(rows[n].get(k, math.nan)) for n in names]
        lines.append(f"| {k} | {METRIC_UNITS.get(k, '')} | " + " | ".join(cells) + " |")
    if any("n/a" in line for line in lines[2:]):
        lines.append("\nn/a: not reached (RiseTime: never 90 % of the step; SettlingTime: never "
                     "inside the 2 % band to the end of the step)")
    return "\n".join(lines)


def format_cell(v) -> str:
    """A table cell: floats to 4 significant digits, NaN and None as 'n/a'."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    return f"{v:.4g}" if isinstance(v, float) else str(v)
