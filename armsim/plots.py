"""Figures of recorded runs and of their metrics (matplotlib, off-screen, written atomically):
the figure beside every video (``armsim.render``). Each takes plain records: one-arm
``Trajectory`` objects, the reference model's output, rows of metrics."""

from __future__ import annotations

import math
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from armsim.io import atomic_savefig
from armsim.metrics import METRIC_UNITS


@contextmanager
def figure(path: Path, rows: int, cols: int = 1, title: str = "", dpi: int = 110,
           top: float = 1.0, **kw):
    """A grid of axes (an array), saved to ``path`` on exit (``top``: the share of the height
    the axes may take, below a legend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, cols, squeeze=False, **kw)
    try:
        yield fig, axes
        for a in axes.ravel():
            a.grid(alpha=0.3)
        if title:
            fig.suptitle(title, fontsize=10)
        fig.tight_layout(rect=(0, 0, 1, top))
        atomic_savefig(fig, path, dpi=dpi)
    finally:
        plt.close(fig)


def _payload_changes(axes, tr) -> None:
    for k in np.nonzero(np.diff(tr.payload_kg))[0]:
        for a in axes:
            a.axvline(tr.time_s[k + 1], color="gray", lw=0.8, ls=":")


def response(path: Path, tr, y_model: np.ndarray, title: str) -> None:
    """Angle, reference and reference model; the errors y - y_model (the one ReferenceModelMSE
    measures, its axis fitted to it) and y - r; voltage and current."""
    with figure(path, 4, title=title, figsize=(8, 9), sharex=True,
                gridspec_kw={"height_ratios": [2, 1.3, 1, 1]}) as (_, ax):
        ax = ax[:, 0]
        t = tr.time_s
        ax[0].plot(t, tr.reference_rad, "k--", lw=1, label="reference")
        ax[0].plot(t, tr.angle_rad, color="tab:blue", lw=2.2, alpha=0.6, label="angle")
        ax[0].plot(t, y_model, color="tab:green", lw=1, label="reference model")
        e = (tr.angle_rad - y_model) * 1e3
        ax[1].plot(t, e, color="tab:green", lw=1, label="angle - reference model")
        ax[1].plot(t, (tr.angle_rad - tr.reference_rad) * 1e3, color="gray", lw=0.8, alpha=0.6,
                   label="angle - reference")
        lim = max(1e-3, 1.5 * float(np.percentile(np.abs(e), 99.5))) if e.size else 1.0
        ax[1].set_ylim(-lim, lim)
        ax[2].plot(t, tr.voltage_v, color="tab:orange")
        ax[3].plot(t, tr.current_a, color="tab:red")
        for a, label in zip(ax, ("angle (rad)", "error (mrad)", "voltage (V)", "current (A)"),
                            strict=True):
            a.set_ylabel(label)
        ax[0].legend(fontsize=8)
        ax[1].legend(fontsize=8)
        ax[3].set_xlabel("time (s)")
        _payload_changes(ax, tr)


def overlay(path: Path, runs: dict, title: str, what: str = "voltage_v") -> None:
    """Several runs of the same reference: ``runs`` label -> (trajectory, model output); the
    angles, their errors to the model, and ``what`` (voltage or current)."""
    units = {"voltage_v": "voltage (V)", "current_a": "current (A)"}
    with figure(path, 3, title=title, figsize=(9, 7.5), sharex=True,
                gridspec_kw={"height_ratios": [2, 1.2, 1]}) as (_, ax):
        ax = ax[:, 0]
        tr0, ym0 = next(iter(runs.values()))
        ax[0].plot(tr0.time_s, tr0.reference_rad, "k--", lw=1, label="reference")
        ax[0].plot(tr0.time_s, ym0, color="gray", lw=1, label="reference model")
        for name, (tr, ym) in runs.items():
            ax[0].plot(tr.time_s, tr.angle_rad, lw=1.4, label=name)
            ax[1].plot(tr.time_s, (tr.angle_rad - ym) * 1e3, lw=0.9)
            ax[2].plot(tr.time_s, getattr(tr, what), lw=0.9)
        ax[0].set_ylabel("angle (rad)")
        ax[1].set_ylabel("angle - model (mrad)")
        ax[2].set_ylabel(units[what])
        ax[2].set_xlabel("time (s)")
        ax[0].legend(fontsize=8)
        _payload_changes(ax, tr0)


def against_payload(path: Path, rows: list[dict], shaded: tuple | None = None) -> None:
    """Step metrics against payload, one line per controller (``shaded``: a training range)."""
    keys = ("RiseTime", "SettlingTime", "Overshoot", "SteadyStateError", "ReferenceModelMSE",
            "PeakCurrent")
    with figure(path, 2, 3, "metrics against payload" + (" (shaded: the study ANN's training "
                                                         "range)" if shaded else ""),
                figsize=(12, 6.5)) as (_, axes):
        for ax, k in zip(axes.ravel(), keys, strict=True):
            for c in dict.fromkeys(r["controller"] for r in rows):
                sel = [r for r in rows if r["controller"] == c]
                ax.plot([r["payload_kg"] for r in sel], [r[k] for r in sel], "o-", label=c)
            if shaded:
                ax.axvspan(*shaded, color="tab:green", alpha=0.08)
            ax.set_title(f"{k} ({METRIC_UNITS[k]})", fontsize=10)
            ax.set_xlabel("payload (kg)")
        axes[0, 0].legend(fontsize=8)


def faults(path: Path, runs: dict, windows: dict, baseline: str = "none") -> None:
    """One panel per scenario (``runs`` scenario -> label -> trajectory): each controller's
    angle over its fault-free run (dotted), the reference, the fault window shaded."""
    with figure(path, len(runs), title="fault scenarios (dotted: the same controller without "
                "the fault; shaded: the fault)", dpi=100, figsize=(9, 2.2 * len(runs) + 0.8),
                sharex=True) as (_, axes):
        for ax, (name, by_c) in zip(axes[:, 0], runs.items(), strict=True):
            first = next(iter(by_c.values()))
            ax.plot(first.time_s, first.reference_rad, "k--", lw=0.9, label="reference")
            for j, (c, tr) in enumerate(by_c.items()):
                if name != baseline:
                    ax.plot(tr.time_s, runs[baseline][c].angle_rad, ":", color=f"C{j}", lw=0.9)
                ax.plot(tr.time_s, tr.angle_rad, color=f"C{j}", lw=1.3, label=c)
            if windows.get(name):
                a, b = windows[name]
                ax.axvspan(a, max(b, a + 0.02), color="tab:red", alpha=0.12)
            ax.set_ylabel("angle (rad)")
            ax.set_title(name, fontsize=10)
        axes[0, 0].legend(fontsize=8, loc="lower right")
        axes[-1, 0].set_xlabel("time (s)")


def bars(path: Path, summary: dict, variants: list[str], panels, title: str) -> None:
    """Grouped bars per metric: x = variants, one bar per controller (its mean), a tick at its
    worst case; ``panels`` (metric, log scale) pairs, six of them."""
    labels = list(summary)
    width, x = 0.8 / max(1, len(labels)), np.arange(len(variants))
    with figure(path, 2, 3, title, dpi=100, top=0.92, figsize=(15, 7.5)) as (fig, axes):
        for ax, (metric, log) in zip(axes.ravel(), panels, strict=True):
            stat = {s: np.array([[summary[lab][v][metric][s] for v in variants]
                                 for lab in labels], float) for s in ("mean", "worst")}
            pos = [v for a in stat.values() for v in a.ravel() if math.isfinite(v) and v > 0]
            floor = (min(pos) / 3 if pos else 1e-12) if log else 0.0
            for j, lab in enumerate(labels):
                mean, worst = (np.maximum(np.nan_to_num(stat[s][j], nan=floor), floor)
                               for s in ("mean", "worst"))
                xs = x - 0.4 + width * (j + 0.5)
                ax.bar(xs, mean - floor, width, bottom=floor, label=lab, color=f"C{j}")
                ax.plot(xs, worst, "_", color="k", ms=10, mew=1.5)
            if log:
                ax.set_yscale("log")
            ax.set_xticks(x, variants, rotation=25, ha="right", fontsize=8)
            ax.set_title(f"{metric} ({METRIC_UNITS[metric]})", fontsize=10)
        handles, names = axes[0, 0].get_legend_handles_labels()
        fig.legend(handles, names, loc="upper center", ncol=len(labels), fontsize=9,
                   bbox_to_anchor=(0.5, 0.965), frameon=False)


def after_a_step(path: Path, panels: dict, window_s: tuple[float, float] = (-0.1, 0.8)) -> None:
    """Angle (with the reference and its model), voltage and current right after the first
    large step; ``panels`` title -> label -> trace dict (time_s, reference_rad, model_rad,
    angle_rad, voltage_v, current_a), one column each."""
    with figure(path, 3, len(panels), "right after a reference step", dpi=100,
                figsize=(6.5 * len(panels), 8), sharex="col") as (_, axes):
        for col, (title, traces) in enumerate(panels.items()):
            first = next(iter(traces.values()))
            t, d = first["time_s"], np.abs(np.diff(first["reference_rad"]))
            big = np.nonzero(d > 0.3)[0]
            k0 = int(big[0] + 1 if big.size else np.argmax(d) + 1)
            sel = (t >= t[k0] + window_s[0]) & (t <= t[k0] + window_s[1])
            ts, ax = t[sel] - t[k0], axes[:, col]
            ax[0].plot(ts, first["reference_rad"][sel], "k--", lw=1, label="reference")
            ax[0].plot(ts, first["model_rad"][sel], color="gray", lw=2, alpha=0.5,
                       label="reference model")
            for j, (label, tr) in enumerate(traces.items()):
                ax[0].plot(ts, tr["angle_rad"][sel], color=f"C{j}", lw=1.2, label=label)
                ax[1].plot(ts, tr["voltage_v"][sel], color=f"C{j}", lw=0.9)
                ax[2].plot(ts, tr["current_a"][sel], color=f"C{j}", lw=0.9)
            ax[0].set_title(f"{title}; step at t = {t[k0]:.2f} s", fontsize=10)
            for a, label in zip(ax, ("angle (rad)", "voltage (V)", "current (A)"), strict=True):
                a.set_ylabel(label)
            ax[2].set_xlabel("time after the step (s)")
        axes[0, 0].legend(fontsize=8)


def curves(path: Path, panels: dict, xlabel: str, ylabel: str = "", log: bool = True,
           dpi: int = 90) -> None:
    """Line plots side by side: ``panels`` title -> label -> (x, y); a log y axis."""
    with figure(path, 1, len(panels), dpi=dpi, figsize=(5 * len(panels), 3.8)) as (_, axes):
        for ax, (title, lines) in zip(axes[0], panels.items(), strict=True):
            for label, (x, y) in lines.items():
                style = "s--" if label.startswith("the study") else "o-" if len(x) < 30 else "-"
                ax.plot(x, y, style, label=label, ms=4)
            if log:
                ax.set_yscale("log")
            ax.set(title=title, xlabel=xlabel, ylabel=ylabel)
            ax.legend(fontsize=8)
