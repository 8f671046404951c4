"""Fault-scenario evaluation: how each controller rides through each plant fault.

Every scenario is one run per controller on the same reference (from rest hanging down, a
step to the target at ``step_time_s``, then a hold) with one set of ``armsim.faults``; the
scenario ``none`` is each controller's fault-free run, the baseline the others are measured
against. Used by ``scripts/eval_faults.py``.

Per controller and scenario (:func:`fault_response`):

* ``peak_deviation_rad``: the largest |angle - the same controller's fault-free angle| from
  the fault's start on: what the fault did to the motion.
* ``recovery_time_s``: from the fault's start until that deviation enters the band
  (``band_fraction`` of the target, at least 1 mrad) for good; NaN if still outside at the
  end. Measured against the controller's own fault-free run, not the reference, so a
  controller with a steady-state error of its own (the ANN has no integrator) is judged on
  what the fault changed.
* ``steady_state_error_rad``: mean |reference - angle| over the last 10 % of the run.
* ``rides_through``: recovered, and the steady-state error within the band of the
  fault-free run's.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from armsim.experiments.config import ExperimentConfig
from armsim.experiments.run import Result, for_controller, run_experiment
from armsim.faults import (
    EncoderDropout,
    Faults,
    PayloadChange,
    SensorNoise,
    SupplySag,
    TorqueImpulse,
)
from armsim.io import atomic_savefig

BASELINE = "none"
RESPONSE_KEYS = ("peak_deviation_rad", "recovery_time_s", "band_rad", "steady_state_error_rad",
                 "rides_through")


def default_scenarios(step_time_s: float = 1.0, duration_s: float = 10.0) -> dict[str, Faults]:
    """One scenario per fault, timed against the step (during the move) or the hold.

    The sensor faults and the sag start with the step, when they matter most (at rest the
    holding voltage is below 1 V and a held reading changes nothing; while moving, the drive's
    10 A limit already holds the voltage near R I + Ke N w, about 3-8 V, so the sag goes to
    2 V); the push and the payload change come in the hold, at 60 % of the run.
    """
    t0, t_hold = step_time_s, 0.6 * duration_s
    return {
        BASELINE: Faults(),
        "sensor_noise": Faults((SensorNoise(t0, min(3.0, duration_s - t0), 0.01),)),
        "encoder_dropout": Faults((EncoderDropout(t0 + 0.2, 0.2),)),
        "supply_sag": Faults((SupplySag(t0, 1.0, 2.0),)),
        "torque_impulse": Faults((TorqueImpulse(t_hold, 0.05, 5.0),)),
        "payload_change": Faults((PayloadChange(t_hold, 1.5),)),
    }


def scenario_name(faults: Faults) -> str:
    return "+".join(e.kind for e in faults.events) or BASELINE


def fault_response(result: Result, baseline: Result, start_s: float,
                   band_fraction: float = 0.02) -> dict:
    """The metrics of the module docstring for one run against its fault-free baseline."""
    tr, base = result.trajectory, baseline.trajectory
    t, r, y = tr.time_s, tr.reference_rad, tr.angle_rad
    dt = float(t[1] - t[0])
    after = t >= start_s - 1e-9
    band = max(1e-3, band_fraction * float(np.max(np.abs(r[after]))))
    deviation = np.abs(y[after] - base.angle_rad[after])
    outside = np.nonzero(deviation > band)[0]
    ta = t[after]
    if outside.size == 0:
        recovery = 0.0
    elif outside[-1] == ta.size - 1:
        recovery = math.nan
    else:
        recovery = float(ta[outside[-1]] + dt - start_s)
    tail = max(1, len(t) // 10)
    sse = float(np.mean(np.abs(r[-tail:] - y[-tail:])))
    sse_base = float(np.mean(np.abs(r[-tail:] - base.angle_rad[-tail:])))
    return {"peak_deviation_rad": float(np.max(deviation)),
            "recovery_time_s": recovery, "band_rad": band, "steady_state_error_rad": sse,
            "rides_through": bool(math.isfinite(recovery) and sse <= sse_base + band)}


def run_fault_scenarios(base: ExperimentConfig, controllers: list[str],
                        scenarios: dict[str, Faults], checkpoint=None
                        ) -> dict[str, dict[str, Result]]:
    """``{scenario: {controller: Result}}``; the baseline scenario is always run first. The
    scenario's faults come on top of any in ``base.faults``."""
    scenarios = {BASELINE: Faults(), **scenarios}
    out: dict[str, dict[str, Result]] = {}
    for name, faults in scenarios.items():
        out[name] = {}
        for c in controllers:
            cfg = for_controller(base, c, checkpoint, faults=base.faults + faults.events)
            out[name][c] = run_experiment(cfg)
    return out


def response_rows(results: dict[str, dict[str, Result]], scenarios: dict[str, Faults],
                  step_time_s: float, band_fraction: float = 0.02) -> list[dict]:
    """One row per scenario and controller (see the module docstring)."""
    rows = []
    for name, by_c in results.items():
        faults = scenarios.get(name, Faults())
        window = faults.window()
        start, end = window if window else (step_time_s, step_time_s)
        for c, res in by_c.items():
            rows.append({"scenario": name, "controller": c, "fault_start_s": start,
                         "fault_end_s": end,
                         **fault_response(res, results[BASELINE][c], start, band_fraction)})
    return rows


def plot_fault_scenarios(results: dict[str, dict[str, Result]], scenarios: dict[str, Faults],
                         path: Path) -> None:
    """One panel per scenario: each controller's angle (solid) over its fault-free run
    (dotted), the reference (black dashed), the fault window shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(results)
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.2 * len(names) + 0.8), sharex=True,
                             squeeze=False)
    colors = dict(zip(results[BASELINE], ("tab:blue", "tab:orange", "tab:green", "tab:red"),
                      strict=False))
    for ax, name in zip(axes[:, 0], names, strict=True):
        first = next(iter(results[name].values())).trajectory
        ax.plot(first.time_s, first.reference_rad, "k--", lw=0.9, label="reference")
        for c, res in results[name].items():
            tr, bt = res.trajectory, results[BASELINE][c].trajectory
            if name != BASELINE:
                ax.plot(bt.time_s, bt.angle_rad, ":", color=colors.get(c), lw=0.9)
            ax.plot(tr.time_s, tr.angle_rad, color=colors.get(c), lw=1.3, label=c)
        window = scenarios.get(name, Faults()).window()
        if window:
            a, b = window
            ax.axvspan(a, max(b, a + 0.02), color="tab:red", alpha=0.12)
        ax.set_ylabel("angle (rad)")
        ax.set_title(name, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="lower right")
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle("fault scenarios (dotted: the same controller without the fault; shaded: the "
                 "fault)", fontsize=10)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=100)
    plt.close(fig)
