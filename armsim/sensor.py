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

from armsim.ops import ops_for
from armsim.params import ParamError, SensorParams


class Encoder:
    """Readings of one or N arms for one run (see the module docstring).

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
        self._ops = ops_for(n_arms)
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
        whether the reading is fresh, and a frozen reading where dropped (NaN: hold). Sets
        :meth:`read` for the run."""
        one = self.n == 1
        noise = noise_rad[:, 0].tolist() if one else noise_rad
        q, ops = self.resolution_rad, self._ops
        floor, where = ops.floor, ops.where

        def quantised(j: int, angle_rad):
            y = angle_rad + noise[j]
            return floor(y / q + 0.5) * q if q else y

        if fresh is None or bool(np.all(fresh)):
            self.read = quantised
            return
        fresh_j = fresh[:, 0].tolist() if one else fresh
        stuck = stuck_rad[:, 0].tolist() if one else stuck_rad
        good = ops.full(self.n, np.nan)  # the last reading that was not dropped

        def with_dropouts(j: int, angle_rad):
            nonlocal good
            y = quantised(j, angle_rad)
            f, s = fresh_j[j], stuck[j]
            good = where(f | (good != good), y, good)
            return where(f, y, where(s != s, good, s))

        self.read = with_dropouts

    def read(self, j: int, angle_rad):
        """The reading at control sample j of the true angle(s) ``angle_rad`` (set by
        :meth:`start` for each run)."""
        raise RuntimeError("Encoder.start() first")
