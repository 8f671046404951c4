"""Tracking metrics from a recorded trajectory.

Signals, all on the same evenly sampled times: ``t`` (s), sample time
dt = (t[-1] - t[0]) / (n - 1); ``r`` the reference (rad), piecewise constant; ``y`` the joint
angle (rad); optionally ``v`` the drive voltage (V), ``i`` the motor current (A) and
``y_model`` the reference-model output (rad). ``METRIC_UNITS`` gives every key's unit and
``METRIC_DESCRIPTIONS`` a one-line definition of each (for tables and the README).

Steps and holds
    A *step* is a jump of ``r`` by more than 1 urad (``step_segments``). Its *hold* runs from
    the jump to the next jump or to the end of the run; steps whose hold has fewer than 3
    samples are ignored. The interval before the first jump is the *initial hold*; it has no
    step and is used only by the limit-cycle detector.

Step metrics (``Steps`` steps; NaN when there are none)
    Per step, python-control's ``step_info`` on the recorded angle, relative to the step of
    the *reference* (so a steady-state error shows as such): RiseTime 10 % to 90 % of the
    step; SettlingTime from the step until the angle enters the 2 % band around the target
    and stays in it to the end of the hold (NaN when it leaves the band again, or never
    enters it, before the hold ends); Overshoot, the peak beyond the target in % of the step;
    SteadyStateError, mean |r - y| over the last 10 % of the hold. Each is then the **median**
    over the steps where it is defined (RiseTime over the steps that reach 90 %, SettlingTime
    over the *settled steps only*). The median, not the mean, on purpose: the relative
    overshoot of a tiny random step is huge, and one step that barely misses the band would
    otherwise decide the figure; the median describes the typical step. Because SettlingTime
    says nothing about the steps that never settle, ``StepsSettled`` counts the settled
    steps and ``SettledFraction`` = StepsSettled / Steps says how many steps it describes.
    Without steps, SteadyStateError is the mean |r - y| over the last 10 % of the run.

Error integrals
    With e = r - y: IAE = sum |e| dt, ISE = sum e^2 dt, MSE = mean e^2; with ``y_model``,
    ReferenceModelMSE = mean (y - y_model)^2.

Offset from the reference model at the end of holds (needs ``y_model``)
    Per step, the mean of |y - y_model| over the last ``hold_end_window_s`` (0.2 s) of its
    hold (the last half of a hold shorter than twice that). ``HoldOffset`` is the mean over
    the steps (every hold counts; the values are absolute, so no tiny step dominates),
    ``HoldOffsetMax`` the largest. Unlike SteadyStateError (against ``r``) this is the
    controller's own error, not that of a reference model that has not finished moving.

Wrong-way kick
    Per step at sample a to the level r1: how far the angle first moves *away from the new
    target* within ``kick_window_s`` (0.5 s) after the step (and before the next one),
    measured from the angle just before the step: with s = sign(r1 - y[a - 1]) (the step's
    direction when the arm sits at the old level), K(y) = max(0, max_k s * (y[a - 1] - y[k]))
    over a <= k <= a + 0.5 s / dt. Motion already under way at the step counts (an overshoot
    still running on away from the new target). With ``y_model`` the reference model's own
    K(y_model) (with its own s) is subtracted, max(0, K(y) - K(y_model)): a model still
    moving from the previous step carries on for a while after the new one, and following it
    is no kick. ``WrongWayKick`` is the maximum over the steps, ``WrongWayKickMedian`` the
    median, and ``WrongWayFraction`` the fraction of steps whose kick exceeds
    ``WRONG_WAY_MIN_RAD`` (1 mrad, 14 encoder counts). It is a peak of raw samples: pass the
    true angle (as the trajectories record it), since measurement noise would add its own peaks.

Control effort and chatter
    PeakVoltage = max |v|, MeanAbsVoltage = mean |v|, VoltageTotalVariation =
    sum |v[k+1] - v[k]| / (t[-1] - t[0]) (V/s: a +-A square wave of frequency f gives
    4 A f); PeakCurrent = max |i|, RMSCurrent = sqrt(mean i^2), TimeAtCurrentLimit = the
    fraction of samples with |i| >= current_limit_a * (1 - 1e-6) (NaN without a limit);
    PeakCurrentHeld = max |i| outside the first 50 ms of the run and after each step (a
    step's own current transient may reach the drive's limit; anything later, such as a
    limit cycle at the limit, shows here).

Limit cycles (``detect_limit_cycle``)
    A sustained oscillation of the angle while the reference holds still. In each hold
    (initial hold included) the analysed window starts ``LIMIT_CYCLE_SKIP_S`` (0.5 s) after
    the hold starts, or later, once the reference model is within ``LIMIT_CYCLE_MODEL_BAND``
    (10 %, at least 1 urad) of its move to the held level and stays there (1.3 s after a step
    for the default model, wn = 3 rad/s, zeta = 1), and ends with the hold; windows shorter than
    ``LIMIT_CYCLE_MIN_WINDOW_S`` (0.2 s) or holding non-finite values are not analysed. The
    signal is y - y_model (y - r without a model), with its straight-line fit removed. A
    window holds a limit cycle when the strongest local peak of its Hann-windowed spectrum in
    the band [max(1 Hz, 3 cycles per window), 1 / (4 dt)] (a bin no other within 3 bins
    exceeds; the frequency refined between bins, and still at least 3 cycles per window)

    * has a fundamental amplitude >= ``LIMIT_CYCLE_MIN_AMPLITUDE_RAD`` (0.5 mrad),
    * holds >= ``LIMIT_CYCLE_MIN_POWER_FRACTION`` (half) of the window's power at and above
      the band (white noise spreads its power over all frequencies), and
    * is sustained: its amplitude in each third of the window is at least
      ``LIMIT_CYCLE_MIN_SUSTAIN`` (half) of the largest of the three (a decaying transient
      fails).

    ``LimitCycle`` is 1 when any analysed hold has one, 0 when none has, NaN when no hold could
    be analysed; ``LimitCycleFraction`` the fraction of analysed holds with one;
    ``LimitCycleFrequency`` (Hz) and ``LimitCycleAmplitude`` (rad, amplitude of the angle's
    fundamental) the medians over those holds, and ``LimitCycleCurrentAmplitude`` (A) the
    median amplitude of the current at the same frequency in the same windows (NaN when there
    is no limit cycle).

Which keys are present: those that need ``y_model``, ``v`` or ``i`` only when it is given;
every other key always, NaN where undefined (no steps, too short a run). Nothing here raises
for a short, constant or non-finite signal; signals of different lengths raise ValueError.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

HOLD_END_WINDOW_S = 0.2  # HoldOffset averages |y - y_model| over the last 0.2 s of each hold
KICK_WINDOW_S = 0.5  # WrongWayKick looks at the first 0.5 s after each step
STEP_CURRENT_S = 0.05  # PeakCurrentHeld leaves out the first 50 ms after each step
WRONG_WAY_MIN_RAD = 1e-3  # a kick above 1 mrad counts in WrongWayFraction
CURRENT_LIMIT_RTOL = 1e-6  # |i| >= limit * (1 - 1e-6) counts as at the limit

LIMIT_CYCLE_SKIP_S = 0.5  # skip the first 0.5 s of each hold (the step's own transient)
LIMIT_CYCLE_MODEL_BAND = 0.1  # ... and until the reference model is within 10 % of its move
LIMIT_CYCLE_MIN_WINDOW_S = 0.2  # shorter windows are not analysed
LIMIT_CYCLE_MIN_CYCLES = 3.0  # an oscillation must fit at least 3 cycles into the window
LIMIT_CYCLE_MIN_FREQUENCY_HZ = 1.0  # slower motion is settling, not a limit cycle
LIMIT_CYCLE_MIN_AMPLITUDE_RAD = 0.5e-3  # 7 encoder counts; a real 25 Hz +-10 A cycle is ~10 mrad
LIMIT_CYCLE_MIN_POWER_FRACTION = 0.5  # of the window's power at and above the band
LIMIT_CYCLE_MIN_SUSTAIN = 0.5  # weakest third of the window / strongest third

METRIC_UNITS = {
    "RiseTime": "s", "SettlingTime": "s", "Overshoot": "%", "SteadyStateError": "rad",
    "Steps": "count", "StepsSettled": "count", "SettledFraction": "1",
    "IAE": "rad*s", "ISE": "rad^2*s", "MSE": "rad^2", "ReferenceModelMSE": "rad^2",
    "HoldOffset": "rad", "HoldOffsetMax": "rad",
    "WrongWayKick": "rad", "WrongWayKickMedian": "rad", "WrongWayFraction": "1",
    "PeakVoltage": "V", "MeanAbsVoltage": "V", "VoltageTotalVariation": "V/s",
    "PeakCurrent": "A", "PeakCurrentHeld": "A", "RMSCurrent": "A", "TimeAtCurrentLimit": "1",
    "LimitCycle": "1", "LimitCycleFraction": "1", "LimitCycleFrequency": "Hz",
    "LimitCycleAmplitude": "rad", "LimitCycleCurrentAmplitude": "A",
}

METRIC_DESCRIPTIONS = {
    "RiseTime": "10-90 % rise time, median over the steps that reach 90 %",
    "SettlingTime": "time into the 2 % band for good, median over the settled steps only",
    "Overshoot": "peak beyond the target in % of the step, median over the steps",
    "SteadyStateError": "mean |r - y| over the last 10 % of each hold, median over the steps",
    "Steps": "number of reference steps",
    "StepsSettled": "steps inside the 2 % band at the end of their hold",
    "SettledFraction": "StepsSettled / Steps: the share of steps SettlingTime describes",
    "IAE": "integral of |r - y| over the run",
    "ISE": "integral of (r - y)^2 over the run",
    "MSE": "mean (r - y)^2 over the run",
    "ReferenceModelMSE": "mean (y - y_model)^2 over the run",
    "HoldOffset": "mean |y - y_model| over the last 0.2 s of each hold, mean over the steps",
    "HoldOffsetMax": "largest per-step HoldOffset",
    "WrongWayKick": "largest motion away from the new target in 0.5 s after a step, max over steps",
    "WrongWayKickMedian": "the same wrong-way motion, median over the steps",
    "WrongWayFraction": "share of steps with a wrong-way kick above 1 mrad",
    "PeakVoltage": "max |V|",
    "MeanAbsVoltage": "mean |V|",
    "VoltageTotalVariation": "sum |dV| / duration: chatter (a +-A square wave at f gives 4 A f)",
    "PeakCurrent": "max |i|",
    "PeakCurrentHeld": "max |i| outside the first 50 ms of the run and after each step",
    "RMSCurrent": "root mean square current",
    "TimeAtCurrentLimit": "share of the run with |i| at the drive current limit",
    "LimitCycle": "1 if a sustained angle oscillation appears in a hold, else 0",
    "LimitCycleFraction": "share of the analysed holds with a limit cycle",
    "LimitCycleFrequency": "limit-cycle frequency, median over the holds with one",
    "LimitCycleAmplitude": "amplitude of the angle's oscillation, median over those holds",
    "LimitCycleCurrentAmplitude": "amplitude of the current at that frequency, median",
}

HIGHER_IS_BETTER = frozenset({"SettledFraction"})  # every other metric: lower is better
SUMMARY_METRICS = tuple(k for k in METRIC_UNITS if k not in ("Steps", "StepsSettled"))
NA_REASONS = {
    "RiseTime": "never 90 % of the step",
    "SettlingTime": "no step stayed inside the 2 % band to the end of its hold",
    "TimeAtCurrentLimit": "no current limit given",
    "LimitCycle": "no hold long enough to analyse",
    "LimitCycleFraction": "no hold long enough to analyse",
    "LimitCycleFrequency": "no limit cycle",
    "LimitCycleAmplitude": "no limit cycle",
    "LimitCycleCurrentAmplitude": "no limit cycle",
}

_STEP_KEYS = ("RiseTime", "SettlingTime", "Overshoot", "SteadyStateError")


def holds(r: np.ndarray, min_step_rad: float = 1e-6) -> list[tuple[int, int]]:
    """(start, end) indices of every interval of constant r, the initial hold first (the
    segmentation every step and hold measure uses, the scoreboard's and the tuner's)."""
    jumps = np.nonzero(np.abs(np.diff(r)) > min_step_rad)[0] + 1
    bounds = [0, *jumps.tolist(), len(r)]
    return list(zip(bounds[:-1], bounds[1:], strict=True))


def step_segments(t: np.ndarray, r: np.ndarray, min_step_rad: float = 1e-6) -> list[tuple]:
    """(start index, end index, initial, final) of every jump of a piecewise-constant r."""
    return [(a, b, float(r[a - 1]), float(r[a])) for a, b in holds(r, min_step_rad)[1:]]


def hold_offsets(y: np.ndarray, y_model: np.ndarray, segments, window_samples: int
                 ) -> list[float]:
    """Per hold ``(start, end, ...)`` of ``segments``, the mean |y - y_model| over its last
    ``window_samples`` samples (the last half of a shorter hold, at least one sample): the
    values HoldOffset averages (the module docstring)."""
    out = []
    for a, b, *_ in segments:
        m = max(1, min(window_samples, (b - a) // 2))
        out.append(float(np.mean(np.abs(y[b - m:b] - y_model[b - m:b]))))
    return out


def step_info(t: np.ndarray, y: np.ndarray, final: float) -> tuple[float, float, float]:
    """(RiseTime 10-90 %, SettlingTime into 2 %, Overshoot %) of the response y (from 0) to a
    step to ``final``: python-control's ``step_info`` on time-series data, the same
    arithmetic without importing it (``tests/test_metrics.py`` checks the bits).

    Raises:
        IndexError: the response never reaches 10 % or 90 % of the step.
    """
    inf = final if final else y[-1]
    if not np.isfinite(inf):
        return math.nan, math.nan, math.nan
    sgn = np.sign(inf)
    lower = np.nonzero(sgn * (y - 0.1 * inf) >= 0)[0][0]
    upper = np.nonzero(sgn * (y - 0.9 * inf) >= 0)[0][0]
    outside = np.nonzero(np.abs(y / inf - 1) >= 0.02)[0]
    settled = 0 if outside.size == 0 else outside[-1] + 1
    peak = np.abs((sgn * y).max()) - np.abs(inf)
    return (float(t[upper] - t[lower]), float(t[settled]) if settled < len(t) else math.nan,
            float(np.abs(100.0 * peak / inf)) if peak > 0 else 0.0)


def _one_step(t: np.ndarray, y: np.ndarray, initial: float, final: float) -> dict:
    amp = final - initial
    with np.errstate(all="ignore"):
        try:
            rise, settle, over = step_info(t - t[0], y - initial, amp)
        except IndexError:  # never reached 10 % or 90 % of the step
            rise = settle = math.nan
            y_os = np.max(np.sign(amp) * (y - initial))
            over = max(0.0, 100.0 * (y_os - abs(amp)) / abs(amp))
    tail = max(1, len(y) // 10)
    sse = float(np.mean(np.abs(final - y[-tail:])))
    return {"RiseTime": float(rise), "SettlingTime": float(settle), "Overshoot": float(over),
            "SteadyStateError": sse}


def _median(vals) -> float:
    """Median of the finite values; NaN when there are none."""
    a = np.asarray(vals, dtype=float)
    a = a[np.isfinite(a)]
    return float(np.median(a)) if a.size else math.nan


def _fraction(num: int, den: int) -> float:
    return num / den if den else math.nan


def _detrend(x: np.ndarray) -> np.ndarray:
    """x minus its least-squares straight line (over the sample index)."""
    k = np.arange(len(x), dtype=float) - (len(x) - 1) / 2
    slope = float(k @ x) / float(k @ k) if len(x) > 1 else 0.0
    return x - x.mean() - slope * k


def _phasor(n: int, dt: float, f_hz: float) -> np.ndarray:
    """exp(-2 pi i f dt k), k = 0..n-1 (a shorter signal's is its first entries, bit for bit)."""
    return np.exp(-2j * np.pi * f_hz * dt * np.arange(n))


def _amplitude_at(x: np.ndarray, dt: float, f_hz: float, ph: np.ndarray | None = None
                  ) -> float:
    """Amplitude of x's component at f_hz (a lock-in over the whole of x); ``ph``: a
    :func:`_phasor` at least as long as x, made once for several signals."""
    ph = _phasor(len(x), dt, f_hz) if ph is None else ph[:len(x)]
    return 2.0 * abs(complex(x @ ph)) / len(x)


@lru_cache(maxsize=64)
def _hanning(n: int) -> np.ndarray:
    """np.hanning(n), made once per length (read-only)."""
    w = np.hanning(n)
    w.flags.writeable = False
    return w


def detect_limit_cycle(x: np.ndarray, dt: float, *,
                       min_amplitude: float = LIMIT_CYCLE_MIN_AMPLITUDE_RAD,
                       min_cycles: float = LIMIT_CYCLE_MIN_CYCLES,
                       min_frequency_hz: float = LIMIT_CYCLE_MIN_FREQUENCY_HZ,
                       min_power_fraction: float = LIMIT_CYCLE_MIN_POWER_FRACTION,
                       min_sustain: float = LIMIT_CYCLE_MIN_SUSTAIN
                       ) -> tuple[bool, float, float]:
    """Whether one window of a signal holds a sustained oscillation (see the module docstring).

    Args:
        x: the window, evenly sampled (units of the amplitude, rad for the angle).
        dt: its sample time (s).
        min_amplitude: smallest fundamental amplitude that counts (units of x).
        min_cycles: fewest whole cycles the window must hold (sets the lowest frequency).
        min_frequency_hz: lowest frequency considered (Hz).
        min_power_fraction: smallest share of the window's power at and above the band that
            the peak must hold.
        min_sustain: smallest ratio of the weakest to the strongest third of the window.

    Returns:
        (detected, frequency in Hz, amplitude in units of x) of the strongest candidate peak;
        NaN frequency and amplitude when the window has no candidate at all.
    """
    x = np.asarray(x, dtype=float)
    n = len(x)
    none = (False, math.nan, math.nan)
    if n < 16 or dt <= 0 or not np.all(np.isfinite(x)):
        return none
    xd = _detrend(x)
    w = _hanning(n)
    p = np.abs(np.fft.rfft(xd * w)) ** 2
    span_s = n * dt  # bin k is at k / span_s Hz
    k_lo = max(int(math.ceil(min_cycles)), int(math.ceil(min_frequency_hz * span_s)), 3)
    k_hi = min(int(0.25 * n), len(p) - 3)
    if k_hi < k_lo:
        return none
    # candidates: bins in the band that no bin within 3 either side (in band or not) exceeds
    pad = np.concatenate([np.full(3, -1.0), p, np.full(3, -1.0)])
    local_max = np.lib.stride_tricks.sliding_window_view(pad, 7).max(axis=1)
    band = np.arange(k_lo, k_hi + 1)
    cand = band[p[band] >= local_max[band]]
    if cand.size == 0:
        return none
    k = int(cand[np.argmax(p[cand])])
    lobe = float(p[k - 2:k + 3].sum())
    amp = math.sqrt(4.0 * lobe / (n * float(w @ w)))
    # frequency: Gaussian interpolation of the peak (a few % of a bin for a Hann window)
    lm, l0, lp = np.log(np.maximum(p[k - 1:k + 2], 1e-300))
    den = lm - 2 * l0 + lp
    delta = 0.5 * (lm - lp) / den if den < 0 else 0.0
    f_hz = (k + float(np.clip(delta, -0.5, 0.5))) / span_s
    total = float(p[k_lo - 2:].sum())
    if not total > 0:  # nothing moves at and above the band
        return none
    power_fraction = lobe / total
    segments = np.array_split(xd, 3)  # the first is the longest
    ph = _phasor(len(segments[0]), dt, f_hz)
    thirds = [_amplitude_at(seg, dt, f_hz, ph) for seg in segments]
    sustained = min(thirds) >= min_sustain * max(thirds)
    enough = f_hz * span_s >= min_cycles and f_hz >= min_frequency_hz  # on the refined f
    detected = bool(enough and amp >= min_amplitude and power_fraction >= min_power_fraction
                    and sustained)
    return detected, f_hz, amp


def limit_cycle_windows(r: np.ndarray, y_model: np.ndarray | None,
                        dt: float) -> list[tuple[int, int]]:
    """The (start, end) sample indices of every hold window a limit cycle is looked for in
    (the module docstring: ``LIMIT_CYCLE_SKIP_S`` after each hold starts, or once the
    reference model ``y_model`` has settled within ``LIMIT_CYCLE_MODEL_BAND``, to the hold's
    end; windows shorter than ``LIMIT_CYCLE_MIN_WINDOW_S`` left out). Finiteness of the
    signal analysed is the caller's to check."""
    skip = int(round(LIMIT_CYCLE_SKIP_S / dt)) if dt > 0 else 0
    min_len = max(16, int(round(LIMIT_CYCLE_MIN_WINDOW_S / dt))) if dt > 0 else 1 << 62
    out = []
    for a, b in holds(r):
        start = a + skip
        if y_model is not None and start < b:
            level = r[a]
            band = max(LIMIT_CYCLE_MODEL_BAND * abs(y_model[a] - level), 1e-6)
            outside = np.nonzero(np.abs(y_model[a:b] - level) > band)[0]
            if outside.size:
                start = max(start, a + int(outside[-1]) + 1)
        if b - start >= min_len:
            out.append((start, b))
    return out


def _limit_cycles(r: np.ndarray, y: np.ndarray, y_model: np.ndarray | None,
                  i: np.ndarray | None, dt: float) -> dict:
    ref = y_model if y_model is not None else r
    x_all = y - ref
    analysed, found = 0, []
    for start, b in limit_cycle_windows(r, y_model, dt):
        if not np.all(np.isfinite(x_all[start:b])):
            continue
        analysed += 1
        hit, f_hz, amp = detect_limit_cycle(x_all[start:b], dt)
        if hit:
            amp_i = math.nan
            if i is not None and np.all(np.isfinite(i[start:b])):
                amp_i = _amplitude_at(_detrend(i[start:b]), dt, f_hz)
            found.append((f_hz, amp, amp_i))
    out = {"LimitCycle": float(bool(found)) if analysed else math.nan,
           "LimitCycleFraction": _fraction(len(found), analysed),
           "LimitCycleFrequency": _median([f for f, _, _ in found]),
           "LimitCycleAmplitude": _median([a for _, a, _ in found])}
    if i is not None:
        out["LimitCycleCurrentAmplitude"] = _median([c for _, _, c in found])
    return out


def _away(x: np.ndarray, r0: float, r1: float) -> float:
    """How far x[1:] first moves away from the target r1, from x[0] (>= 0; NaN if x is)."""
    s = np.sign(r1 - x[0]) or math.copysign(1.0, r1 - r0)
    return float(np.maximum(0.0, np.max(s * (x[0] - x[1:]))))


def _nan_max(a: np.ndarray) -> float:
    return float(np.max(a)) if a.size else math.nan


def _nan_mean(a: np.ndarray) -> float:
    return float(np.mean(a)) if a.size else math.nan


def tracking_metrics(t: np.ndarray, r: np.ndarray, y: np.ndarray, v: np.ndarray | None = None,
                     i: np.ndarray | None = None, y_model: np.ndarray | None = None, *,
                     current_limit_a: float | None = None,
                     hold_end_window_s: float = HOLD_END_WINDOW_S,
                     kick_window_s: float = KICK_WINDOW_S) -> dict:
    """All metrics of one run; definitions in the module docstring, units in ``METRIC_UNITS``.

    Args:
        t: time (s), evenly sampled.
        r: reference angle (rad), piecewise constant.
        y: joint angle (rad).
        v: drive voltage (V), for the voltage metrics.
        i: motor current (A), for the current metrics.
        y_model: reference-model output (rad) on the same times, for ReferenceModelMSE,
            HoldOffset and the limit-cycle window.
        current_limit_a: the drive's current limit (A), for TimeAtCurrentLimit.
        hold_end_window_s: the end part of each hold that HoldOffset averages over (s).
        kick_window_s: how long after each step WrongWayKick looks (s).

    Returns:
        Metric name -> float (Steps and StepsSettled: int); NaN where undefined.

    Raises:
        ValueError: the signals have different lengths.
    """
    t, r, y = (np.asarray(a, dtype=float).ravel() for a in (t, r, y))
    v, i, y_model = (None if a is None else np.asarray(a, dtype=float).ravel()
                     for a in (v, i, y_model))
    n = len(t)
    for name, a in (("r", r), ("y", y), ("v", v), ("i", i), ("y_model", y_model)):
        if a is not None and len(a) != n:
            raise ValueError(f"{name} has {len(a)} samples, t has {n}")
    dt = float(t[-1] - t[0]) / (n - 1) if n > 1 else 0.0
    duration = float(t[-1] - t[0]) if n > 1 else 0.0
    e = r - y
    out: dict = {k: math.nan for k in _STEP_KEYS}
    out["SteadyStateError"] = _nan_mean(np.abs(e[-max(1, n // 10):]))
    segs = [s for s in step_segments(t, r) if s[1] - s[0] > 2]
    per = [_one_step(t[a:b], y[a:b], r0, r1) for a, b, r0, r1 in segs]
    if per:
        for key in _STEP_KEYS:
            out[key] = _median([p[key] for p in per])
    out["Steps"] = len(per)
    out["StepsSettled"] = sum(math.isfinite(p["SettlingTime"]) for p in per)
    out["SettledFraction"] = _fraction(out["StepsSettled"], out["Steps"])

    out["IAE"] = float(np.sum(np.abs(e)) * dt)
    out["ISE"] = float(np.sum(e**2) * dt)
    out["MSE"] = _nan_mean(e**2)

    if y_model is not None:
        out["ReferenceModelMSE"] = _nan_mean((y_model - y) ** 2)
        offsets = hold_offsets(y, y_model, segs,
                               int(round(hold_end_window_s / dt)) if dt > 0 else 1)
        out["HoldOffset"] = float(np.mean(offsets)) if offsets else math.nan
        out["HoldOffsetMax"] = float(np.max(offsets)) if offsets else math.nan

    kicks = []
    m_kick = int(round(kick_window_s / dt)) + 1 if dt > 0 else 1
    for a, b, r0, r1 in segs:
        c = min(b, a + m_kick)
        kick = _away(y[a - 1:c], r0, r1)
        if y_model is not None:  # less the model's own carry-on from the previous step
            kick -= _away(y_model[a - 1:c], r0, r1)
        kicks.append(float(np.maximum(0.0, kick)))
    kicks_a = np.asarray(kicks)  # NaN where y is not finite
    out["WrongWayKick"] = _nan_max(kicks_a)
    out["WrongWayKickMedian"] = _median(kicks_a)
    finite = kicks_a[np.isfinite(kicks_a)]
    out["WrongWayFraction"] = _fraction(int(np.sum(finite > WRONG_WAY_MIN_RAD)), finite.size)

    if v is not None:
        out["PeakVoltage"] = _nan_max(np.abs(v))
        out["MeanAbsVoltage"] = _nan_mean(np.abs(v))
        out["VoltageTotalVariation"] = (float(np.sum(np.abs(np.diff(v)))) / duration
                                        if duration > 0 else math.nan)
    if i is not None:
        out["PeakCurrent"] = _nan_max(np.abs(i))
        held = np.ones(n, dtype=bool)
        m_step = int(round(STEP_CURRENT_S / dt)) if dt > 0 else 0
        for a in [0] + [s[0] for s in step_segments(t, r)]:
            held[a:a + m_step] = False
        out["PeakCurrentHeld"] = _nan_max(np.abs(i[held]))
        out["RMSCurrent"] = math.sqrt(_nan_mean(i**2)) if n else math.nan
        out["TimeAtCurrentLimit"] = (
            _nan_mean(np.abs(i) >= current_limit_a * (1 - CURRENT_LIMIT_RTOL))
            if current_limit_a is not None else math.nan)
    out.update(_limit_cycles(r, y, y_model, i, dt))
    return out


def format_table(rows: dict[str, dict], keys: list[str] | None = None) -> str:
    """A markdown table: one column per run (name -> metrics), one row per metric, and a
    footnote that says why a cell is n/a."""
    names = list(rows)
    keys = keys or [k for k in METRIC_UNITS if any(k in m for m in rows.values())]
    lines = ["| metric | unit | " + " | ".join(names) + " |",
             "|---|---|" + "---:|" * len(names)]
    na = []
    for k in keys:
        cells = [format_cell(rows[n].get(k, math.nan)) for n in names]
        lines.append(f"| {k} | {METRIC_UNITS.get(k, '')} | " + " | ".join(cells) + " |")
        if "n/a" in cells:
            na.append(f"{k}: {NA_REASONS.get(k, 'undefined for this run (e.g. no steps)')}")
    if na:
        lines.append("\nn/a: " + "; ".join(na))
    return "\n".join(lines)


def format_cell(v) -> str:
    """A table cell: floats to 4 significant digits, NaN and None as 'n/a'."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    return f"{v:.4g}" if isinstance(v, float) else str(v)
