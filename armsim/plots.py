"""Figures of recorded runs and of their metrics (matplotlib, off-screen, written atomically):
the figure beside every video (``armsim.render``). Each takes plain records: one-arm
``Trajectory`` objects, the reference model's output, rows of metrics.

Every controller has one look in every figure (:func:`styles`): a colour and a line style
(a hatch for bars past the twenty-third) from its place among the shipped names
(:func:`set_names`, called by the experiment layer with the registry's names), a plug-in's
from a hash of its label; ``c:NAME`` takes NAME's colour, dotted. Legends lie outside the
axes; an axis whose values span more than two decades is logarithmic (:func:`log_if_wide`)."""

from __future__ import annotations

import math
import zlib
from collections.abc import Iterable, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from armsim.io import atomic_savefig
from armsim.metrics import METRIC_UNITS

COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
           "#7f7f7f", "#bcbd22", "#17becf",  # matplotlib's tab10, then 16 hues apart from it
           "#000075", "#800000", "#469990", "#9acd32", "#f032e6", "#d4a017", "#4b0082",
           "#a0522d", "#2f4f4f", "#ff4500", "#808000", "#c71585", "#006400", "#6a5acd",
           "#b8860b", "#bc8f8f")
LINES = ("-", "--", "-.", (0, (1, 1)))
HATCHES = ("", "//", "..", "xx")
COMPILED = "c:"
DECADES = 2.0  # an axis spanning more than this many decades is logarithmic


@dataclass(frozen=True)
class Style:
    """A controller's look: a colour, a line style, and for bars a hatch."""

    color: str
    ls: object
    hatch: str

    def line(self) -> dict:
        """Keyword arguments for ``Axes.plot``."""
        return {"color": self.color, "ls": self.ls}

    def bar(self) -> dict:
        """Keyword arguments for ``Axes.bar``."""
        return {"color": self.color, "hatch": self.hatch, "edgecolor": "white", "lw": 0}


N_STYLES = len(COLOURS) * len(LINES)
_SHIPPED: list[str] = []


def set_names(names: Iterable[str]) -> None:
    """The shipped controller names, in a fixed order: name k gets style k."""
    _SHIPPED[:] = list(dict.fromkeys(names))


def _style(k: int) -> Style:
    """Style k: the first len(COLOURS) (26) differ in colour, and neighbours in line style
    too; k and k + 23 share a colour, never a line style (or a hatch)."""
    k %= N_STYLES
    turn = k // len(COLOURS)
    j = k % len(COLOURS)
    return Style(COLOURS[j], LINES[(j + turn) % len(LINES)], HATCHES[turn])


def styles(labels: Sequence[str]) -> dict[str, Style]:
    """A distinct style for each label of one figure: a shipped name's own; ``c:NAME``
    NAME's colour, dotted; any other label (a plug-in) the first free style from a hash of
    its text, so it keeps its look wherever it meets no other plug-in of the same hash."""
    out, taken = {}, set()
    for lab in labels:
        if lab in _SHIPPED:
            out[lab] = _style(_SHIPPED.index(lab))
        elif lab.startswith(COMPILED) and lab[len(COMPILED):] in _SHIPPED:
            s = _style(_SHIPPED.index(lab[len(COMPILED):]))
            out[lab] = Style(s.color, ":", "oo")
        else:
            continue
        taken.add((out[lab].color, str(out[lab].ls)))
    reserved = set(range(len(_SHIPPED))) if len(_SHIPPED) < N_STYLES else set()
    for lab in labels:
        if lab in out:
            continue
        k = zlib.crc32(lab.encode()) % N_STYLES
        for _ in range(N_STYLES):
            s = _style(k)
            if k not in reserved and (s.color, str(s.ls)) not in taken:
                break
            k = (k + 1) % N_STYLES
        out[lab] = _style(k)
        taken.add((out[lab].color, str(out[lab].ls)))
    return out


def log_if_wide(ax, values, axis: str = "y") -> bool:
    """Make ``ax``'s axis logarithmic when its positive finite ``values`` span more than
    ``DECADES`` decades (symmetric-logarithmic, linear below the smallest, where some values
    are zero, so that they stay in sight); returns whether it did."""
    v = np.asarray(list(values) if not isinstance(values, np.ndarray) else values, float)
    v = v[np.isfinite(v)]
    pos = v[v > 0]
    wide = pos.size > 1 and math.log10(pos.max() / pos.min()) > DECADES
    if wide:
        scale = ax.set_yscale if axis == "y" else ax.set_xscale
        if np.any(v == 0):
            scale("symlog", linthresh=10.0 ** math.floor(math.log10(pos.min())))
        else:
            scale("log")
    return wide


def legend_outside(ax, **kw) -> None:
    """The axes' legend to the right of it, outside the data."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                  fontsize=8, frameon=False, **kw)


def figure_legend(fig, ax) -> None:
    """``ax``'s legend entries as one legend right of the whole grid (a tall legend beside
    one panel would push the rows apart)."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.0, 0.95),
                   fontsize=8, frameon=False)


@contextmanager
def figure(path: Path, rows: int, cols: int = 1, title: str = "", dpi: int = 110,
           top: float = 1.0, **kw):
    """A grid of axes (an array), saved to ``path`` on exit (``top``: the share of the height
    the axes may take, below a legend); the saved area grows to hold legends outside."""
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
        atomic_savefig(fig, path, dpi=dpi, bbox_inches="tight")
    finally:
        plt.close(fig)


def events(axes, tr, faults: Sequence = ()) -> None:
    """Labelled event lines: each payload change (a dotted line, its new payload written at
    the top of the first axes) and each fault window (shaded, its kind written)."""
    import matplotlib.transforms as mtransforms

    top = axes[0]
    where = mtransforms.blended_transform_factory(top.transData, top.transAxes)
    for k in np.nonzero(np.diff(tr.payload_kg))[0]:
        t = tr.time_s[k + 1]
        for a in axes:
            a.axvline(t, color="gray", lw=0.8, ls=":")
        top.text(t, 1.01, f"payload {tr.payload_kg[k + 1]:g} kg", transform=where,
                 fontsize=7, color="dimgray", ha="center", va="bottom")
    for start, end, label in faults:
        for a in axes:
            a.axvspan(start, max(end, start + 0.02), color="tab:red", alpha=0.10)
        top.text(start, 1.01, label, transform=where, fontsize=7, color="tab:red",
                 ha="left", va="bottom")


def response(path: Path, tr, y_model: np.ndarray, title: str, faults: Sequence = ()) -> None:
    """Angle, reference and reference model; the errors y - y_model (the one ReferenceModelMSE
    measures, its axis fitted to it) and y - r; voltage and current; ``faults`` (start_s,
    end_s, label) shaded and labelled, as payload changes are."""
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
        legend_outside(ax[0])
        legend_outside(ax[1])
        ax[3].set_xlabel("time (s)")
        events(ax, tr, faults)


def overlay(path: Path, runs: dict, title: str, what: str = "voltage_v") -> None:
    """Several runs of the same reference: ``runs`` label -> (trajectory, model output); the
    angles, their errors to the model (their magnitudes on a log axis when the runs' errors
    span more than two decades), and ``what`` (voltage or current)."""
    units = {"voltage_v": "voltage (V)", "current_a": "current (A)"}
    look = styles(list(runs))
    with figure(path, 3, title=title, figsize=(9, 7.5), sharex=True,
                gridspec_kw={"height_ratios": [2, 1.2, 1]}) as (_, ax):
        ax = ax[:, 0]
        tr0, ym0 = next(iter(runs.values()))
        ax[0].plot(tr0.time_s, tr0.reference_rad, "k--", lw=1, label="reference")
        ax[0].plot(tr0.time_s, ym0, color="gray", lw=2, alpha=0.4, label="reference model")
        err = {k: (tr.angle_rad - ym) * 1e3 for k, (tr, ym) in runs.items()}
        rms = [float(np.sqrt(np.mean(e ** 2))) for e in err.values() if e.size]
        log = log_if_wide(ax[1], rms)
        for name, (tr, _) in runs.items():
            ax[0].plot(tr.time_s, tr.angle_rad, lw=1.4, label=name, **look[name].line())
            e = np.maximum(np.abs(err[name]), 1e-9) if log else err[name]
            ax[1].plot(tr.time_s, e, lw=0.9, **look[name].line())
            ax[2].plot(tr.time_s, getattr(tr, what), lw=0.9, **look[name].line())
        ax[0].set_ylabel("angle (rad)")
        ax[1].set_ylabel("|angle - model| (mrad)" if log else "angle - model (mrad)")
        if log:
            ax[1].set_ylim(bottom=max(1e-6, min(rms) / 100))
        ax[2].set_ylabel(units[what])
        ax[2].set_xlabel("time (s)")
        legend_outside(ax[0])
        events(ax, tr0)


def against_payload(path: Path, rows: list[dict], shaded: tuple | None = None) -> None:
    """Step metrics against payload, one line per controller (``shaded``: a training range);
    a panel whose values span more than two decades on a log axis."""
    keys = ("RiseTime", "SettlingTime", "Overshoot", "SteadyStateError", "ReferenceModelMSE",
            "PeakCurrent")
    labels = list(dict.fromkeys(r["controller"] for r in rows))
    look = styles(labels)
    with figure(path, 2, 3, "metrics against payload" + (" (shaded: the study ANN's training "
                                                         "range)" if shaded else ""),
                figsize=(13, 6.5)) as (fig, axes):
        for ax, k in zip(axes.ravel(), keys, strict=True):
            for c in labels:
                sel = [r for r in rows if r["controller"] == c]
                ax.plot([r["payload_kg"] for r in sel], [r[k] for r in sel], marker="o",
                        ms=4, label=c, **look[c].line())
            log_if_wide(ax, [r[k] for r in rows])
            if shaded:
                ax.axvspan(*shaded, color="tab:green", alpha=0.08)
            ax.set_title(f"{k} ({METRIC_UNITS[k]})", fontsize=10)
            ax.set_xlabel("payload (kg)")
        figure_legend(fig, axes[0, 0])


def faults(path: Path, runs: dict, windows: dict, baseline: str = "none") -> None:
    """One panel per scenario (``runs`` scenario -> label -> trajectory): each controller's
    angle over its fault-free run (dotted), the reference, the fault window shaded and
    labelled."""
    look = styles(list(dict.fromkeys(c for by_c in runs.values() for c in by_c)))
    with figure(path, len(runs), title="fault scenarios (dotted: the same controller "
                "without the fault; shaded: the fault)", dpi=100,
                figsize=(9, 2.2 * len(runs) + 0.8), sharex=True) as (_, axes):
        for ax, (name, by_c) in zip(axes[:, 0], runs.items(), strict=True):
            first = next(iter(by_c.values()))
            ax.plot(first.time_s, first.reference_rad, "k--", lw=0.9, label="reference")
            for c, tr in by_c.items():
                if name != baseline:
                    ax.plot(tr.time_s, runs[baseline][c].angle_rad, color=look[c].color,
                            ls=":", lw=0.7, alpha=0.7)
                ax.plot(tr.time_s, tr.angle_rad, lw=1.3, label=c, **look[c].line())
            when = ""
            if windows.get(name):
                a, b = windows[name]
                ax.axvspan(a, max(b, a + 0.02), color="tab:red", alpha=0.12)
                when = f": {a:g} s" if b <= a else f": {a:g}-{b:g} s (shaded)"
            ax.set_ylabel("angle (rad)")
            ax.set_title(name.replace("_", " ") + when, fontsize=10)
        legend_outside(axes[0, 0])
        axes[-1, 0].set_xlabel("time (s)")


def bars(path: Path, summary: dict, variants: list[str], panels, title: str) -> None:
    """Grouped bars per metric: x = variants, one bar per controller (its mean), a tick at its
    worst case; ``panels`` (metric, log scale) pairs, six of them; the legend right of the
    panels, in one column."""
    labels = list(summary)
    look = styles(labels)
    width, x = 0.8 / max(1, len(labels)), np.arange(len(variants))
    with figure(path, 2, 3, title, dpi=100, figsize=(16, 7.5)) as (fig, axes):
        for ax, (metric, log) in zip(axes.ravel(), panels, strict=True):
            stat = {s: np.array([[summary[lab][v][metric][s] for v in variants]
                                 for lab in labels], float) for s in ("mean", "worst")}
            pos = [v for a in stat.values() for v in a.ravel() if math.isfinite(v) and v > 0]
            floor = (min(pos) / 3 if pos else 1e-12) if log else 0.0
            for j, lab in enumerate(labels):
                mean, worst = (np.maximum(np.nan_to_num(stat[s][j], nan=floor), floor)
                               for s in ("mean", "worst"))
                xs = x - 0.4 + width * (j + 0.5)
                ax.bar(xs, mean - floor, width, bottom=floor, label=lab, **look[lab].bar())
                ax.plot(xs, worst, "_", color="k", ms=10, mew=1.5)
            if log:
                ax.set_yscale("log")
            ax.set_xticks(x, variants, rotation=25, ha="right", fontsize=8)
            ax.set_title(f"{metric} ({METRIC_UNITS[metric]})", fontsize=10)
        handles, names = axes[0, 0].get_legend_handles_labels()
        fig.legend(handles, names, loc="upper left", bbox_to_anchor=(1.0, 0.95), fontsize=9,
                   frameon=False)


def after_a_step(path: Path, panels: dict, window_s: tuple[float, float] = (-0.1, 0.8)) -> None:
    """Angle (with the reference and its model), voltage and current right after the first
    large step; ``panels`` title -> label -> trace dict (time_s, reference_rad, model_rad,
    angle_rad, voltage_v, current_a), one column each."""
    look = styles(list(dict.fromkeys(lab for p in panels.values() for lab in p)))
    with figure(path, 3, len(panels), "right after a reference step", dpi=100,
                figsize=(6.5 * len(panels), 8), sharex="col") as (fig, axes):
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
            for label, tr in traces.items():
                ax[0].plot(ts, tr["angle_rad"][sel], lw=1.2, label=label, **look[label].line())
                ax[1].plot(ts, tr["voltage_v"][sel], lw=0.9, **look[label].line())
                ax[2].plot(ts, tr["current_a"][sel], lw=0.9, **look[label].line())
            ax[0].set_title(f"{title}; step at t = {t[k0]:.2f} s", fontsize=10)
            for a, label in zip(ax, ("angle (rad)", "voltage (V)", "current (A)"), strict=True):
                a.set_ylabel(label)
            ax[2].set_xlabel("time after the step (s)")
        figure_legend(fig, axes[0, 0])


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
            legend_outside(ax)
