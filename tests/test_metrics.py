"""armsim.metrics on synthetic signals with known answers: every metric, old and new."""

from __future__ import annotations

import math

import numpy as np
import pytest

from armsim.metrics import (
    LIMIT_CYCLE_MIN_AMPLITUDE_RAD,
    METRIC_DESCRIPTIONS,
    METRIC_UNITS,
    detect_limit_cycle,
    format_table,
    tracking_metrics,
)
from armsim.reference_model import ReferenceModel

DT = 1e-3  # s


def times(duration_s: float, dt: float = DT) -> np.ndarray:
    return np.arange(int(round(duration_s / dt)) + 1) * dt


def levels(t: np.ndarray, switch_s: list[float], values: list[float]) -> np.ndarray:
    """Piecewise-constant reference: values[k] from switch_s[k] (switch_s[0] = 0)."""
    k = np.searchsorted(np.asarray(switch_s), t + 1e-9, side="right") - 1
    return np.asarray(values, dtype=float)[k]


def first_order(t: np.ndarray, r: np.ndarray, taus: list[float]) -> np.ndarray:
    """Each step answered by r0 + (r1 - r0) (1 - exp(-(t - ts) / tau)) (exactly r0 at ts)."""
    y = np.full_like(r, r[0])
    jumps = np.nonzero(np.diff(r))[0] + 1
    for j, (a, tau) in enumerate(zip(jumps, taus, strict=True)):
        b = jumps[j + 1] if j + 1 < len(jumps) else len(r)
        y[a:b] = y[a - 1] + (r[a] - y[a - 1]) * (1 - np.exp(-(t[a:b] - t[a]) / tau))
    return y


# -- step metrics -----------------------------------------------------------------------------
def test_first_order_rise_and_settling_time():
    tau = 0.1
    t = times(4.0)
    r = levels(t, [0, 0.5], [0.0, 0.5])
    m = tracking_metrics(t, r, first_order(t, r, [tau]))
    assert m["Steps"] == 1 and m["StepsSettled"] == 1 and m["SettledFraction"] == 1.0
    assert m["RiseTime"] == pytest.approx(tau * math.log(9), abs=DT)
    assert m["SettlingTime"] == pytest.approx(tau * math.log(50), abs=DT)
    assert m["Overshoot"] == 0.0
    assert m["SteadyStateError"] < 1e-9


def test_second_order_overshoot():
    zeta, wn = 0.3, 10.0
    t = times(4.0)
    r = levels(t, [0, 0.5], [0.0, 0.8])
    s = np.clip(t - 0.5, 0, None)
    wd = wn * math.sqrt(1 - zeta**2)
    unit = 1 - np.exp(-zeta * wn * s) / math.sqrt(1 - zeta**2) * np.sin(wd * s + math.acos(zeta))
    m = tracking_metrics(t, r, 0.8 * unit)
    want = 100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))  # 37.2 %
    assert m["Overshoot"] == pytest.approx(want, abs=0.01)
    assert m["StepsSettled"] == 1


def test_steady_state_error_of_a_constant_offset():
    t = times(3.0)
    r = levels(t, [0, 0.5], [0.0, 0.4])
    y = first_order(t, r, [0.05]) - 0.01 * (t >= 0.5)
    assert tracking_metrics(t, r, y)["SteadyStateError"] == pytest.approx(0.01, rel=1e-6)
    # no steps: over the last 10 % of the run
    flat = np.full_like(t, 0.3)
    y = flat.copy()
    y[-200:] += 0.004  # 200 of the last 10 % (300 samples)
    y[:1000] -= 0.05  # earlier: does not count
    assert tracking_metrics(t, flat, y)["SteadyStateError"] == pytest.approx(
        0.004 * 200 / 300, rel=1e-9)


def test_error_integrals_of_a_known_error():
    a, f = 0.02, 5.0
    t = times(2.0)[:-1]  # 2000 samples: exactly 10 periods
    r = np.zeros_like(t)
    y = a * np.sin(2 * np.pi * f * t)
    m = tracking_metrics(t, r, y)
    n = len(t)
    assert m["MSE"] == pytest.approx(a**2 / 2, rel=1e-9)
    assert m["ISE"] == pytest.approx(a**2 / 2 * n * DT, rel=1e-9)
    assert m["IAE"] == pytest.approx(2 * a / math.pi * n * DT, rel=1e-4)
    const = tracking_metrics(t, r, np.full_like(t, -0.03))
    assert const["IAE"] == pytest.approx(0.03 * n * DT, rel=1e-9)
    assert const["ISE"] == pytest.approx(0.03**2 * n * DT, rel=1e-9)
    assert const["MSE"] == pytest.approx(0.03**2, rel=1e-9)


def test_reference_model_mse():
    t = times(2.0)
    r = levels(t, [0, 0.5], [0.0, 0.5])
    ym = ReferenceModel().simulate(r, DT)
    m = tracking_metrics(t, r, ym + 0.02, y_model=ym)
    assert m["ReferenceModelMSE"] == pytest.approx(4e-4, rel=1e-9)
    assert tracking_metrics(t, r, ym, y_model=ym)["ReferenceModelMSE"] == 0.0


def test_peaks():
    t = times(1.0)
    v = np.sin(2 * np.pi * t)
    v[300] = -7.5
    i = np.zeros_like(t)
    i[10], i[20] = 3.0, -4.25
    m = tracking_metrics(t, np.zeros_like(t), np.zeros_like(t), v, i)
    assert m["PeakVoltage"] == 7.5 and m["PeakCurrent"] == 4.25


def test_step_metrics_are_the_median_not_the_mean():
    """Three steps with rise times tau ln 9 for tau = 0.05, 0.1, 0.4 s and steady-state
    offsets 1, 2, 9 mrad: the median and the mean differ by far more than dt."""
    taus, offsets = [0.05, 0.1, 0.4], [1e-3, 2e-3, 9e-3]
    t = times(9.5)[:-1]  # three holds of 3000 samples
    r = levels(t, [0, 0.5, 3.5, 6.5], [0.0, 0.5, -0.3, 0.2])
    y = first_order(t, r, taus)
    m = tracking_metrics(t, r, y)
    assert m["Steps"] == 3
    assert m["RiseTime"] == pytest.approx(0.1 * math.log(9), abs=DT)
    assert abs(m["RiseTime"] - np.mean(taus) * math.log(9)) > 0.05
    assert m["SettlingTime"] == pytest.approx(0.1 * math.log(50), abs=DT)
    for start, off in zip([500, 3500, 6500], offsets, strict=True):
        y[start + 2700:start + 3000] -= off  # exactly the last 10 % of each hold
    m = tracking_metrics(t, r, y)
    assert m["SteadyStateError"] == pytest.approx(2e-3, rel=1e-6)
    assert abs(m["SteadyStateError"] - np.mean(offsets)) > 1e-3


def test_settling_time_over_settled_steps_only():
    """Step 3 stops half way: it counts in Steps, not in StepsSettled or SettlingTime."""
    t = times(9.0)
    r = levels(t, [0, 0.5, 3.5, 6.5], [0.0, 0.5, -0.3, 0.2])
    y = first_order(t, r, [0.1, 0.2, 0.05])
    last = t >= 6.5
    y[last] = -0.3 + 0.5 * (y[last] + 0.3)  # never closer than half the step
    m = tracking_metrics(t, r, y)
    assert m["Steps"] == 3 and m["StepsSettled"] == 2
    assert m["SettledFraction"] == pytest.approx(2 / 3)
    assert m["SettlingTime"] == pytest.approx(0.15 * math.log(50), abs=DT)
    assert m["RiseTime"] == pytest.approx(0.15 * math.log(9), abs=DT)  # step 3: never 90 %


# -- hold offset ------------------------------------------------------------------------------
def _model_run(duration_s: float = 8.0):
    t = times(duration_s)
    r = levels(t, [0, 1.0, 3.0, 5.5], [0.0, 0.6, -0.2, 0.3])
    return t, r, ReferenceModel().simulate(r, DT)


def test_hold_offset_only_at_the_ends_of_holds():
    t, r, ym = _model_run()
    ends = [np.searchsorted(t, s - 1e-9) for s in (3.0, 5.5)] + [len(t)]
    y = ym.copy()
    for b, off in zip(ends, [1e-3, -2e-3, 6e-3], strict=True):
        y[b - 200:b] += off  # exactly the last 0.2 s
        y[b - 900:b - 600] += 0.05  # earlier in the hold: must not count
    m = tracking_metrics(t, r, y, y_model=ym)
    assert m["HoldOffset"] == pytest.approx(3e-3, rel=1e-9)  # mean of 1, 2, 6 mrad
    assert m["HoldOffsetMax"] == pytest.approx(6e-3, rel=1e-9)
    shorter = tracking_metrics(t, r, y, y_model=ym, hold_end_window_s=0.1)
    assert shorter["HoldOffset"] == pytest.approx(3e-3, rel=1e-9)
    longer = tracking_metrics(t, r, y, y_model=ym, hold_end_window_s=0.4)
    assert longer["HoldOffset"] == pytest.approx(1.5e-3, rel=1e-9)


def test_model_metrics_absent_without_a_model():
    t, r, ym = _model_run()
    m = tracking_metrics(t, r, ym)
    for k in ("ReferenceModelMSE", "HoldOffset", "HoldOffsetMax"):
        assert k not in m


# -- wrong-way kick ---------------------------------------------------------------------------
def _bump(t: np.ndarray, start_s: float, depth: float, width_s: float = 0.3) -> np.ndarray:
    s = (t - start_s) / width_s
    return np.where((s >= 0) & (s <= 1), depth * np.sin(np.pi * s) ** 2, 0.0)


def test_wrong_way_kick_counts_only_the_first_half_second():
    """Step 1 dips 20 mrad (peak 0.15 s after it), step 2 7 mrad (peak 0.35 s), step 3 waits
    0.6 s and then dips 30 mrad: outside the 0.5 s window, so it must not count."""
    t = times(9.0)
    r = levels(t, [0, 1.0, 4.0, 7.0], [0.0, 0.5, 0.1, 0.4])
    y = np.zeros_like(t)
    for ts, r0, r1, dip_at, depth in ((1.0, 0.0, 0.5, 0.0, 0.02), (4.0, 0.5, 0.1, 0.2, 0.007),
                                      (7.0, 0.1, 0.4, 0.6, 0.03)):
        sel = t >= ts - 1e-9
        go = ts + dip_at + 0.3
        rise = np.where(t >= go, 1 - np.exp(-np.clip(t - go, 0, None) / 0.05), 0.0)
        y[sel] = r0 + (r1 - r0) * rise[sel] - math.copysign(1, r1 - r0) * _bump(
            t, ts + dip_at, depth)[sel]
    m = tracking_metrics(t, r, y)
    assert m["WrongWayKick"] == pytest.approx(0.02, rel=1e-4)
    assert m["WrongWayKickMedian"] == pytest.approx(0.007, rel=1e-4)
    assert m["WrongWayFraction"] == pytest.approx(2 / 3)
    longer = tracking_metrics(t, r, y, kick_window_s=1.0)
    assert longer["WrongWayKick"] == pytest.approx(0.03, rel=1e-4)


def test_no_kick_for_a_clean_response():
    t = times(6.0)
    r = levels(t, [0, 1.0, 3.5], [0.0, 0.5, -0.2])
    m = tracking_metrics(t, r, first_order(t, r, [0.1, 0.1]))
    assert m["WrongWayKick"] == 0.0 and m["WrongWayFraction"] == 0.0


def test_kick_is_away_from_the_new_target():
    """A small step down (0.1 -> 0.08 rad) while the arm is still at 0 and rising: rising
    goes towards the new target, so there is no kick (it is 80 mrad against r1 - r0)."""
    t = times(4.0)
    r = levels(t, [0, 0.01, 2.0], [0.0, 0.1, 0.08])
    y = np.where(t < 2.0, 0.0, 0.08 * (1 - np.exp(-np.clip(t - 2.0, 0, None) / 0.1)))
    assert tracking_metrics(t, r, y)["WrongWayKick"] == 0.0


def test_kick_less_the_reference_models_own_carry_on():
    """The model carries on 10 mrad away from the new target after the step; the arm goes
    30 mrad away: the kick is the 20 mrad beyond the model; following the model is none."""
    t = times(3.0)
    r = levels(t, [0, 1.0], [0.0, 0.5])
    ym = -_bump(t, 1.0, 0.01) + np.where(t > 1.3, 0.5 * (1 - np.exp(-(t - 1.3) / 0.1)), 0)
    y = ym - _bump(t, 1.0, 0.02)
    assert tracking_metrics(t, r, y, y_model=ym)["WrongWayKick"] == pytest.approx(0.02, rel=1e-4)
    assert tracking_metrics(t, r, y)["WrongWayKick"] == pytest.approx(0.03, rel=1e-4)
    assert tracking_metrics(t, r, ym, y_model=ym)["WrongWayKick"] == 0.0


# -- control effort and chatter ---------------------------------------------------------------
def test_voltage_total_variation_and_mean_of_a_square_wave():
    amp, f = 3.0, 5.0  # 100 samples per half period
    t = times(2.0)  # 2001 samples, 20 transitions
    k = np.arange(len(t))
    v = amp * np.where((k // 100) % 2 == 0, 1.0, -1.0)
    m = tracking_metrics(t, np.zeros_like(t), np.zeros_like(t), v)
    assert m["VoltageTotalVariation"] == pytest.approx(4 * amp * f, rel=1e-9)
    assert m["MeanAbsVoltage"] == pytest.approx(amp, rel=1e-12)
    assert m["PeakVoltage"] == amp


def test_mean_abs_voltage_of_a_sine():
    t = times(2.0)[:-1]
    v = 2.0 * np.sin(2 * np.pi * 3.0 * t + 0.3)
    m = tracking_metrics(t, np.zeros_like(t), np.zeros_like(t), v)
    assert m["MeanAbsVoltage"] == pytest.approx(4.0 / math.pi, rel=1e-4)


def test_rms_current_of_a_sine():
    t = times(1.0)[:-1]  # 20 whole periods
    i = 6.0 * np.sin(2 * np.pi * 20.0 * t + 0.7)
    m = tracking_metrics(t, np.zeros_like(t), np.zeros_like(t), i=i)
    assert m["RMSCurrent"] == pytest.approx(6.0 / math.sqrt(2), rel=1e-9)
    assert m["PeakCurrent"] == pytest.approx(6.0, rel=1e-3)


def test_time_at_current_limit_of_a_clipped_sine():
    t = times(2.0)[:-1]  # 2 periods of 1000 samples
    i = np.clip(12.0 * np.sin(2 * np.pi * 1.0 * t), -10.0, 10.0)
    z = np.zeros_like(t)
    m = tracking_metrics(t, z, z, i=i, current_limit_a=10.0)
    want = 1 - 2 / math.pi * math.asin(10 / 12)
    assert m["TimeAtCurrentLimit"] == pytest.approx(want, abs=4 / 1000)  # 4 edges a period
    assert math.isnan(tracking_metrics(t, z, z, i=i)["TimeAtCurrentLimit"])
    near = np.array([10.0 - 5e-6, -10.0, 9.99, 10.2, 0.0])  # within 1e-6 relative counts
    tn = np.arange(5) * DT
    assert tracking_metrics(tn, tn * 0, tn * 0, i=near, current_limit_a=10.0)[
        "TimeAtCurrentLimit"] == pytest.approx(0.6)


# -- limit cycles -----------------------------------------------------------------------------
def _holds_run(duration_s: float = 10.0):
    t = times(duration_s)
    r = levels(t, [0, 2.0, 4.0, 6.0, 8.0], [0.0, 0.5, -0.3, 0.1, 0.6])
    return t, r, ReferenceModel().simulate(r, DT)


def test_limit_cycle_found_with_frequency_and_amplitude():
    t, r, ym = _holds_run()
    sine = np.sin(2 * np.pi * 25.0 * t)
    m = tracking_metrics(t, r, ym + 2e-3 * sine, i=2.0 + 10.0 * sine, y_model=ym)
    assert m["LimitCycle"] == 1.0 and m["LimitCycleFraction"] == 1.0
    assert m["LimitCycleFrequency"] == pytest.approx(25.0, abs=0.1)
    assert m["LimitCycleAmplitude"] == pytest.approx(2e-3, rel=0.03)
    assert m["LimitCycleCurrentAmplitude"] == pytest.approx(10.0, rel=0.03)
    no_model = tracking_metrics(t, r, r + 2e-3 * sine)
    assert no_model["LimitCycle"] == 1.0
    assert no_model["LimitCycleFrequency"] == pytest.approx(25.0, abs=0.1)


def test_limit_cycle_in_some_holds_only():
    t, r, ym = _holds_run()
    y = ym + 2e-3 * np.sin(2 * np.pi * 25.0 * t) * ((t > 4.0) & (t < 6.0))
    m = tracking_metrics(t, r, y, y_model=ym)
    assert m["LimitCycle"] == 1.0 and m["LimitCycleFraction"] == pytest.approx(1 / 5)


def test_limit_cycle_needs_three_cycles_and_the_amplitude():
    n = 1000  # 1 s
    k = np.arange(n) * DT
    for cycles in (2.0, 2.8):
        assert not detect_limit_cycle(2e-3 * np.sin(2 * np.pi * cycles * k + 1), DT)[0], cycles
    for cycles in (3.2, 4.0):
        assert detect_limit_cycle(2e-3 * np.sin(2 * np.pi * cycles * k + 1), DT)[0], cycles
    big = 2.0 * LIMIT_CYCLE_MIN_AMPLITUDE_RAD
    small = 0.6 * LIMIT_CYCLE_MIN_AMPLITUDE_RAD
    assert detect_limit_cycle(big * np.sin(2 * np.pi * 40.0 * k), DT)[0]
    found, f_hz, amp = detect_limit_cycle(small * np.sin(2 * np.pi * 40.0 * k), DT)
    assert not found and f_hz == pytest.approx(40.0, abs=0.1)
    assert amp == pytest.approx(small, rel=0.03)


@pytest.mark.parametrize("seed", range(10))
def test_no_limit_cycle_in_white_noise(seed):
    t, r, ym = _holds_run()
    noise = np.random.default_rng(seed).normal(0.0, 3e-3, len(t))  # 3 mrad, above the sine's 2
    m = tracking_metrics(t, r, ym + noise, y_model=ym)
    assert m["LimitCycle"] == 0.0 and m["LimitCycleFraction"] == 0.0
    assert math.isnan(m["LimitCycleFrequency"]) and math.isnan(m["LimitCycleAmplitude"])


def test_no_limit_cycle_in_slow_exponential_settling():
    t, r, ym = _holds_run()
    starts = np.array([0.0, 2.0, 4.0, 6.0, 8.0])
    since = t - starts[np.searchsorted(starts, t + 1e-9, side="right") - 1]
    for tau in (0.05, 0.3, 2.0):
        y = ym + 0.03 * np.exp(-since / tau)
        m = tracking_metrics(t, r, y, y_model=ym)
        assert m["LimitCycle"] == 0.0, tau
        m = tracking_metrics(t, r, r + 0.03 * np.exp(-since / tau))  # no model: y - r
        assert m["LimitCycle"] == 0.0, tau


def test_no_limit_cycle_from_a_single_transient():
    t, r, ym = _holds_run()
    bump = _bump(t, 3.5, 0.01, width_s=0.05)  # one 10 mrad bump late in a hold
    s = np.clip(t - 3.4, 0, None)
    ringing = np.where(t >= 3.4, 0.01 * np.exp(-s / 0.1) * np.sin(2 * np.pi * 25.0 * s), 0.0)
    chatter = 5e-3 * np.sin(2 * np.pi * 25.0 * t) * ((t % 2.0) < 0.4)  # the first 0.4 s
    for extra in (bump, ringing, chatter):
        assert tracking_metrics(t, r, ym + extra, y_model=ym)["LimitCycle"] == 0.0
    assert tracking_metrics(t, r, ym, y_model=ym)["LimitCycle"] == 0.0  # exact tracking


def test_no_limit_cycle_while_the_reference_model_still_moves():
    """Chatter for as long as the model is more than 10 % of its move away from the held level
    (1.3 s after each step), in holds of 1.4 s: never in the analysed window."""
    t = times(7.0)
    r = levels(t, [0, 1.4, 2.8, 4.2, 5.6], [0.0, 0.5, -0.3, 0.1, 0.6])
    ym = ReferenceModel().simulate(r, DT)
    before = r[np.maximum(np.searchsorted(t, np.floor(t / 1.4 + 1e-9) * 1.4 - 1e-9) - 1, 0)]
    moving = np.abs(ym - r) > 0.1 * np.abs(r - before) + 1e-9
    chatter = 5e-3 * np.sin(2 * np.pi * 25.0 * t) * moving
    m = tracking_metrics(t, r, ym + chatter, y_model=ym)
    assert m["LimitCycle"] == 0.0
    m = tracking_metrics(t, r, ym + 5e-3 * np.sin(2 * np.pi * 25.0 * t), y_model=ym)
    assert m["LimitCycle"] == 1.0  # the same holds do show a sustained one


def test_the_first_half_second_of_a_hold_is_not_analysed():
    """Holds of 0.6 s leave 0.1 s after the skip, under the 0.2 s minimum: nothing is
    analysed, LimitCycle is NaN rather than 0 or 1."""
    t = times(3.0)
    r = levels(t, [0, 0.6, 1.2, 1.8, 2.4], [0.0, 0.5, -0.3, 0.1, 0.6])
    m = tracking_metrics(t, r, r + 2e-3 * np.sin(2 * np.pi * 25.0 * t))
    assert math.isnan(m["LimitCycle"]) and math.isnan(m["LimitCycleFraction"])
    assert math.isnan(m["LimitCycleFrequency"])


# -- robustness -------------------------------------------------------------------------------
def test_reference_without_steps():
    t = times(3.0)
    r = np.full_like(t, 0.2)
    m = tracking_metrics(t, r, r + 1e-3, np.ones_like(t), np.ones_like(t), r.copy(),
                         current_limit_a=10.0)
    assert m["Steps"] == 0 and m["StepsSettled"] == 0
    for k in ("RiseTime", "SettlingTime", "Overshoot", "SettledFraction", "HoldOffset",
              "HoldOffsetMax", "WrongWayKick", "WrongWayKickMedian", "WrongWayFraction"):
        assert math.isnan(m[k]), k
    assert m["SteadyStateError"] == pytest.approx(1e-3)
    assert m["LimitCycle"] == 0.0 and m["TimeAtCurrentLimit"] == 0.0


@pytest.mark.parametrize("n", [0, 1, 2, 5, 150])
def test_short_runs_give_nan_not_errors(n):
    t = np.arange(n) * DT
    r = np.where(t >= 2 * DT, 0.5, 0.0)
    m = tracking_metrics(t, r, r * 0.9, r, r, r, current_limit_a=10.0)
    assert set(m) == set(METRIC_UNITS)
    assert math.isnan(m["LimitCycle"]) and math.isnan(m["LimitCycleFrequency"])


def test_non_finite_samples_give_nan_not_errors():
    t, r, ym = _holds_run()
    y = ym.copy()
    y[5000:] = np.nan
    m = tracking_metrics(t, r, y, y, y, ym, current_limit_a=10.0)
    assert set(m) == set(METRIC_UNITS)
    assert math.isnan(m["MSE"]) and math.isnan(m["WrongWayKick"])
    assert m["LimitCycleFraction"] == 0.0  # only the holds before the NaNs are analysed


def test_signals_of_different_lengths_raise():
    t = times(1.0)
    with pytest.raises(ValueError, match="y_model"):
        tracking_metrics(t, t * 0, t * 0, y_model=np.zeros(3))


def test_positional_call_of_the_callers_still_works():
    t, r, ym = _holds_run(4.0)
    m = tracking_metrics(t, r, ym, np.zeros_like(t), np.zeros_like(t), ym)
    assert m["ReferenceModelMSE"] == 0.0 and "PeakVoltage" in m and "PeakCurrent" in m


# -- names, units, table ----------------------------------------------------------------------
def test_units_and_descriptions_cover_every_key():
    t, r, ym = _holds_run(4.0)
    m = tracking_metrics(t, r, ym, np.zeros_like(t), np.zeros_like(t), ym, current_limit_a=1.0)
    old = {"RiseTime", "SettlingTime", "Overshoot", "SteadyStateError", "IAE", "ISE", "MSE",
           "ReferenceModelMSE", "PeakVoltage", "PeakCurrent", "Steps", "StepsSettled"}
    assert old <= set(m)
    assert set(m) == set(METRIC_UNITS) == set(METRIC_DESCRIPTIONS)
    assert all(METRIC_DESCRIPTIONS[k] and "\n" not in METRIC_DESCRIPTIONS[k] for k in m)


def test_format_table():
    t, r, ym = _holds_run(4.0)
    a = tracking_metrics(t, r, ym, y_model=ym)
    b = tracking_metrics(t, r, r * 0.5, y_model=ym)  # never 90 %: RiseTime n/a
    table = format_table({"a": a, "b": b})
    lines = table.splitlines()
    assert lines[0] == "| metric | unit | a | b |"
    assert "| SettledFraction | 1 |" in table and "| HoldOffset | rad |" in table
    assert "PeakVoltage" not in table  # no voltage given to either run
    assert "RiseTime: never 90 % of the step" in lines[-1]
    assert format_table({"a": a}, keys=["MSE"]).splitlines()[-1].startswith("| MSE | rad^2 |")


def test_step_info_is_python_controls_to_the_bit():
    """armsim.metrics.step_info against python-control's step_info on responses that settle,
    overshoot, undershoot, never settle, never reach 90 %, and step down."""
    import control as ct

    from armsim.metrics import step_info

    rng = np.random.default_rng(7)
    t = np.arange(0, 3.0, 1e-3)
    checked = refused = 0
    for k in range(100):
        final = rng.choice([-1.0, 1.0]) * rng.uniform(0.01, 1.0)
        zeta, wn = rng.uniform(0.2, 2.0), rng.uniform(1.0, 20.0)
        y = final * (1 - np.exp(-zeta * wn * t) * np.cos(wn * np.sqrt(abs(1 - zeta**2)) * t))
        y = y * rng.uniform(0.8, 1.1) + rng.normal(0, 1e-3 * abs(final), t.size) * (k % 3 == 0)
        try:
            ref = ct.step_info(y, timepts=t, final_output=final, SettlingTimeThreshold=0.02,
                               RiseTimeLimits=(0.1, 0.9))
        except IndexError:  # never 10 % or 90 % of the step
            with pytest.raises(IndexError):
                step_info(t, y, final)
            refused += 1
            continue
        mine = step_info(t, y, final)
        theirs = (ref["RiseTime"], ref["SettlingTime"], ref["Overshoot"])
        assert np.array_equal(np.array(mine), np.array(theirs), equal_nan=True), (k, mine, theirs)
        checked += 1
    assert checked > 40 and refused > 5
