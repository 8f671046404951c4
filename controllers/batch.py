"""Vectorised controllers for ``armsim.batch.BatchSim``: the same arithmetic as the scalar
controllers, elementwise over arms, so arm k matches a single-arm run."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from controllers.pid import PID


class BatchPID:
    """N independent PIDs (gains may differ per arm) with the arithmetic of ``PID.compute``."""

    name = "pid"

    def __init__(self, n: int, dt_s: float, voltage_limit_v: float, kp=25.0, ki=17.0, kd=11.0,
                 derivative_filter_s: float = 0.005) -> None:
        # one scalar PID validates the settings and gives the filter constants
        kp, ki, kd = (np.broadcast_to(np.asarray(g, float), (n,)).copy() for g in (kp, ki, kd))
        for j in range(n):
            PID(dt_s, voltage_limit_v, kp[j], ki[j], kd[j], derivative_filter_s)
        self.n, self.dt_s, self.voltage_limit_v = n, float(dt_s), float(voltage_limit_v)
        self.kp, self.ki, self.kd = kp, ki, kd
        tau = float(derivative_filter_s)
        self._d_keep = tau / (tau + self.dt_s)
        self._d_gain = kd / (tau + self.dt_s)
        self.reset()

    def reset(self) -> None:
        self._integral = np.zeros(self.n)
        self._d = np.zeros(self.n)
        self._y_prev: np.ndarray | None = None

    def compute(self, t_s: float, reference_rad: np.ndarray, measured_rad: np.ndarray
                ) -> np.ndarray:
        e = reference_rad - measured_rad
        y_prev = measured_rad if self._y_prev is None else self._y_prev
        self._d = self._d_keep * self._d - self._d_gain * (measured_rad - y_prev)
        self._y_prev = measured_rad.copy()
        inc = self.ki * e * self.dt_s
        u = self.kp * e + self._integral + inc + self._d
        vmax = self.voltage_limit_v
        high, low = u > vmax, u < -vmax
        grow = ~(high | low) | (high & (inc < 0)) | (low & (inc > 0))
        self._integral = np.where(grow, self._integral + inc, self._integral)
        return np.where(high, vmax, np.where(low, -vmax, u))


class Stacked:
    """Several batch controllers side by side, each driving a contiguous block of arms."""

    def __init__(self, parts: Sequence) -> None:
        self.parts = list(parts)
        self.n = sum(p.n for p in self.parts)
        self._slices, start = [], 0
        for p in self.parts:
            self._slices.append(slice(start, start + p.n))
            start += p.n

    def reset(self) -> None:
        for p in self.parts:
            p.reset()

    def compute(self, t_s: float, reference_rad: np.ndarray, measured_rad: np.ndarray
                ) -> np.ndarray:
        out = np.empty(self.n)
        for p, s in zip(self.parts, self._slices, strict=True):
            out[s] = p.compute(t_s, reference_rad[s], measured_rad[s])
        return out
