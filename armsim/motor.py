"""Brushed DC motor with a gearhead, advanced by the exact zero-order-hold solution.

Armature circuit, with the joint speed omega held over one physics step of length h::

    L di/dt = v - R i - Ke N omega

has the exact solution i(t+h) = i_ss + (i(t) - i_ss) exp(-h R/L), i_ss = (v - Ke N omega)/R.
It is exact for any h, including h >> L/R (explicit Euler diverges once h > 2 L/R). The joint
torque over the step is N * eta * Kt times the *mean* current over the step, which makes the
impulse delivered to the arm exact too:

    mean(i) = i_ss + (i(t) - i_ss) * (L/(R h)) * (1 - exp(-h R/L))

Voltage saturates at +-supply (``DCMotor.supply_voltage_v``: the parameters' supply, lowered
for a supply-sag fault). A non-finite voltage command (NaN, inf) is refused with a
ValueError: NaN would otherwise pass every comparison and reach MuJoCo, which silently zeroes
a NaN actuator input. The drive limits the current to +-I_max: when the exact update
would pass it, the current is held at the limit and the voltage reported is the one that holds
it there (R I_max + Ke N omega, itself within the supply).
"""

from __future__ import annotations

import math

from armsim.params import MotorParams


class DCMotor:
    """State (armature current) and the exact per-step update.

    Args:
        params: motor, gearhead and drive parameters.
        dt_s: physics step h (s) over which voltage and speed are held.
    """

    def __init__(self, params: MotorParams, dt_s: float) -> None:
        self.params = params
        self.dt_s = dt_s
        p = params
        tau = p.electrical_time_constant_s
        self._decay = math.exp(-dt_s / tau)
        self._mean_gain = tau / dt_s * (1.0 - self._decay)  # mean of the decaying part
        self._ke_n = p.back_emf_constant_v_s_per_rad * p.gear_ratio  # V*s/rad at the joint
        self._torque_per_a = p.joint_torque_per_amp_nm_per_a
        self.current_a = 0.0
        self.voltage_v = 0.0  # voltage actually applied over the last step
        self.torque_nm = 0.0  # joint torque over the last step
        self.supply_voltage_v = p.supply_voltage_v  # the supply now (a sag lowers it)

    def reset(self, current_a: float = 0.0) -> None:
        self.current_a = current_a
        self.voltage_v = 0.0
        self.torque_nm = 0.0
        self.supply_voltage_v = self.params.supply_voltage_v

    def step(self, voltage_v: float, omega_rad_s: float) -> float:
        """Advance one physics step; returns the joint torque (N*m) to apply over it.

        Raises:
            ValueError: ``voltage_v`` is NaN or infinite.
        """
        if not -math.inf < voltage_v < math.inf:
            raise ValueError(f"motor voltage command must be finite, got {voltage_v!r} V")
        p = self.params
        vmax = self.supply_voltage_v
        v = vmax if voltage_v > vmax else (-vmax if voltage_v < -vmax else voltage_v)
        emf = self._ke_n * omega_rad_s
        i0 = self.current_a
        i_ss = (v - emf) / p.resistance_ohm
        i1 = i_ss + (i0 - i_ss) * self._decay
        i_mean = i_ss + (i0 - i_ss) * self._mean_gain
        ilim = p.current_limit_a
        if i1 > ilim or i1 < -ilim or i_mean > ilim or i_mean < -ilim:
            i1 = ilim if i1 > 0 else -ilim
            i_mean = max(-ilim, min(ilim, i_mean))
            v = max(-vmax, min(vmax, p.resistance_ohm * i1 + emf))
        self.current_a = i1
        self.voltage_v = v
        self.torque_nm = self._torque_per_a * i_mean
        return self.torque_nm
