"""The reference model as a controller-side setpoint prefilter (2-DOF control).

The model y'' = -2 zeta wn y' - wn^2 y + wn^2 r (``armsim.reference_model.ReferenceModel``) is
discretised exactly at the control period (zero-order hold on r, python-control's ``c2d`` of
the model's own state space, ``ReferenceModel.discrete``). At sample k the prefilter gives the
model's state x_k, from which the setpoint y_m[k] = C x_k (and its velocity y_m' = C A_c x_k
and acceleration y_m'' = C A_c^2 x_k + C A_c B_c r_k of the continuous realization, since
C B_c = 0), then steps x_{k+1} = A x_k + B r_k: the recursion of ``ReferenceModel.simulate``,
which ReferenceModelMSE is measured against. Its state starts at rest at the first measured
angle, as the metric's model starts at the first angle.

The law is :func:`advance_arm` and the three read-outs (compiled, ``armsim.jit``), on the
coefficient vector :attr:`ModelPrefilter.coefficients` and one arm's column of the state;
controllers that filter their setpoint call them in their own compiled laws, and the methods
here call the same functions from Python (floats for one arm, (N,) arrays for N arms).
"""

from __future__ import annotations

import numpy as np

from armsim.jit import kernel
from armsim.reference_model import ReferenceModel

# ModelPrefilter.coefficients entries
A00, A01, A10, A11, B0, B1, C0, C1, CV0, CV1, CA0, CA1, CAR, S0, S1 = range(15)
N_COEFFICIENTS = 15
# state rows (one column per arm)
X0, X1, STARTED = range(3)
N_STATE = 3


@kernel
def advance_arm(c, s, i, reference_rad, measured_rad):
    """Arm i's model state (x0, x1) at this sample; the state then steps with r."""
    if s[STARTED, i] == 0.0:  # at rest at the first reading
        s[X0, i], s[X1, i], s[STARTED, i] = c[S0] * measured_rad, c[S1] * measured_rad, 1.0
    x0, x1 = s[X0, i], s[X1, i]
    s[X0, i] = c[A00] * x0 + c[A01] * x1 + c[B0] * reference_rad
    s[X1, i] = c[A10] * x0 + c[A11] * x1 + c[B1] * reference_rad
    return x0, x1


@kernel
def output_of(c, x0, x1):
    """y_m = C x (rad)."""
    return c[C0] * x0 + c[C1] * x1


@kernel
def velocity_of(c, x0, x1):
    """y_m' = C A_c x (rad/s)."""
    return c[CV0] * x0 + c[CV1] * x1


@kernel
def acceleration_of(c, x0, x1, reference_rad):
    """y_m'' = C A_c^2 x + C A_c B_c r (rad/s^2)."""
    return c[CA0] * x0 + c[CA1] * x1 + c[CAR] * reference_rad


@kernel
def _advance_all(c, s, reference, measured, out) -> None:
    for i in range(reference.size):
        out[0, i], out[1, i] = advance_arm(c, s, i, reference[i], measured[i])


class ModelPrefilter:
    """The discrete reference model, advanced one control sample per call.

    Args:
        model: the reference model.
        dt_s: the control period (s) it is discretised at.
    """

    def __init__(self, model: ReferenceModel, dt_s: float) -> None:
        self.model, self.dt_s = model, float(dt_s)
        self.k = model.coefficients(self.dt_s)  # the one recursion (armsim.reference_model)
        self.coefficients = self.k.vector()  # in the order of A00 ... S1 above
        # the state, one column per arm (sized at the first sample unless a controller that
        # composes this one points it into its own state)
        self.state = np.zeros((N_STATE, 0))
        self.reset()

    def reset(self) -> None:
        self.state[:] = 0.0  # at rest at the first reading

    def _state_for(self, n: int) -> np.ndarray:
        if self.state.shape[1] != n:
            self.state = np.zeros((N_STATE, n))
        return self.state

    def advance(self, reference_rad, measured_rad) -> tuple:
        """The model's state (x0, x1) at this sample; the state then steps with r."""
        y = np.asarray(measured_rad, dtype=float)
        n = max(y.size, np.size(reference_rad))
        shape = np.broadcast_shapes(y.shape, np.shape(reference_rad))
        out = np.zeros((2, n))
        _advance_all(self.coefficients, self._state_for(n),
                     np.ascontiguousarray(np.broadcast_to(reference_rad, (n,)), dtype=float),
                     np.ascontiguousarray(np.broadcast_to(y, (n,))), out)
        if not shape:
            return float(out[0, 0]), float(out[1, 0])
        return out[0].reshape(shape), out[1].reshape(shape)

    def output(self, x0, x1):
        """y_m = C x (rad)."""
        return output_of(self.coefficients, x0, x1)

    def velocity(self, x0, x1):
        """y_m' = C A_c x (rad/s)."""
        return velocity_of(self.coefficients, x0, x1)

    def acceleration(self, x0, x1, reference_rad):
        """y_m'' = C A_c^2 x + C A_c B_c r (rad/s^2), at the sample."""
        return acceleration_of(self.coefficients, x0, x1, reference_rad)

    def next_velocity(self):
        """y_m' at the next sample (after :meth:`advance`), rad/s."""
        x0, x1 = self.state[X0], self.state[X1]
        if x0.size == 1:
            return self.velocity(float(x0[0]), float(x1[0]))
        return self.velocity(x0.copy(), x1.copy())
