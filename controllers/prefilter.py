"""The reference model as a controller-side setpoint prefilter (2-DOF control).

The model y'' = -2 zeta wn y' - wn^2 y + wn^2 r (``armsim.reference_model.ReferenceModel``) is
discretised exactly at the control period (zero-order hold on r, python-control's ``c2d`` of
the model's own state space, ``ReferenceModel.coefficients``). At sample k the prefilter gives
the model's state x_k, from which the setpoint y_m[k] = C x_k (and its velocity and
acceleration), then steps x_{k+1} = A x_k + B r_k: the recursion of
``ReferenceModel.simulate``, which ReferenceModelMSE is measured against. Its state starts at
rest at the first measured angle, as the metric's model starts at the first angle.

The recursion is ``armsim.reference_model``'s functions (``step_of``, ``output_of``, ...),
compiled here (``armsim.jit``) on the coefficient vector :attr:`ModelPrefilter.coefficients`;
:func:`advance_arm` keeps one arm's column of the state. Controllers that filter their
setpoint call these in their own compiled laws, and the methods here call the same functions
from Python (floats for one arm, (N,) arrays for N arms).
"""

from __future__ import annotations

import numpy as np

from armsim import reference_model as _rm
from armsim.jit import helper, kernel
from armsim.reference_model import ReferenceModel

N_COEFFICIENTS = _rm.N_COEFFICIENTS  # the coefficient vector's length
# state rows (one column per arm)
X0, X1, STARTED = range(3)
N_STATE = 3

_rest_of, _step_of = helper(_rm.rest_of), helper(_rm.step_of)  # inlined in advance_arm
output_of = kernel(_rm.output_of)  # y_m = C x (rad)
velocity_of = kernel(_rm.velocity_of)  # y_m' = C A_c x (rad/s)
acceleration_of = kernel(_rm.acceleration_of)  # y_m'' = C A_c^2 x + C A_c B_c r (rad/s^2)


@kernel
def advance_arm(c, s, i, reference_rad, measured_rad):
    """Arm i's model state (x0, x1) at this sample; the state then steps with r."""
    if s[STARTED, i] == 0.0:  # at rest at the first reading
        s[X0, i], s[X1, i] = _rest_of(c, measured_rad)
        s[STARTED, i] = 1.0
    x0, x1 = s[X0, i], s[X1, i]
    s[X0, i], s[X1, i] = _step_of(c, x0, x1, reference_rad)
    return x0, x1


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
        self.coefficients = self.k.vector()  # reference_model.COEFFICIENT_NAMES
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
