"""The angle measurement: an incremental encoder read at every control sample, with Gaussian
noise and the sensor faults of ``armsim.faults`` (noise bursts, dropped or frozen readings).

For sample j with true angle theta::

    y = quantise(theta + noise[j]),   quantise(x) = floor(x / q + 1/2) * q   (q = 2 pi / counts)

then a dropped reading (``fresh[j]`` false) is replaced by the last good one, or by the frozen
value ``stuck[j]`` where one is given (NaN: none). The first reading is always taken as good.
One :class:`Encoder` serves one arm (floats) or N arms (arrays), with the same code.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from armsim.jit import kernel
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


@kernel
def _read_all(j, angle, noise, q, fresh, stuck, good, out) -> None:
    for i in range(angle.size):
        out[i], good[i] = read_arm(angle[i], noise[j, i], q, fresh[j, i], stuck[j, i], good[i])


class Encoder:
    """Readings of one or N arms for one run (see the module docstring).

    The law is :func:`read_arm` (compiled, one arm); the plant's compiled loop calls it on
    :attr:`noise`, :attr:`fresh`, :attr:`stuck` and :attr:`good` (set by :meth:`start`).

    Args:
        sensors: the sensor, or one per arm; all arms must share the encoder resolution.
        n_arms: N.
    """

    def __init__(self, sensors: SensorParams | Sequence[SensorParams], n_arms: int) -> None:
        slist = [sensors] if isinstance(sensors, SensorParams) else list(sensors)
        if len(slist) not in (1, n_arms):
            raise ParamError(f"need one SensorParams or one per arm ({n_arms}), got "
                             f"{len(slist)}")
        if len({s.counts_per_rev for s in slist}) != 1:
            raise ParamError("every arm of a batch must have the same encoder counts_per_rev")
        self.sensors = slist if len(slist) == n_arms else slist * n_arms
        self.n = n_arms
        self.resolution_rad = slist[0].resolution_rad
        self.start(np.zeros((1, n_arms)))

    def noise(self, n_samples: int, seeds: Sequence[int]) -> np.ndarray:
        """Baseline Gaussian noise, (n_samples, N): arm k's from ``default_rng(seeds[k])``."""
        out = np.zeros((n_samples, self.n))
        for k, (s, seed) in enumerate(zip(self.sensors, seeds, strict=True)):
            if s.noise_std_rad > 0:
                out[:, k] = np.random.default_rng(seed).normal(0.0, s.noise_std_rad, n_samples)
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

    def read(self, j: int, angle_rad):
        """The reading at control sample j of the true angle(s) ``angle_rad`` (a float for
        one arm, else (N,))."""
        angle = np.ascontiguousarray(np.broadcast_to(np.asarray(angle_rad, dtype=float),
                                                     (self.n,)))
        _read_all(j, angle, self.noise_rad, self.resolution_rad, self.fresh, self.stuck,
                  self.good, self._out)
        return float(self._out[0]) if self.n == 1 else self._out.copy()
