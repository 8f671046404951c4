"""The reference model as a controller-side setpoint prefilter (2-DOF control).

The model y'' = -2 zeta wn y' - wn^2 y + wn^2 r (``armsim.reference_model.ReferenceModel``) is
discretised exactly at the control period (zero-order hold on r, python-control's ``c2d`` of
the model's own state space, ``ReferenceModel.discrete``). At sample k the prefilter gives the
model's state x_k, from which the setpoint y_m[k] = C x_k (and its velocity y_m' = C A_c x_k
and acceleration y_m'' = C A_c^2 x_k + C A_c B_c r_k of the continuous realization, since
C B_c = 0), then steps x_{k+1} = A x_k + B r_k: the recursion of ``ReferenceModel.simulate``,
which ReferenceModelMSE is measured against. Its state starts at rest at the first measured
angle, as the metric's model starts at the first angle.

Floats for one arm, (N,) arrays for N arms (the same arithmetic; ``armsim.ops``).
"""

from __future__ import annotations

from armsim.reference_model import ReferenceModel


class ModelPrefilter:
    """The discrete reference model, advanced one control sample per call.

    Args:
        model: the reference model.
        dt_s: the control period (s) it is discretised at.
    """

    def __init__(self, model: ReferenceModel, dt_s: float) -> None:
        self.model, self.dt_s = model, float(dt_s)
        self.k = k = model.coefficients(self.dt_s)  # the one recursion (armsim.reference_model)
        # plain floats: the recursion runs on floats (one arm) or arrays (N arms)
        (self._a00, self._a01, self._a10, self._a11), (self._b0, self._b1) = k.a, k.b
        (self._c0, self._c1), (self._cv0, self._cv1) = k.c, k.cv
        (self._ca0, self._ca1), self._car = k.ca, k.car
        self._s0, self._s1 = k.rest  # rest at y: s * y
        self.reset()

    def reset(self) -> None:
        self._x0 = self._x1 = None  # the state; at rest at the first reading

    def advance(self, reference_rad, measured_rad) -> tuple:
        """The model's state (x0, x1) at this sample; the state then steps with r."""
        if self._x0 is None:
            self._x0, self._x1 = self._s0 * measured_rad, self._s1 * measured_rad
        x0, x1 = self._x0, self._x1
        self._x0, self._x1 = self.k.step(x0, x1, reference_rad)
        return x0, x1

    def output(self, x0, x1):
        """y_m = C x (rad)."""
        return self.k.output(x0, x1)

    def velocity(self, x0, x1):
        """y_m' = C A_c x (rad/s)."""
        return self.k.velocity(x0, x1)

    def acceleration(self, x0, x1, reference_rad):
        """y_m'' = C A_c^2 x + C A_c B_c r (rad/s^2), at the sample."""
        return self.k.acceleration(x0, x1, reference_rad)

    def next_velocity(self):
        """y_m' at the next sample (after :meth:`advance`), rad/s."""
        return self.velocity(self._x0, self._x1)
