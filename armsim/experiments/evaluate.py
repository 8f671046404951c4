"""Evaluations shared by the eval scripts and the reproduction report: step tracking of several
controllers on the same references, a payload grid, and payload changes during a run."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from armsim.experiments.config import ExperimentConfig
from armsim.experiments.registry import Stacked
from armsim.experiments.run import (
    Result,
    for_controller,
    make_controller,
    measure,
    model_path,
    run_experiment,
)
from armsim.io import atomic_savefig
from armsim.metrics import METRIC_UNITS
from armsim.references import RandomStepsReference, StepReference
from armsim.shards import SHARD_ARMS, ShardedPlant
from armsim.trajectory import Trajectory

TABLE_METRICS = ("RiseTime", "SettlingTime", "SettledFraction", "Overshoot", "SteadyStateError",
                 "IAE", "ISE", "MSE", "ReferenceModelMSE", "HoldOffset", "WrongWayKick",
                 "WrongWayFraction", "PeakVoltage", "VoltageTotalVariation", "PeakCurrent",
                 "RMSCurrent", "TimeAtCurrentLimit", "LimitCycleFraction")
STEP_REFERENCE = StepReference(0.0, 0.5, 0.5)


def random_reference(seed: int = 2024) -> RandomStepsReference:
    """The evaluation's random steps: levels in +-0.7 rad held 1-3 s (seed not used in training)."""
    return RandomStepsReference(seed=seed, low_rad=-0.7, high_rad=0.7, min_hold_s=1.0,
                                max_hold_s=3.0)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def metric_row(result: Result, **labels) -> dict:
    return {**labels, **{k: result.metrics.get(k, math.nan) for k in TABLE_METRICS}}


def compare_on_references(base: ExperimentConfig, controllers: list[str],
                          references: dict[str, tuple], checkpoint: Path | None = None
                          ) -> dict:
    """Run each controller on each named reference ``(reference, duration_s)``. Returns
    ``{reference: {controller: Result}}``."""
    out: dict[str, dict[str, Result]] = {}
    for ref_name, (ref, duration) in references.items():
        out[ref_name] = {}
        for c in controllers:
            cfg = for_controller(base, c, checkpoint, reference=ref,
                                 sim={"duration_s": duration})
            out[ref_name][c] = run_experiment(cfg)
    return out


def plot_overlay(results: dict[str, Result], path: Path, title: str) -> None:
    """Reference, reference model and every controller's angle, with voltages below."""
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True,
                           gridspec_kw={"height_ratios": [2, 1]})
    first = next(iter(results.values()))
    t = first.trajectory.time_s
    ax[0].plot(t, first.trajectory.reference_rad, "k--", lw=1, label="reference")
    ax[0].plot(t, first.model_output_rad, color="gray", lw=1, alpha=0.8, label="reference model")
    for name, res in results.items():
        ax[0].plot(t, res.trajectory.angle_rad, lw=1.4, label=name)
        ax[1].plot(t, res.trajectory.voltage_v, lw=0.9, label=name)
    ax[0].set_ylabel("angle (rad)")
    ax[1].set_ylabel("voltage (V)")
    ax[1].set_xlabel("time (s)")
    ax[0].legend(fontsize=8, loc="best")
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)


def side_by_side_video(results: dict[str, Result], path: Path, fps: float = 30.0,
                       width: int = 640, height: int = 480, live_plot: bool = False) -> int:
    """One MP4, the controllers' arms side by side (left to right in ``results`` order), each
    with its ghost reference and its name (the key, upper case) over its panel; each panel is
    width/len(results) wide."""
    from armsim.render import ArmTrack, render_side_by_side_video

    panels = [(r.plant.model, ArmTrack.from_trajectory(r.trajectory, name.upper()))
              for name, r in results.items()]
    return render_side_by_side_video(panels, path, fps, width, height, live_plot=live_plot)


# -- load robustness ----------------------------------------------------------------------
def payload_grid(base: ExperimentConfig, controllers: list[str], payloads_kg: list[float],
                 checkpoint: Path | None = None, threads: int | None = None,
                 shard_arms: int = SHARD_ARMS) -> list[dict]:
    """Each controller (trained once, at its defaults) on the base's reference, faults and
    payload events at every payload.

    All (controller, payload) arms run side by side in batched plants (``armsim.shards``,
    ``threads`` threads, default the available cores), which give the numbers of separate
    runs (tests/test_plant.py); faults, payload events and a custom MJCF apply to every arm
    as to a single run (tests/test_evaluate.py).
    """
    n = len(payloads_kg)
    cfgs = [for_controller(base, c, checkpoint) for c in controllers]
    arms = [replace(base.arm, payload_kg=float(kg)) for kg in payloads_kg] * len(controllers)
    plant = ShardedPlant(arms, base.motor, base.sensor, base.sim, model_path(base),
                         threads=threads, shard_arms=shard_arms)
    parts = [make_controller(cfg, n) for cfg in cfgs]

    def shard_controller(sl: slice):
        """The controllers of the arms in ``sl`` (arm j * n + i: controller j, payload i)."""
        blocks = [(j, min(sl.stop, (j + 1) * n) - max(sl.start, j * n))
                  for j in range(len(cfgs)) if max(sl.start, j * n) < min(sl.stop, (j + 1) * n)]
        return Stacked([make_controller(cfgs[j], size) for j, size in blocks],
                       [size for _, size in blocks])

    traj = plant.run(shard_controller, base.reference, faults=base.all_faults)
    rows = []
    for j, (c, cfg, part) in enumerate(zip(controllers, cfgs, parts, strict=True)):
        for i, kg in enumerate(payloads_kg):
            _, m = measure(cfg, part, traj.arm(j * n + i))
            rows.append({"controller": c, "payload_kg": float(kg),
                         **{key: m.get(key, math.nan) for key in TABLE_METRICS}})
    return rows


def plot_payload_grid(rows: list[dict], path: Path, train_range: tuple | None = None) -> None:
    plt = _plt()
    keys = ["RiseTime", "SettlingTime", "Overshoot", "SteadyStateError", "ReferenceModelMSE",
            "PeakCurrent"]
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.5))
    for ax, k in zip(axes.ravel(), keys, strict=True):
        for c in dict.fromkeys(r["controller"] for r in rows):
            sel = [r for r in rows if r["controller"] == c]
            ax.plot([r["payload_kg"] for r in sel], [r[k] for r in sel], "o-", label=c)
        if train_range:
            ax.axvspan(*train_range, color="tab:green", alpha=0.08)
        ax.set_title(f"{k} ({METRIC_UNITS[k]})", fontsize=10)
        ax.set_xlabel("payload (kg)")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("metrics against payload (shaded: the ANN's training range)" if train_range
                 else "metrics against payload")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)


def change_response(result: Result | Trajectory, events: list[tuple[float, float]],
                    band_fraction: float = 0.02, band_rad: float | None = None) -> list[dict]:
    """For each payload change: peak deviation from the reference after it, recovery time into
    the band (``band_rad``, else band_fraction of |reference|, at least 1 mrad) and
    steady-state error (mean |e| over the last 10 % of the interval before the next change or
    the end). ``result``: a run's Result or a one-arm Trajectory."""
    tr = getattr(result, "trajectory", result)
    t, e = tr.time_s, tr.reference_rad - tr.angle_rad
    ends = [ev[0] for ev in events[1:]] + [t[-1] + (t[1] - t[0])]
    rows = []
    for (t0, kg), t1 in zip(events, ends, strict=True):
        sel = (t >= t0) & (t < t1)
        ts, es = t[sel], e[sel]
        band = band_rad if band_rad is not None else \
            max(1e-3, band_fraction * float(np.max(np.abs(tr.reference_rad[sel]))))
        outside = np.nonzero(np.abs(es) > band)[0]
        if outside.size == 0:
            recovery = 0.0
        elif outside[-1] == len(es) - 1:
            recovery = math.nan  # never back inside the band before the next change
        else:
            recovery = float(ts[outside[-1] + 1] - t0)
        tail = max(1, len(es) // 10)
        rows.append({"change_at_s": t0, "payload_to_kg": kg,
                     "peak_deviation_rad": float(np.max(np.abs(es))),
                     "recovery_time_s": recovery, "band_rad": band,
                     "steady_state_error_rad": float(np.mean(np.abs(es[-tail:])))})
    return rows


def plot_payload_change(results: dict[str, Result], events, path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    first = next(iter(results.values())).trajectory
    ax[0].plot(first.time_s, first.reference_rad, "k--", lw=1, label="reference")
    for name, res in results.items():
        tr = res.trajectory
        ax[0].plot(tr.time_s, tr.angle_rad, lw=1.3, label=name)
        ax[1].plot(tr.time_s, tr.current_a, lw=0.9, label=name)
    ax[2].plot(first.time_s, first.payload_kg, color="tab:purple")
    for t0, _ in events:
        for a in ax:
            a.axvline(t0, color="gray", ls=":", lw=0.8)
    ax[0].set_ylabel("angle (rad)")
    ax[1].set_ylabel("current (A)")
    ax[2].set_ylabel("payload (kg)")
    ax[2].set_xlabel("time (s)")
    ax[0].legend(fontsize=8)
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle("payload picked up and dropped during the run")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
