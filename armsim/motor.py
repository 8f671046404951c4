"""Brushed DC motor with a gearhead, advanced by the exact zero-order-hold solution.

Armature circuit, with the joint speed omega held over one physics step of length h::

    L di/dt = v - R i - Ke N omega

has the exact solution i(t+h) = i_ss + (i(t) - i_ss) exp(-h R/L), i_ss = (v - Ke N omega)/R.
It is exact for any h, including h >> L/R (explicit Euler diverges once h > 2 L/R), *for the
speed held over the step*: the coupling to the arm, whose speed changes within the step, is
first order in h (``armsim.plant``). The joint torque over the step is N * eta * Kt times the
*mean* current over the step, which makes the impulse delivered to the arm exact for that
current:

    mean(i) = i_ss + (i(t) - i_ss) * (L/(R h)) * (1 - exp(-h R/L))

Voltage saturates at +-supply (``DCMotor.supply_voltage_v``: the parameters' supply, lowered
for a supply-sag fault). A non-finite voltage command (NaN, inf) is refused with a
ValueError: NaN would otherwise pass every comparison and reach MuJoCo, which silently zeroes
a NaN actuator input. The drive limits the current to +-I_max: when the exact update
would pass it, the current is held at the limit and the voltage reported is the one that holds
it there (R I_max + Ke N omega, itself within the supply).

One :class:`DCMotor` is one motor (state and constants Python floats) or N motors, one per
arm (numpy arrays); :meth:`DCMotor.step` is the same code for both (``armsim.ops``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from armsim.ops import ops_for
from armsim.params import MotorParams


def _constant(params: Sequence[MotorParams], value) -> float | np.ndarray:
    """A float when every motor shares it (cheaper against arrays), else one per motor."""
    values = [value(p) for p in params]
    return values[0] if len(set(values)) == 1 else np.array(values)


class DCMotor:
    """State (armature current, A) and the exact per-step update of one or N motors.

    Args:
        params: the motor, or one per arm (N motors; N = ``n_motors``).
        dt_s: physics step h (s) over which voltage and speed are held.
        n_motors: N; with one MotorParams and N > 1, N identical motors.
    """

    def __init__(self, params: MotorParams | Sequence[MotorParams], dt_s: float,
                 n_motors: int | None = None) -> None:
        plist = [params] if isinstance(params, MotorParams) else list(params)
        n = n_motors or len(plist)
        if len(plist) not in (1, n):
            raise ValueError(f"need one MotorParams or one per motor ({n}), got {len(plist)}")
        self.params = plist[0] if len(plist) == 1 else plist
        self.n = n
        self.dt_s = dt_s
        self._ops = ops_for(n)

        def decay(p: MotorParams) -> float:
            return math.exp(-dt_s / p.electrical_time_constant_s)

        self._decay = _constant(plist, decay)
        # mean of the decaying part over the step
        self._mean_gain = _constant(plist, lambda p: p.electrical_time_constant_s / dt_s
                                    * (1.0 - decay(p)))
        self._ke_n = _constant(plist, lambda p: p.back_emf_constant_v_s_per_rad * p.gear_ratio)
        self._resistance = _constant(plist, lambda p: p.resistance_ohm)
        self._limit = _constant(plist, lambda p: p.current_limit_a)
        self._torque_per_a = _constant(plist, lambda p: p.joint_torque_per_amp_nm_per_a)
        self._supply = _constant(plist, lambda p: p.supply_voltage_v)
        self.reset()

    def reset(self, current_a: float | np.ndarray = 0.0) -> None:
        """Zero the record of the last step; the current starts at ``current_a`` (A), within
        the drive's limit."""
        if np.any(np.abs(current_a) > self._limit):
            raise ValueError(f"initial current {current_a!r} A is beyond the drive's limit")
        zeros = self._ops.zeros(self.n)
        self.current_a = zeros + current_a
        self.voltage_v = zeros  # voltage actually applied over the last step
        self.torque_nm = zeros  # joint torque over the last step
        self.supply_voltage_v = self._supply  # the supply now (a sag lowers it)

    def step(self, voltage_v, omega_rad_s):
        """Advance one physics step; returns the joint torque (N*m) to apply over it.

        Args:
            voltage_v: commanded armature voltage (V), a float or one per motor.
            omega_rad_s: joint speed held over the step (rad/s), likewise.

        Raises:
            ValueError: ``voltage_v`` is NaN or infinite.
        """
        if not self._ops.all_finite(voltage_v):
            raise ValueError(f"motor voltage command must be finite, got {voltage_v!r} V")
        return self.advance(voltage_v, omega_rad_s)

    def advance(self, voltage_v, omega_rad_s):
        """:meth:`step` for a voltage already known to be finite."""
        ops = self._ops
        vmax = self.supply_voltage_v
        v = ops.clip(voltage_v, -vmax, vmax)
        emf = self._ke_n * omega_rad_s
        r_ohm = self._resistance
        i_ss = (v - emf) / r_ohm
        gap = self.current_a - i_ss
        i1 = i_ss + gap * self._decay
        i_mean = i_ss + gap * self._mean_gain
        ilim = self._limit
        # The mean lies between i(t) and i(t+h), and |i(t)| <= I_max (reset() and this step
        # keep it so): checking the end current suffices.
        hit = abs(i1) > ilim
        if ops.any(hit):  # the drive holds the current at its limit
            held = ops.where(i1 > 0, ilim, -ilim)
            i_mean = ops.where(hit, ops.clip(i_mean, -ilim, ilim), i_mean)
            v = ops.where(hit, ops.clip(r_ohm * held + emf, -vmax, vmax), v)
            i1 = ops.where(hit, held, i1)
        self.current_a = i1
        self.voltage_v = v
        self.torque_nm = self._torque_per_a * i_mean
        return self.torque_nm
