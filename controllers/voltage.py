"""Open-loop voltage: a constant, or a profile of (time_s, volts) held piecewise constant."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from controllers.base import Controller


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

    def reset(self) -> None:
        pass

    def compute(self, t_s: float, reference_rad: float, measured_rad: float) -> float:
        if self.profile is None:
            v = self.volts
        else:
            k = int(np.searchsorted(self.profile[:, 0], t_s, side="right")) - 1
            v = 0.0 if k < 0 else float(self.profile[k, 1])
        return max(-self.voltage_limit_v, min(self.voltage_limit_v, v))

    def describe(self) -> dict:
        prof = None if self.profile is None else self.profile.tolist()
        return {**super().describe(), "volts": self.volts, "profile": prof}
