"""Second-order reference model y'' = -2 zeta wn y' - wn^2 y + wn^2 r, discretised by
python-control (zero-order hold on r) at a given sample time.

Defaults wn = 3 rad/s, zeta = 1 (critically damped) as in MATLAB's model-reference robot-arm
example. On the default arm a 1.4 rad reference step then needs a peak speed of
1.4 * wn / e = 1.5 rad/s, i.e. about 2 V of back-EMF plus friction and gravity at 0.5 kg:
far inside the 24 V supply, so the motor can follow the model at the nominal payload.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import control as ct
import numpy as np

from armsim.params import _check


@dataclass(frozen=True)
class ReferenceModel:
    natural_frequency_rad_s: float = 3.0
    damping_ratio: float = 1.0

    def __post_init__(self) -> None:
        _check("natural_frequency_rad_s", self.natural_frequency_rad_s, high=1e3)
        _check("damping_ratio", self.damping_ratio, high=10.0)

    def to_dict(self) -> dict:
        return asdict(self)

    def continuous(self) -> ct.StateSpace:
        wn, z = self.natural_frequency_rad_s, self.damping_ratio
        return ct.ss(ct.tf([wn**2], [1.0, 2 * z * wn, wn**2]))

    def discrete(self, dt_s: float) -> ct.StateSpace:
        return ct.c2d(self.continuous(), dt_s, method="zoh")

    def simulate(self, r: np.ndarray, dt_s: float, y0: float | None = None) -> np.ndarray:
        """Model output for r sampled every dt_s, from rest at y0 (default r[0])."""
        r = np.asarray(r, dtype=float)
        sysd = self.discrete(dt_s)
        a, b, c = np.asarray(sysd.A), np.asarray(sysd.B).ravel(), np.asarray(sysd.C).ravel()
        y0 = float(r[0]) if y0 is None else y0
        # steady state at y0: x = -(A - I)^-1 B y0
        x = np.linalg.solve(np.eye(len(b)) - a, b * y0)
        y = np.empty_like(r)
        for k, rk in enumerate(r):
            y[k] = c @ x
            x = a @ x + b * rk
        return y
