"""The few operations a law needs beyond arithmetic, for one arm (Python floats) or N arms
(numpy arrays of shape (N,)).

The per-step laws (motor, encoder, the built-in controllers) are compiled functions of one
arm (``armsim.jit``); the laws that run once per control period outside the plant (the
task's observation and reward, ``armsim.envs.task``) are written once with arithmetic,
comparisons, ``&``/``|`` on the comparisons' results, ``abs`` and these helpers. Given floats
such a law runs as plain Python; given arrays it runs elementwise. :data:`SCALAR` and
:data:`ARRAY` give the same results to the last bit on the same inputs
(``tests/test_plant.py``), so an arm of a batch follows exactly the law of a single arm.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np


def _clip(x: float, low: float, high: float) -> float:
    return low if x < low else (high if x > high else x)


def _where(condition: bool, a: float, b: float) -> float:
    return a if condition else b


def _array_clip(x, low, high):
    return np.minimum(np.maximum(x, low), high)


def _array_finite(x) -> bool:
    finite = np.isfinite(x)
    return np.count_nonzero(finite) == finite.size


# count_nonzero is one C call; ndarray.all/any go through a Python-level wrapper (about 1 us
# of a batched step each)
def _array_all(x) -> bool:
    return np.count_nonzero(x) == x.size


def _array_any(x) -> bool:
    return np.count_nonzero(x) > 0


def _scalar_zeros(n: int) -> float:
    return 0.0


def _scalar_full(n: int, value) -> float:
    return float(value)


def _array_zeros(n: int) -> np.ndarray:
    return np.zeros(n)


def _array_full(n: int, value) -> np.ndarray:
    return np.full(n, value, dtype=float)


# Module-level functions only (no lambdas): a law object holding these pickles, so a
# controller can travel to a worker process (armsim.shards.ShardWorkers).
SCALAR = SimpleNamespace(
    name="scalar",
    clip=_clip,  # x clipped to [low, high]
    where=_where,  # a where condition, else b
    floor=math.floor,
    all_finite=math.isfinite,  # every value finite (NaN and inf fail)
    all=bool,  # every condition true
    any=bool,  # any of the conditions true
    zeros=_scalar_zeros,
    full=_scalar_full,
)
ARRAY = SimpleNamespace(
    name="array",
    clip=_array_clip,
    where=np.where,
    floor=np.floor,
    all_finite=_array_finite,
    all=_array_all,
    any=_array_any,
    zeros=_array_zeros,
    full=_array_full,
)


def ops_for(n_arms: int) -> SimpleNamespace:
    """:data:`SCALAR` for one arm, :data:`ARRAY` for more."""
    return SCALAR if n_arms == 1 else ARRAY


def per_arm(value, n_arms: int, name: str = "value"):
    """A float for one arm, else an array of N (``value`` a scalar or one per arm)."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return float(arr) if n_arms == 1 else np.full(n_arms, float(arr))
    if arr.shape != (n_arms,):
        raise ValueError(f"{name}: need one value or one per arm ({n_arms}), got shape "
                         f"{arr.shape}")
    return float(arr[0]) if n_arms == 1 else arr.copy()
