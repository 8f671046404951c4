"""Cascaded P position / P velocity law with a two-sample velocity estimate and an optional
one-sample output delay: the EMPS benchmark's controller (Janot, Gautier, Brunot 2019), read
block by block from its Simulink model ``Simulink_EMPS_Rigide.slx``::

    u_k = kv (kp (r_k - y_k) - (y_k - y_{k-2}) / (2 dt))
    out_k = clip(u_{k-d}, -u_max, u_max),   d = 0 or 1

In the model: ``Sum1`` (r - y), ``gain kp``; the measured position through ``filter``
(FIR [0.5 0.5]) and ``derivative`` ([1 -1] / tec), which together are the central difference
(y_k - y_{k-2}) / (2 dt); ``Sum2`` (kp e - velocity), ``gain kv``, ``Unit Delay`` (d = 1,
initial output 0) and ``sat_vir`` (+-viradm, 10 V). Units: kp in 1/s (a velocity setpoint per
position error), kv in output units per (position unit / s) (EMPS: V/(m/s); through the
project's 1 m <-> 1 rad analogy, V*s/rad). Before two readings exist the missing ones are the
first (no velocity at the start).

One law for one arm and for N arms (gains per arm): :func:`cascade_arm`, compiled
(``armsim.jit``); the plant's compiled loop samples it through :meth:`CascadePP.compiled_law`
and :meth:`CascadePP.compute` calls the same C entry.
"""

from __future__ import annotations

import numpy as np
from numba import carray

from armsim.jit import CompiledLaw, LawCall, clip, controller_cfunc, kernel
from armsim.ops import per_arm
from controllers.base import Controller
from controllers.pid import check_gain

# CascadePP.params rows and CascadePP.state rows (one column per arm)
KP, KV, DT, VMAX, DELAY = range(5)
N_PARAMS = 5
Y1, Y2, U_PREV, STARTED = range(4)
N_STATE = 4


@kernel
def cascade_arm(p, s, i, reference, measured):
    """Arm i's output for one sample: the law of the module docstring on the params ``p``
    and the state ``s`` (rows above)."""
    if s[STARTED, i] == 0.0:
        s[Y1, i], s[Y2, i], s[STARTED, i] = measured, measured, 1.0
    velocity = (measured - s[Y2, i]) / (2.0 * p[DT, i])
    u = p[KV, i] * (p[KP, i] * (reference - measured) - velocity)
    s[Y2, i], s[Y1, i] = s[Y1, i], measured
    held = s[U_PREV, i] if p[DELAY, i] != 0.0 else u
    s[U_PREV, i] = u
    vmax = p[VMAX, i]
    return clip(held, -vmax, vmax)


def _cascade_entry(n, t_s, reference, measured, volts, params, state):
    p, s = carray(params, (N_PARAMS, n)), carray(state, (N_STATE, n))
    r, y, out = carray(reference, n), carray(measured, n), carray(volts, n)
    for i in range(n):
        out[i] = cascade_arm(p, s, i, r[i], y[i])


_CASCADE_CFUNC = controller_cfunc(_cascade_entry)


class CascadePP(Controller):
    """Cascaded P-P law (module docstring), e.g. the EMPS drive's.

    Args:
        dt_s: sample time (s).
        voltage_limit_v: output saturation (V; EMPS: viradm = 10 V).
        kp: outer position gain (1/s). kv: inner velocity gain (V per position unit per s).
        delay_samples: 0 (the output of the sample's own reading) or 1 (the Simulink model's
            ``Unit Delay``: the previous sample's, 0 at the first).
        n_arms: arms driven at once (compute takes and returns (n_arms,) arrays if > 1).
    """

    name = "cascade-pp"

    def __init__(self, dt_s: float, voltage_limit_v: float, kp: float, kv: float,
                 delay_samples: int = 1, n_arms: int = 1) -> None:
        super().__init__(dt_s, voltage_limit_v)
        check_gain("kp", kp)
        check_gain("kv", kv)
        if delay_samples not in (0, 1):
            raise ValueError(f"delay_samples must be 0 or 1, got {delay_samples!r}")
        self.n_arms = n_arms
        self.kp, self.kv = per_arm(kp, n_arms, "kp"), per_arm(kv, n_arms, "kv")
        self.delay_samples = int(delay_samples)
        self.params = np.zeros((N_PARAMS, n_arms))
        p = self.params
        p[KP], p[KV], p[DT], p[VMAX] = self.kp, self.kv, self.dt_s, self.voltage_limit_v
        p[DELAY] = self.delay_samples
        self.state = np.zeros((N_STATE, n_arms))
        self._call: LawCall | None = None
        self.reset()

    def reset(self) -> None:
        self.state[:] = 0.0  # no readings yet, the delayed output 0

    def compute(self, t_s: float, reference_rad, measured_rad):
        """The output for one sample (a float for one arm, else an (n_arms,) array)."""
        if self._call is None or self._call.state is not self.state:
            self._call = LawCall(self.compiled_law(), self.n_arms)
        return self._call(t_s, reference_rad, measured_rad)

    def compiled_law(self) -> CompiledLaw:
        """:func:`cascade_arm` for the plant's compiled loop, on this controller's arrays."""
        return CompiledLaw(_CASCADE_CFUNC(), self.params, self.state)

    def describe(self) -> dict:
        def plain(g):
            return g if isinstance(g, float) else np.asarray(g).tolist()

        return {**super().describe(), "kp_per_s": plain(self.kp),
                "kv_v_s_per_unit": plain(self.kv), "delay_samples": self.delay_samples,
                "velocity": "central difference (y_k - y_{k-2}) / (2 dt)"}
