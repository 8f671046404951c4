"""The common controller interface: ``reset()`` and volts from reference and measurement."""

from __future__ import annotations

import abc


class Controller(abc.ABC):
    """A voltage controller sampled every ``dt_s`` by the simulation.

    Args:
        dt_s: sample time (s); the simulation calls :meth:`compute` at this period and holds
            the voltage in between.
        voltage_limit_v: the supply voltage; outputs are clipped to +-this.
    """

    name = "controller"

    def __init__(self, dt_s: float, voltage_limit_v: float) -> None:
        if not dt_s > 0:
            raise ValueError(f"controller dt_s must be > 0, got {dt_s!r}")
        if not voltage_limit_v > 0:
            raise ValueError(f"voltage_limit_v must be > 0, got {voltage_limit_v!r}")
        self.dt_s = float(dt_s)
        self.voltage_limit_v = float(voltage_limit_v)

    @abc.abstractmethod
    def reset(self) -> None:
        """Forget all internal state (integrators, filters, delays)."""

    @abc.abstractmethod
    def compute(self, t_s: float, reference_rad: float, measured_rad: float) -> float:
        """Armature voltage (V), within +-voltage_limit_v."""

    def describe(self) -> dict:
        """Configuration for the manifest."""
        return {"name": self.name, "dt_s": self.dt_s, "voltage_limit_v": self.voltage_limit_v}
