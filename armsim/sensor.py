"""The angle measurement: an incremental encoder read at every control sample, with Gaussian
noise and the sensor faults of ``armsim.faults`` (noise bursts, dropped or frozen readings).

For sample j with true angle theta::

    y = quantise(theta + noise[j]),   quantise(x) = floor(x / q + 1/2) * q   (q = 2 pi / counts)

then a dropped reading (``fresh[j]`` false) is replaced by the last good one, or by the frozen
value ``stuck[j]`` where one is given (NaN: none). The first reading is always taken as good.
One :class:`Encoder` serves one arm (floats) or N arms (arrays), with the same code.

theta is the angle the plant reports: the joint's for a rigid arm, the *link's* absolute angle
(q_shoulder + q_flex) for an arm with a flexible joint (the encoder sits at the link).

**Measurement delay** (``SensorParams.delay_s``, d whole physics steps): sample j at physics
step k reads theta at step k - d (the initial angle where k - d < 0), with sample j's noise,
quantisation and faults. The plant keeps each arm's angle at every physics step in a ring
buffer of L = max(d) + 1 rows (:func:`record_angle`, row k mod L) and reads it back with
:func:`delayed_angle`; with no delay on any arm there is no buffer and theta is read directly.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from armsim.jit import helper, kernel
from armsim.params import ParamError, SensorParams


@kernel
def read_arm(angle_rad, noise_rad, resolution_rad, fresh, stuck_rad, good_rad):
    """One arm's reading (floats): ``fresh`` 1.0 or 0.0, ``stuck_rad`` NaN where none,
    ``good_rad`` the last reading not dropped (NaN: none yet).

    Returns:
        (the reading, the last good reading after it).
    """
    y = angle_rad + noise_rad
    if resolution_rad:
        y = np.floor(y / resolution_rad + 0.5) * resolution_rad
    f = fresh != 0.0
    good = y if (f or good_rad != good_rad) else good_rad
    return (y if f else (good if stuck_rad != stuck_rad else stuck_rad)), good


@helper
def record_angle(history, k, i, angle_rad) -> None:
    """Keep arm i's angle at physics step k in the ring buffer ``history`` (L, N)."""
    history[k % history.shape[0], i] = angle_rad


@helper
def delayed_angle(history, k, delay_steps, i):
    """Arm i's angle at physics step k - ``delay_steps`` (step 0's, the initial angle, before
    the start) from the ring buffer ``history`` (L, N), which holds steps k - L + 1 .. k."""
    j = k - delay_steps
    return history[(j if j > 0 else 0) % history.shape[0], i]


@kernel
def _read_all(j, angle, noise, q, fresh, stuck, good, out) -> None:
    for i in range(angle.size):
        out[i], good[i] = read_arm(angle[i], noise[j, i], q, fresh[j, i], stuck[j, i], good[i])


class Encoder:
    """Readings of one or N arms for one run (see the module docstring).

    The law is :func:`read_arm` (compiled, one arm); the plant's compiled loop calls it on
    :attr:`noise`, :attr:`fresh`, :attr:`stuck` and :attr:`good` (set by :meth:`start`).

    The delay of each arm, in physics steps, is :attr:`delay_steps` ((N,) int64); the plant
    fills :attr:`history` ((L, N), see the module docstring) through :meth:`start_history`.

    Args:
        sensors: the sensor, or one per arm; all arms must share the encoder resolution.
        n_arms: N.
        physics_dt_s: the physics step (s), to count the delays in steps; None: no sensor
            may have a delay.
    """

    def __init__(self, sensors: SensorParams | Sequence[SensorParams], n_arms: int,
                 physics_dt_s: float | None = None) -> None:
        slist = [sensors] if isinstance(sensors, SensorParams) else list(sensors)
        if len(slist) not in (1, n_arms):
            raise ParamError(f"need one SensorParams or one per arm ({n_arms}), got "
                             f"{len(slist)}")
        if len({s.counts_per_rev for s in slist}) != 1:
            raise ParamError("every arm of a batch must have the same encoder counts_per_rev")
        self.sensors = slist if len(slist) == n_arms else slist * n_arms
        self.n = n_arms
        self.resolution_rad = slist[0].resolution_rad
        if physics_dt_s is None:
            if any(s.delay_s for s in self.sensors):
                raise ParamError("a sensor delay needs the physics step (physics_dt_s)")
            physics_dt_s = 1.0
        self.delay_steps = np.array([s.delay_steps(physics_dt_s) for s in self.sensors],
                                    dtype=np.int64)
        self.delayed = bool(np.any(self.delay_steps))
        self.history = np.zeros((int(self.delay_steps.max()) + 1, n_arms))
        self.start(np.zeros((1, n_arms)))

    def noise(self, n_samples: int, seeds: Sequence[int]) -> np.ndarray:
        """Baseline Gaussian noise, (n_samples, N): arm k's from ``default_rng(seeds[k])``, plus
        its encoder's ``offset_rad``."""
        out = np.zeros((n_samples, self.n))
        for k, (s, seed) in enumerate(zip(self.sensors, seeds, strict=True)):
            if s.noise_std_rad > 0:
                out[:, k] = np.random.default_rng(seed).normal(0.0, s.noise_std_rad, n_samples)
            if s.offset_rad:  # the encoder's zero offset, a constant part of its error
                out[:, k] += s.offset_rad
        return out

    def start(self, noise_rad: np.ndarray, fresh: np.ndarray | None = None,
              stuck_rad: np.ndarray | None = None) -> None:
        """Arm the encoder for a run: per sample (rows) and arm (columns), the noise to add,
        whether the reading is fresh, and a frozen reading where dropped (NaN: hold)."""
        shape = noise_rad.shape
        self.noise_rad = np.ascontiguousarray(noise_rad, dtype=float)
        self.fresh = np.ones(shape) if fresh is None else \
            np.ascontiguousarray(np.broadcast_to(fresh, shape), dtype=float)
        self.stuck = np.full(shape, np.nan) if stuck_rad is None else \
            np.ascontiguousarray(np.broadcast_to(stuck_rad, shape), dtype=float)
        self.good = np.full(self.n, np.nan)  # the last reading that was not dropped
        self._out = np.zeros(self.n)

    def start_history(self, angle_rad) -> None:
        """The angle history at the start of an episode: the initial angle(s) at every row."""
        self.history[:] = np.broadcast_to(np.asarray(angle_rad, dtype=float), (self.n,))

    def read(self, j: int, angle_rad):
        """The reading at control sample j of the angle(s) ``angle_rad`` (a float for one arm,
        else (N,)): the delay is not applied here (the plant passes the delayed angle)."""
        angle = np.ascontiguousarray(np.broadcast_to(np.asarray(angle_rad, dtype=float),
                                                     (self.n,)))
        _read_all(j, angle, self.noise_rad, self.resolution_rad, self.fresh, self.stuck,
                  self.good, self._out)
        return float(self._out[0]) if self.n == 1 else self._out.copy()
