"""Second-order reference model y'' = -2 zeta wn y' - wn^2 y + wn^2 r, discretised with a
zero-order hold on r at a given sample time (the matrix exponential python-control's ``c2d``
takes, on its realization, without importing it: ``tests/test_reference_model.py`` checks
the bits): the one recursion every user of the model runs (the metric's model output, the
2-DOF and neural controllers' setpoint prefilter, the Gymnasium observation, the study ANN's
training targets).

Defaults wn = 3 rad/s, zeta = 1 (critically damped) as in MATLAB's model-reference robot-arm
example. On the default arm a 1.4 rad reference step then needs a peak speed of
1.4 * wn / e = 1.5 rad/s, i.e. about 2 V of back-EMF plus friction and gravity at 0.5 kg:
far inside the 24 V supply, so the motor can follow the model at the nominal payload.

At sample k, with the model's state x_k: the output y_m[k] = C x_k (and its speed
y_m' = C A_c x_k and acceleration y_m'' = C A_c^2 x_k + C A_c B_c r_k of the continuous
realization (A_c, B_c, C), since C B_c = 0); then x_{k+1} = A x_k + B r_k. Written once, in
:meth:`Coefficients.step`, for floats (one arm) and (N,) arrays alike, elementwise, so a
batch's columns get the bits of single runs and the controllers' setpoint is the metric's
model output to the bit.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import lru_cache

import numpy as np

from armsim.params import _check


@dataclass(frozen=True)
class Coefficients:
    """The discrete model at one sample time, as plain floats (see the module docstring):
    ``a`` (a00, a01, a10, a11), ``b`` (b0, b1), ``c`` (c0, c1) for the output, ``cv`` for the
    speed, ``ca`` and ``car`` for the acceleration, and ``rest`` (s0, s1): the state at rest
    at an output y is rest * y."""

    a: tuple[float, float, float, float]
    b: tuple[float, float]
    c: tuple[float, float]
    cv: tuple[float, float]
    ca: tuple[float, float]
    car: float
    rest: tuple[float, float]

    def step(self, x0, x1, r):
        """x_{k+1} = A x_k + B r_k, for floats or (N,) arrays."""
        a00, a01, a10, a11 = self.a
        b0, b1 = self.b
        return a00 * x0 + a01 * x1 + b0 * r, a10 * x0 + a11 * x1 + b1 * r

    def output(self, x0, x1):
        return self.c[0] * x0 + self.c[1] * x1

    def velocity(self, x0, x1):
        return self.cv[0] * x0 + self.cv[1] * x1

    def acceleration(self, x0, x1, r):
        return self.ca[0] * x0 + self.ca[1] * x1 + self.car * r

    def vector(self) -> np.ndarray:
        """All of them in one float64 array: a (4), b, c, cv, ca, car, rest (the layout of
        ``controllers.prefilter``'s compiled recursion, the same expressions as above)."""
        return np.array([*self.a, *self.b, *self.c, *self.cv, *self.ca, self.car, *self.rest])


@dataclass(frozen=True)
class ReferenceModel:
    natural_frequency_rad_s: float = 3.0
    damping_ratio: float = 1.0

    def __post_init__(self) -> None:
        _check("natural_frequency_rad_s", self.natural_frequency_rad_s, high=1e3)
        _check("damping_ratio", self.damping_ratio, high=10.0)

    def to_dict(self) -> dict:
        return asdict(self)

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A_c, B_c, C) of python-control's realization of wn^2 / (s^2 + 2 zeta wn s + wn^2)
        (``ct.ss(ct.tf(...))``: controllable canonical form)."""
        wn, z = self.natural_frequency_rad_s, self.damping_ratio
        return (np.array([[-(2 * z * wn), -(wn**2)], [1.0, 0.0]]), np.array([1.0, 0.0]),
                np.array([0.0, wn**2]))

    def continuous(self):
        """The model as a python-control state space (imported on use)."""
        import control as ct

        wn, z = self.natural_frequency_rad_s, self.damping_ratio
        return ct.ss(ct.tf([wn**2], [1.0, 2 * z * wn, wn**2]))

    def coefficients(self, dt_s: float) -> Coefficients:
        """The discrete model at ``dt_s`` (computed once per model and sample time)."""
        return _coefficients(self, float(dt_s))

    def simulate(self, r: np.ndarray, dt_s: float, y0: float | None = None) -> np.ndarray:
        """The model's output for r sampled every dt_s (n,) or (n, N), from rest at y0
        (default r[0])."""
        k = self.coefficients(dt_s)
        r = np.asarray(r, dtype=float)
        y0 = r[0] if y0 is None else y0
        out = np.empty_like(r)
        rows = r.tolist() if r.ndim == 1 else r  # one arm: Python floats, fast
        x0, x1 = k.rest[0] * y0, k.rest[1] * y0
        for i, ri in enumerate(rows):
            out[i] = k.output(x0, x1)
            x0, x1 = k.step(x0, x1, ri)
        return out


@lru_cache(maxsize=64)
def _coefficients(model: ReferenceModel, dt_s: float) -> Coefficients:
    from scipy.linalg import expm

    ac, bc, cc = model.matrices()
    em = np.zeros((3, 3))  # scipy.signal.cont2discrete's zero-order hold, as c2d calls it
    em[:2, :2], em[:2, 2] = ac, bc
    ms = expm(dt_s * em)[:2, :]
    a, b = ms[:, :2], ms[:, 2]
    return Coefficients(tuple(a.ravel().tolist()), tuple(b.tolist()), tuple(cc.tolist()),
                        tuple((cc @ ac).tolist()), tuple((cc @ ac @ ac).tolist()),
                        float(cc @ ac @ bc),
                        tuple(np.linalg.solve(np.eye(2) - a, b).tolist()))
