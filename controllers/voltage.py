"""Open-loop voltage: a constant, or a profile of (time_s, volts) held piecewise constant.

The law is :func:`_voltage_entry`, compiled: the plant's compiled loop samples it
(:meth:`OpenLoopVoltage.compiled_law`), so a run of a long profile (a record replayed by
``armsim.training.identify``) never returns to Python, and :meth:`OpenLoopVoltage.compute`
calls it."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import carray

from armsim.jit import CompiledLaw, LawCall, controller_cfunc
from controllers.base import Controller

LIMIT, VOLTS, N_POINTS = range(3)  # params: these, then the profile's times and volts


def _voltage_entry(n, t_s, reference, measured, volts, params, state):
    head = carray(params, 3)
    m = int(head[N_POINTS])
    v = head[VOLTS]
    if m > 0:
        p = carray(params, 3 + 2 * m)
        k = np.searchsorted(p[3:3 + m], t_s, side="right") - 1
        v = 0.0 if k < 0 else p[3 + m + k]
    lim = head[LIMIT]
    v = v if v < lim else lim  # max(-lim, min(lim, v)) as Python's (NaN gives lim)
    v = v if v > -lim else -lim
    out = carray(volts, n)
    for i in range(n):
        out[i] = v


_VOLTAGE_CFUNC = controller_cfunc(_voltage_entry)


class OpenLoopVoltage(Controller):
    """Applies a constant voltage, or a piecewise-constant profile, ignoring the measurement.

    Args:
        dt_s, voltage_limit_v: as for every controller.
        volts: the constant (V), used when ``profile`` is None.
        profile: ``[(t0_s, v0), (t1_s, v1), ...]``: v_k from t_k on (0 V before t0).
    """

    name = "voltage"

    def __init__(self, dt_s: float, voltage_limit_v: float, volts: float = 0.0,
                 profile: Sequence[tuple[float, float]] | None = None) -> None:
        super().__init__(dt_s, voltage_limit_v)
        if not math.isfinite(volts):
            raise ValueError(f"volts must be finite, got {volts!r}")
        self.volts = float(volts)
        self.profile = None
        if profile is not None:
            arr = np.asarray(profile, dtype=float)
            if arr.ndim != 2 or arr.shape[1] != 2 or np.any(np.diff(arr[:, 0]) <= 0):
                raise ValueError("profile must be (time_s, volts) pairs with increasing times")
            self.profile = arr
        self._call: LawCall | None = None

    def reset(self) -> None:
        pass

    def compute(self, t_s: float, reference_rad: float, measured_rad: float) -> float:
        """The law's voltage at ``t_s`` (one for every arm)."""
        if self._call is None:
            self._call = LawCall(self.compiled_law(), 1)
        return self._call(t_s, 0.0, 0.0)

    def compiled_law(self) -> CompiledLaw:
        """:func:`_voltage_entry` on this controller's limit, constant and profile."""
        prof = np.zeros((0, 2)) if self.profile is None else self.profile
        params = np.concatenate([[self.voltage_limit_v, self.volts, len(prof)],
                                 prof[:, 0], prof[:, 1]])
        return CompiledLaw(_VOLTAGE_CFUNC(), np.ascontiguousarray(params), np.zeros(1))

    def describe(self) -> dict:
        prof = None if self.profile is None else self.profile.tolist()
        return {**super().describe(), "volts": self.volts, "profile": prof}
