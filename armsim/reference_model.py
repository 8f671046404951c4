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
realization (A_c, B_c, C), since C B_c = 0); then x_{k+1} = A x_k + B r_k. Written once, as
the functions :func:`step_of`, :func:`output_of`, ... on the coefficient vector (indices
:data:`COEFFICIENT_NAMES`): Python runs them on floats (one arm) and (N,) arrays alike
(:class:`Coefficients`), numba compiles them for the controllers' laws
(``controllers.prefilter``) and the C export prints them from their source
(``controllers.codegen.inline``); so a batch's columns get the bits of single runs and the
controllers' setpoint is the metric's model output to the bit.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import cached_property, lru_cache

import numpy as np

from armsim.params import _check

# The coefficient vector: A (row by row), B, C, C A_c, C A_c^2, C A_c B_c, the rest state.
COEFFICIENT_NAMES = ("A00", "A01", "A10", "A11", "B0", "B1", "C0", "C1", "CV0", "CV1", "CA0",
                     "CA1", "CAR", "S0", "S1")
A00, A01, A10, A11, B0, B1, C0, C1, CV0, CV1, CA0, CA1, CAR, S0, S1 = range(15)
N_COEFFICIENTS = len(COEFFICIENT_NAMES)


def rest_of(c, y):
    """The state at rest at the output y: (I - A)^-1 B y."""
    return c[S0] * y, c[S1] * y


def step_of(c, x0, x1, r):
    """x_{k+1} = A x_k + B r_k."""
    return c[A00] * x0 + c[A01] * x1 + c[B0] * r, c[A10] * x0 + c[A11] * x1 + c[B1] * r


def output_of(c, x0, x1):
    """y_m = C x (rad)."""
    return c[C0] * x0 + c[C1] * x1


def velocity_of(c, x0, x1):
    """y_m' = C A_c x (rad/s)."""
    return c[CV0] * x0 + c[CV1] * x1


def acceleration_of(c, x0, x1, r):
    """y_m'' = C A_c^2 x + C A_c B_c r (rad/s^2)."""
    return c[CA0] * x0 + c[CA1] * x1 + c[CAR] * r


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

    @cached_property
    def values(self) -> tuple[float, ...]:
        """All of them as one tuple of floats, in the order of :data:`COEFFICIENT_NAMES`."""
        return (*self.a, *self.b, *self.c, *self.cv, *self.ca, self.car, *self.rest)

    def at_rest(self, y):
        """The state at rest at the output y, for a float or an (N,) array."""
        return rest_of(self.values, y)

    def step(self, x0, x1, r):
        """x_{k+1} = A x_k + B r_k, for floats or (N,) arrays."""
        return step_of(self.values, x0, x1, r)

    def output(self, x0, x1):
        return output_of(self.values, x0, x1)

    def velocity(self, x0, x1):
        return velocity_of(self.values, x0, x1)

    def acceleration(self, x0, x1, r):
        return acceleration_of(self.values, x0, x1, r)

    def vector(self) -> np.ndarray:
        """:attr:`values` as a float64 array (what the compiled laws read)."""
        return np.array(self.values)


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
        x0, x1 = k.at_rest(y0)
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
