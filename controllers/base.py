"""The controller interface.

A controller is sampled every ``dt_s`` by the plant's rollout (``armsim.plant.Plant.run``):
``compute(t_s, reference_rad, measured_rad)`` returns the armature voltage, held until the
next sample. For one arm the arguments and the result are floats. A controller that accepts
``n_arms=N`` in its constructor is vectorised: it takes and returns (N,) arrays and drives N
arms of one batched plant at once. The experiment layer runs one copy per arm of any other
(``controllers.registry.PerArm``). The laws of this package are written with
``armsim.ops`` so that the same code serves both (``controllers.pid``).
"""

from __future__ import annotations

import abc


class Controller(abc.ABC):
    """A voltage controller sampled every ``dt_s``.

    Args:
        dt_s: sample time (s); the plant calls :meth:`compute` at this period and holds the
            voltage in between.
        voltage_limit_v: the supply voltage; outputs are clipped to +-this.
    """

    name = "controller"

    def __init__(self, dt_s: float, voltage_limit_v: float) -> None:
        if not (isinstance(dt_s, int | float) and dt_s > 0):
            raise ValueError(f"controller dt_s must be > 0, got {dt_s!r}")
        if not (isinstance(voltage_limit_v, int | float) and voltage_limit_v > 0):
            raise ValueError(f"voltage_limit_v must be > 0, got {voltage_limit_v!r}")
        self.dt_s = float(dt_s)
        self.voltage_limit_v = float(voltage_limit_v)

    @abc.abstractmethod
    def reset(self) -> None:
        """Forget all internal state (integrators, filters, delays)."""

    @abc.abstractmethod
    def compute(self, t_s: float, reference_rad, measured_rad):
        """Armature voltage (V), within +-voltage_limit_v."""

    def _row(self, row: int):
        """Row ``row`` of a compiled law's state (``self.state``, one column per arm): a float
        for one arm, a copy for N."""
        x = self.state[row]
        return float(x[0]) if self.n_arms == 1 else x.copy()

    def describe(self) -> dict:
        """Configuration for the manifest."""
        return {"name": self.name, "dt_s": self.dt_s, "voltage_limit_v": self.voltage_limit_v}
