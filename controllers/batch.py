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
        self._y_prev = measured_rad  # the simulation passes a fresh array each sample
        inc = self.ki * e * self.dt_s
        u = self.kp * e + self._integral + inc + self._d
        vmax = self.voltage_limit_v
        # conditional integration, as PID.compute: no growth deeper into a saturation
        blocked = (np.abs(u) > vmax) & (inc * u > 0)
        self._integral = self._integral + np.where(blocked, 0.0, inc)
        return np.minimum(np.maximum(u, -vmax), vmax)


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


class BatchANN:
    """N copies of one neural controller (``controllers.ann.policy.ANNController``), each
    with its own delay lines, recomputing at the controller's sample instants, vectorised."""

    name = "ann"

    def __init__(self, n: int, controller) -> None:
        from controllers.ann.policy import SAMPLE_EPS_S

        self.n, self.c, self._eps = n, controller, SAMPLE_EPS_S
        self.dt_s = controller.dt_s
        self.reset()

    def reset(self) -> None:
        c = self.c
        self._r = self._y = None
        self._u = np.zeros((self.n, c.nu))
        self._k = 0
        self._held = np.zeros(self.n)

    def compute(self, t_s: float, reference_rad: np.ndarray, measured_rad: np.ndarray
                ) -> np.ndarray:
        import math

        c = self.c
        if t_s < self._k * c.sample_time_s - self._eps:
            return self._held
        self._k = max(self._k + 1, math.floor(t_s / c.sample_time_s + 1e-9) + 1)
        r, y = np.asarray(reference_rad, float), np.asarray(measured_rad, float)
        if self._r is None:
            self._r = np.repeat(r[:, None], c.nr, axis=1)
            self._y = np.repeat(y[:, None], c.ny, axis=1)
        else:
            self._r = np.concatenate([r[:, None], self._r[:, :-1]], axis=1)
            self._y = np.concatenate([y[:, None], self._y[:, :-1]], axis=1)
        x = np.concatenate([self._r, self._y, self._u], axis=1)
        z = x @ c.w1.T + c.b1
        from controllers.ann.policy import activate

        u = c.supply_voltage_v * np.tanh(activate(z, c.activation) @ c.w2 + c.b2)
        u = np.clip(u, -c.voltage_limit_v, c.voltage_limit_v)
        if c.nu:
            self._u = np.concatenate([u[:, None], self._u[:, :-1]], axis=1)
        self._held = u
        return u
