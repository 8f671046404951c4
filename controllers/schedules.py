"""Gain schedules of the model-following laws (``ann``, ``ann-adaptive``, ``ctff-adaptive``),
each written once as a compiled function of one arm's floats (``armsim.jit``).

**Noise** (:func:`noise_gain`): the sensor noise from the second difference of the reading,
d2 = y[k] - 2 y[k-1] + y[k-2] (std sqrt(6) sigma for white noise of std sigma; the arm's own
motion adds about a dt^2), s2 += alpha (d2^2 / 6 - s2) with alpha = 1 - exp(-dt / tau), and
the factor g = 1 / (1 + sqrt(s2) / sigma0); the gains are kp g and ki g^q
(:func:`scheduled_gains`).

**Ringing** (:func:`ring_gain`): the error band-passed (first order each side: ``hp``, ``lp``),
its mean square (``ms``), and one of two laws on its RMS (``controllers.ctff``'s module
docstring): the *envelope* law (``rate`` 0), the envelope of the RMS (instant attack,
release ``decay`` per sample) and g_r = 1 / (1 + (envelope / a0)^2); or the *ratchet* law
(``rate`` > 0), a detune level d that integrates the RMS's excess over a0,
d <- decay d + rate max(0, RMS / a0 - 1) (``rate`` per sample), and g_r = 1 / (1 + d). The
state row ``R_ENVELOPE`` holds the envelope or d.

The laws call these functions inside their compiled kernels; the C export
(``controllers.codegen``) prints C from the same functions' source; :class:`NoiseSchedule`
and :class:`RingSchedule` call them from Python (floats for one arm, (N,) arrays for N).
"""

from __future__ import annotations

import math

import numpy as np

from armsim.jit import helper, kernel
from armsim.ops import per_arm

# noise state rows (one column per arm), consecutive in a law's state
N_S2, N_Y1, N_Y2, N_STARTED = range(4)
N_NOISE_STATE = 4
# ring state rows
R_E1, R_HIGH, R_BAND, R_MS, R_ENVELOPE, R_STARTED = range(6)
N_RING_STATE = 6
# The ring schedule's band (Hz): above the reference model's motion (3 rad/s), around the loop
# resonances a detuned loop must avoid (the flexible joints at 0-1.5 kg span about 4-90 Hz)
RING_BAND_HZ = (3.0, 40.0)
RING_RMS_S = 0.05  # the band-passed error's mean square over 50 ms by default
RING_RELEASE_S = 5.0  # the envelope's release time constant by default (s)
RING_FLOOR = 0.05  # the ratchet law's smallest g_r by default
RING_NOISE_FACTOR = 1.0  # the ratchet law subtracts this many times the noise's band power


@helper
def noise_gain(s2, y1, y2, started, y, alpha, sigma0):
    """The noise estimate after the reading ``y``: (s2, y1, y2, g); ``started`` 0 before the
    first reading (the last two readings are then taken as ``y``)."""
    y1 = y if started == 0.0 else y1
    y2 = y if started == 0.0 else y2
    d2 = y - 2.0 * y1 + y2
    s2 = s2 + alpha * (d2 * d2 / 6.0 - s2)
    return s2, y, y1, 1.0 / (1.0 + s2**0.5 / sigma0)


@helper
def scheduled_gains(kp, ki, g, ki_exponent):
    """(kp g, ki g^q)."""
    return kp * g, ki * g**ki_exponent


@helper
def noise_gain_arm(s, row, i, y, alpha, sigma0):
    """:func:`noise_gain` on arm i's noise rows of a law's state ``s`` (from ``row``)."""
    s2, y1, y2, g = noise_gain(s[row + N_S2, i], s[row + N_Y1, i], s[row + N_Y2, i],
                               s[row + N_STARTED, i], y, alpha, sigma0)
    s[row + N_S2, i], s[row + N_Y1, i], s[row + N_Y2, i] = s2, y1, y2
    s[row + N_STARTED, i] = 1.0
    return g


@helper
def ring_gain(e1, high, band, ms, envelope, started, error, hp, lp, ms_rate, decay, ring0,
              rate, noise_ms, detune_max):
    """The ring state after the error sample ``error`` (rad): (e1, high, band, ms,
    envelope, g_r); ``started`` 0 before the first sample. ``rate`` 0: the envelope law
    (``envelope`` is the envelope, rad); ``rate`` > 0 (per sample): the ratchet law
    (``envelope`` is the detune level d, at most ``detune_max``), on the band's mean square
    less ``noise_ms``, what the sensor noise puts into the band (rad^2)."""
    e1 = error if started == 0.0 else e1
    high = hp * (high + error - e1)
    band = band + lp * (high - band)
    ms = ms + ms_rate * (band * band - ms)
    rms = ms**0.5
    held = envelope * decay
    excess = (ms - noise_ms if ms > noise_ms else 0.0)**0.5 / ring0 - 1.0
    pushed = held + rate * (excess if excess > 0.0 else 0.0)
    pushed = pushed if pushed < detune_max else detune_max
    envelope = (rms if rms > held else held) if rate == 0.0 else pushed
    q = envelope / ring0
    g = 1.0 / (1.0 + q * q) if rate == 0.0 else 1.0 / (1.0 + envelope)
    return error, high, band, ms, envelope, g


@helper
def ring_gain_arm(s, row, i, error, hp, lp, ms_rate, decay, ring0, rate, noise_ms,
                  detune_max):
    """:func:`ring_gain` on arm i's ring rows of a law's state ``s`` (from ``row``)."""
    r = row
    e1, high, band, ms, env, g = ring_gain(s[r + R_E1, i], s[r + R_HIGH, i], s[r + R_BAND, i],
                                           s[r + R_MS, i], s[r + R_ENVELOPE, i],
                                           s[r + R_STARTED, i], error, hp, lp, ms_rate,
                                           decay, ring0, rate, noise_ms, detune_max)
    s[r + R_E1, i], s[r + R_HIGH, i], s[r + R_BAND, i] = e1, high, band
    s[r + R_MS, i], s[r + R_ENVELOPE, i], s[r + R_STARTED, i] = ms, env, 1.0
    return g


@kernel
def _noise_all(s, y, alpha, sigma0, out) -> None:
    for i in range(out.size):
        out[i] = noise_gain_arm(s, 0, i, y[i], alpha, sigma0[i])


@kernel
def _ring_all(s, error, hp, lp, ms_rate, decay, ring0, rate, noise_ms, detune_max,
              out) -> None:
    for i in range(out.size):
        out[i] = ring_gain_arm(s, 0, i, error[i], hp, lp, ms_rate[i], decay[i], ring0[i],
                               rate[i], noise_ms[i], detune_max[i])


def band_noise_gain(hp: float, lp: float, tol: float = 1e-15) -> float:
    """The band filter's (:func:`ring_gain`'s ``hp``, ``lp``) output variance per unit
    variance of white input: the sum of its squared impulse response."""
    # impulse response of high[k] = hp (high[k-1] + x[k] - x[k-1]), band += lp (high - band)
    high, band, x1, total, k = 0.0, 0.0, 0.0, 0.0, 0
    while True:
        x = 1.0 if k == 0 else 0.0
        high = hp * (high + x - x1)
        band = band + lp * (high - band)
        x1, k = x, k + 1
        total += band * band
        if k > 10 and band * band < tol * total:
            return total


def _column(value, n: int) -> np.ndarray:
    return np.ascontiguousarray(np.broadcast_to(np.asarray(value, dtype=float), (n,)))


def _value(row: np.ndarray, n: int):
    return float(row[0]) if n == 1 else row.copy()


class NoiseSchedule:
    """The noise factor g of :func:`noise_gain`, called from Python.

    Args:
        sigma0_rad: the noise at which g = 1/2 (one value or one per arm; None: g = 1 always).
        dt_s: the sample time (s). tau_s: the estimate's time constant (s).
        n_arms: arms (floats for 1, arrays for more).

    ``state`` (:data:`N_NOISE_STATE` rows, one column per arm) may be a view into a law's own
    state (``controllers.ctff``).
    """

    def __init__(self, sigma0_rad, dt_s: float, tau_s: float, n_arms: int = 1) -> None:
        self.n_arms = n_arms
        self.sigma0 = None if sigma0_rad is None else per_arm(sigma0_rad, n_arms, "sigma0_rad")
        self.alpha = 1.0 - math.exp(-dt_s / tau_s)
        self.state = np.zeros((N_NOISE_STATE, n_arms))

    def reset(self) -> None:
        self.state[:] = 0.0

    @property
    def variance(self):
        """s2 (rad^2)."""
        return _value(self.state[N_S2], self.n_arms)

    def gain(self, measured_rad):
        """Take a reading into the noise estimate and return g (1.0 when unscheduled)."""
        if self.sigma0 is None:
            return 1.0
        n = self.n_arms
        out = np.zeros(n)
        _noise_all(self.state, _column(measured_rad, n), self.alpha, _column(self.sigma0, n),
                   out)
        return _value(out, n)


class RingSchedule:
    """The ring factor g_r of :func:`ring_gain`, called from Python.

    Args:
        ring0_rad: a0, the envelope at which g_r = 1/2 (rad; one value or one per arm; None:
            g_r = 1 always).
        dt_s: the sample time (s).
        release_s: the envelope's release time constant (s; one value or one per arm).
        n_arms: arms (floats for 1, arrays for more).
        rms_s: the mean square's time constant (s; one value or one per arm).
        band_hz: the band (low, high) the error is filtered to (Hz).
        rate_per_s: the ratchet law's rate (1/s; one value or one per arm; None, the default:
            the envelope law). With it a0 is the RMS above which d grows.
        floor: the ratchet law's smallest g_r, in (0, 1] (d <= 1 / floor - 1; one value or
            one per arm).
        noise_factor: c, the ratchet law subtracts c ``noise_gain`` s2 from the band's mean
            square (s2 the noise variance; one value or one per arm).

    ``state`` (:data:`N_RING_STATE` rows) may be a view into a law's own state.
    """

    def __init__(self, ring0_rad, dt_s: float, release_s=RING_RELEASE_S, n_arms: int = 1,
                 rms_s=RING_RMS_S, band_hz: tuple[float, float] = RING_BAND_HZ,
                 rate_per_s=None, floor=RING_FLOOR, noise_factor=RING_NOISE_FACTOR) -> None:
        self.n_arms = n_arms
        self.ring0 = None if ring0_rad is None else per_arm(ring0_rad, n_arms, "ring0_rad")
        # per sample; 0: the envelope law
        self.rate = per_arm(0.0 if rate_per_s is None else
                            dt_s * np.asarray(rate_per_s, dtype=float), n_arms,
                            "ring_rate_per_s")
        self.detune_max = per_arm(1.0 / np.asarray(floor, dtype=float) - 1.0, n_arms,
                                  "ring_floor")
        lo, hi = (2 * math.pi * f * dt_s for f in band_hz)
        self.hp = 1.0 / (1.0 + lo)  # x_hp += ... : tau / (tau + h), tau = 1 / (2 pi f)
        self.lp = hi / (1.0 + hi)
        self.ms_rate = per_arm(1.0 - np.exp(-dt_s / np.asarray(rms_s, dtype=float)), n_arms,
                               "ring_rms_s")
        self.decay = per_arm(np.exp(-dt_s / np.asarray(release_s, dtype=float)), n_arms,
                             "ring_release_s")
        self.noise_gain = band_noise_gain(self.hp, self.lp)
        self.noise_factor = per_arm(noise_factor, n_arms, "ring_noise_factor")
        self.state = np.zeros((N_RING_STATE, n_arms))

    def reset(self) -> None:
        self.state[:] = 0.0

    @property
    def envelope(self):
        """The envelope a (rad; the ratchet law: the detune level d, 1)."""
        return _value(self.state[R_ENVELOPE], self.n_arms)

    def gain(self, error_rad, noise_variance_rad2=0.0):
        """Take an error sample (rad) into the envelope and return g_r (1.0 when off);
        ``noise_variance_rad2``: the sensor noise's variance now (the ratchet law subtracts
        ``noise_gain`` times it from the band's mean square)."""
        if self.ring0 is None:
            return 1.0
        n = self.n_arms
        out = np.zeros(n)
        _ring_all(self.state, _column(error_rad, n), self.hp, self.lp,
                  _column(self.ms_rate, n), _column(self.decay, n), _column(self.ring0, n),
                  _column(self.rate, n),
                  self.noise_gain * _column(self.noise_factor, n)
                  * _column(noise_variance_rad2, n),
                  _column(self.detune_max, n), out)
        return _value(out, n)
