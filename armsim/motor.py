"""The DC motor, its gearhead and their coupling to the joint, one physics step at a time.

**The circuit at a held speed** (:func:`held_speed_step`, :class:`DCMotor`). With the joint
speed omega held over one step of length h, the armature circuit

    L di/dt = v - R i - Ke N omega

has the exact solution i(t+h) = i_ss + (i(t) - i_ss) exp(-h R/L), i_ss = (v - Ke N omega)/R,
and the step's mean current mean(i) = i_ss + (i(t) - i_ss) (L/(R h)) (1 - exp(-h R/L)). Exact
for any h, h >> L/R included (explicit Euler diverges once h > 2 L/R), *for the speed held*.
The drive limits the current to +-I_max: when the update would pass it, the current is held at
the limit and the voltage reported is the one that holds it there (R I_max + Ke N omega,
within the supply). The coupled step below uses this in the steps where the drive clamps.

**The coupled step** (:class:`CoupledMotor`, the plant's motor). The joint (total inertia M:
link, payload and N^2 J_rotor; bearing damping b) and the circuit form one linear system,

    M w' = -b w + K i + F,        L i' = -R i - Ke N w + v,        K = N Kt,

with F every other joint torque MuJoCo applies (gravity, the friction row below, external
torques). With v and F held over the step, x = (w, i) has the exact solution
x(h) = Phi x(0) + Gamma (F, v), Phi = e^{A h}, Gamma = int_0^h e^{A s} ds B, and the step's mean
current is exact too (Psi, Lambda: the mean of the same solution). MuJoCo's Euler update is
made to *be* its speed row: the plant writes an implicit damping D into the joint's armature
(dof_armature = N^2 J_rotor + h D, dof_damping = 0) and an explicit torque into ctrl,

    (M + h D)(w1 - w0) = h (u - D w0 + F),   M + h D = h / Gamma_wF,
    u = u_i i0 + u_v v - b_k w0,             u_i, u_v, b_k from Phi and Gamma,

which equals the exact w1 for whatever F MuJoCo applies in the step (ctrl = u - D w0: a hinge
has no other velocity-dependent force). After mj_step, F follows from w1,
F = (M + h D)(w1 - w0)/h - ctrl, and with it the exact end current and mean current. The
coefficients are computed in closed form (2x2 eigendecomposition, batched over arms; the block
exponential where the two eigenvalues coincide) and cached per payload. D carries the
bearing's b, which is why the joint's dof_damping is 0; the armature is rewritten only when
the payload or a drive's clamp state changes.

The drive clamps in a step whose predicted mean current (the exact map with the previous
step's F) passes +-I_max. The motor torque is then K i_cl, i_cl the held-speed step's mean
current at w0 (the bearing's -b w1 implicit: armature N^2 J_rotor + h b), the end current the
held-speed step at w1, clipped, and the voltage the one that holds the limit (within the
supply).

The plant records, per step, the voltage applied and ``torque_nm`` = K mean(i): the motor's
torque at the joint through an ideal gear, before the gear's friction (the output torque adds
the gear's share of the friction row's force). A supply sag lowers ``supply_voltage_v``; an
external torque (``qfrc_applied``) is part of F like gravity.

*Exact for any h*: the current and speed of the linear motor + inertia system over the step
for the voltage and the external joint torque held over it; the step's mean current; the
electrical power balance of every unclamped step, v mean(i) h = R int i^2 + L/2 (i1^2 - i0^2)
+ Ke N int w i; the voltage saturation and the current limit on the state.

*First order in h*: the variation of F within the step (gravity with the angle, a friction
that changes), MuJoCo's position update q1 = q0 + h w1, the gear friction's magnitude and
quadrant (decided from the predicted mean current and the start speed), and the steps where
the drive clamps (mean current from the held-speed step at w0, end current at w1). Measured
(``tests/test_physics.py``, 24 open-loop voltage steps, 3-24 V, 0-2 kg): at a 5 ms step
within 0.14 % (angle), 0.08 % (speed), 0.28 % (current) RMS of the same plant at 0.05 ms; at
1 ms 0.03 / 0.04 / 0.07 %.

**The gearbox** (four quadrants, power-flow correct). The actuator applies the ideal gear's
torque K i; the gear's loss is a Coulomb friction proportional to the transmitted torque,
written with the joint's own Coulomb friction F0 into the joint's frictionloss every step:

    frictionloss = F0 + c K |i_ref|,   c = 1 - eta     if i_ref w0 >= 0  (the motor drives)
                                       c = 1/eta - 1   otherwise         (the load drives it)

with i_ref the predicted mean current of the step. While the joint slides, the output torque
is then eta K i when the motor drives and K i / eta when the load back-drives it, and the
loss (1 - eta) |K i w| or (1/eta - 1) |K i w|, never negative. At standstill the friction row
holds any output torque in [eta K i, K i / eta] (+-F0): a real gearbox's static band, with no
switch to chatter. The loss of a step is the row's dissipation, -f_gear * (q1 - q0) >= 0:
with the joint's friction rows rigid (``armsim.model.friction_rows``: reference damping 1/h)
and the implicit damping in the armature (so that MuJoCo's constraint solver works in the
metric M + h D of the update), the row's force f satisfies f w1 <= 0 in every step.

One motor object is one arm or N arms: the laws (:func:`held_speed_step`,
:func:`start_arm`, :func:`finish_arm`) are compiled functions of one arm's floats
(``armsim.jit``), run in a loop over the arms, by the plant's compiled loop and by the
methods here alike.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from armsim.jit import clip, helper, kernel
from armsim.params import ArmParams, MotorParams


def _plist(params, kind: type, n: int | None, what: str) -> tuple[list, int]:
    plist = [params] if isinstance(params, kind) else list(params)
    n = n or len(plist)
    if len(plist) not in (1, n):
        raise ValueError(f"need one {what} or one per motor ({n}), got {len(plist)}")
    return plist, n


def _arrays(values, n: int) -> np.ndarray:
    return np.ascontiguousarray(np.broadcast_to(np.asarray(values, dtype=float), (n,)))


def _out(x: np.ndarray, n: int):
    """A float for one arm, else a copy of the (n,) array."""
    return float(x[0]) if n == 1 else x.copy()


@kernel
def held_speed_step(i0, v, emf, resistance, decay, mean_gain, limit, vmax):
    """One exact zero-order-hold step of the circuit with the back-EMF ``emf`` held (floats,
    one arm).

    Args:
        i0: current at the start (A), within +-limit. v: voltage (V), within +-vmax.
        emf: Ke N omega (V) held over the step. decay: exp(-h R/L). mean_gain:
            (L/(R h)) (1 - exp(-h R/L)). limit: the drive's current limit (A).

    Returns:
        (end current, mean current, voltage applied): where the drive clamps, the current is
        held at the limit and the voltage is the one that holds it there, within +-vmax.
    """
    i_ss = (v - emf) / resistance
    gap = i0 - i_ss
    i1 = i_ss + gap * decay
    i_mean = i_ss + gap * mean_gain
    # The mean lies between i0 and i1, and |i0| <= limit: checking the end current suffices.
    if abs(i1) > limit:
        held = limit if i1 > 0 else -limit
        i_mean = clip(i_mean, -limit, limit)
        v = clip(resistance * held + emf, -vmax, vmax)
        i1 = held
    return i1, i_mean, v


# DCMotor.consts rows (one column per motor)
D_DECAY, D_MEAN_GAIN, D_KE_N, D_R, D_LIMIT, D_K = range(6)


@kernel
def _dc_step(c, supply, current, volts, omega, out):
    """:class:`DCMotor`'s step for every motor: out rows (end current, voltage, torque)."""
    for i in range(current.size):
        vmax = supply[i]
        i1, i_mean, v = held_speed_step(current[i], clip(volts[i], -vmax, vmax),
                                        c[D_KE_N, i] * omega[i], c[D_R, i], c[D_DECAY, i],
                                        c[D_MEAN_GAIN, i], c[D_LIMIT, i], vmax)
        out[0, i], out[1, i], out[2, i] = i1, v, c[D_K, i] * i_mean


class DCMotor:
    """The circuit alone, with the joint speed held over each step (:func:`held_speed_step`).

    Its torque is the ideal gear's, N Kt times the step's mean current (the gear's loss is the
    plant's friction row, see the module docstring). The plant runs :class:`CoupledMotor`;
    this is the closed-form model the circuit's tests check.

    Args:
        params: the motor, or one per arm (N motors; N = ``n_motors``).
        dt_s: physics step h (s) over which voltage and speed are held.
        n_motors: N; with one MotorParams and N > 1, N identical motors.
    """

    def __init__(self, params: MotorParams | Sequence[MotorParams], dt_s: float,
                 n_motors: int | None = None) -> None:
        plist, n = _plist(params, MotorParams, n_motors, "MotorParams")
        self.params = plist[0] if len(plist) == 1 else plist
        self.n = n
        self.dt_s = dt_s
        plist = plist * (n // len(plist))

        def decay(p: MotorParams) -> float:
            return math.exp(-dt_s / p.electrical_time_constant_s)

        rows = [decay, lambda p: p.electrical_time_constant_s / dt_s * (1.0 - decay(p)),
                lambda p: p.back_emf_constant_v_s_per_rad * p.gear_ratio,
                lambda p: p.resistance_ohm, lambda p: p.current_limit_a,
                lambda p: p.ideal_joint_torque_per_amp_nm_per_a]
        self.consts = np.array([[f(p) for p in plist] for f in rows], dtype=float)
        self._supply = np.array([p.supply_voltage_v for p in plist], dtype=float)
        self._out = np.zeros((3, n))
        self.reset()

    def reset(self, current_a: float | np.ndarray = 0.0) -> None:
        """Zero the record of the last step; the current starts at ``current_a`` (A), within
        the drive's limit."""
        if np.any(np.abs(current_a) > self.consts[D_LIMIT]):
            raise ValueError(f"initial current {current_a!r} A is beyond the drive's limit")
        self._current = _arrays(current_a, self.n)
        self._out[:] = 0.0
        self._supply_now = self._supply.copy()

    current_a = property(lambda self: _out(self._current, self.n))
    voltage_v = property(lambda self: _out(self._out[1], self.n))  # applied over the last step
    torque_nm = property(lambda self: _out(self._out[2], self.n))  # ideal-gear joint torque

    @property
    def supply_voltage_v(self):
        """The supply now (V; a sag lowers it)."""
        return _out(self._supply_now, self.n)

    @supply_voltage_v.setter
    def supply_voltage_v(self, volts) -> None:
        self._supply_now = _arrays(volts, self.n)

    def step(self, voltage_v, omega_rad_s):
        """Advance one physics step; returns the ideal-gear joint torque N Kt mean(i) (N*m).

        Args:
            voltage_v: commanded armature voltage (V), a float or one per motor.
            omega_rad_s: joint speed held over the step (rad/s), likewise.

        Raises:
            ValueError: ``voltage_v`` is NaN or infinite.
        """
        v = _arrays(voltage_v, self.n)
        if not np.all(np.isfinite(v)):
            raise ValueError(f"motor voltage command must be finite, got {voltage_v!r} V")
        _dc_step(self.consts, self._supply_now, self._current, v, _arrays(omega_rad_s, self.n),
                 self._out)
        self._current = self._out[0].copy()
        return self.torque_nm


# -- the exact step of the linear motor + inertia system ----------------------------------
def _integrals(a: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phi = e^{a h}, S1 = int_0^h e^{a s} ds and S2 = int_0^h int_0^t e^{a s} ds dt for a
    stack of 2x2 matrices ``a`` (n, 2, 2), by eigendecomposition (complex eigenvalues allowed;
    expm1 and a series keep S1, S2 accurate where |lambda h| is small). Where the two
    eigenvalues (nearly) coincide the eigenvectors are ill-conditioned: those matrices go
    through the Van Loan block exponential instead (scipy)."""
    lam, vec = np.linalg.eig(a.astype(complex))
    x = lam * h
    small = np.abs(x) < 1e-3
    safe = np.where(small, 1.0, lam)
    em1 = np.expm1(x)
    f1 = np.where(small, h * (1 + x / 2 + x * x / 6 + x**3 / 24), em1 / safe)
    f2 = np.where(small, h * h * (0.5 + x / 6 + x * x / 24 + x**3 / 120), (em1 - x) / safe**2)
    inv = np.linalg.inv(vec)

    def back(f: np.ndarray) -> np.ndarray:
        return np.real(np.einsum("nij,nj,njk->nik", vec, f, inv))

    phi, s1, s2 = back(np.exp(x)), back(f1), back(f2)
    close = np.abs(lam[:, 0] - lam[:, 1]) <= 1e-6 * np.abs(lam).max(axis=1)
    if np.any(close):
        from scipy.linalg import expm

        for k in np.nonzero(close)[0]:
            z = np.zeros((6, 6))
            z[0:2, 0:2], z[0:2, 2:4], z[2:4, 4:6] = a[k], np.eye(2), np.eye(2)
            e = expm(z * h)
            phi[k], s1[k], s2[k] = e[0:2, 0:2], e[0:2, 2:4], e[0:2, 4:6]
    return phi, s1, s2


def coupling_coefficients(inertia_kg_m2, resistance_ohm, inductance_h, torque_per_amp,
                          emf_per_rad_s, damping_nm_s_per_rad, h: float) -> dict:
    """The exact step's coefficients for arrays (n,) of arms (see the module docstring).

    Args:
        inertia_kg_m2: M, total joint inertia. resistance_ohm, inductance_h: R, L.
        torque_per_amp: K = N Kt. emf_per_rad_s: Ke N. damping_nm_s_per_rad: b. h: step (s).

    Returns:
        Arrays (n,): ``Mh`` = M + h D, ``D``, ``b_k``, ``u_i``, ``u_v`` (MuJoCo's update), the
        end-current row ``p10 p11 g10 g11`` (i1 = p10 w0 + p11 i0 + g10 F + g11 v), the
        mean-current row ``m10 m11 l10 l11`` and the mean-speed row ``m00 m01 l00 l01``.
    """
    m, r, ell, k, ke, b = np.broadcast_arrays(*(np.atleast_1d(np.asarray(x, dtype=float))
                                                for x in (inertia_kg_m2, resistance_ohm,
                                                          inductance_h, torque_per_amp,
                                                          emf_per_rad_s, damping_nm_s_per_rad)))
    n = m.shape[0]
    a = np.empty((n, 2, 2))
    a[:, 0, 0], a[:, 0, 1] = -b / m, k / m
    a[:, 1, 0], a[:, 1, 1] = -ke / ell, -r / ell
    phi, s1, s2 = _integrals(a, h)
    inputs = np.stack([1.0 / m, 1.0 / ell], axis=1)[:, None, :]  # (F, v) enter as diag(1/M, 1/L)
    gam, lam, psi = s1 * inputs, s2 * inputs / h, s1 / h
    mh = h / gam[:, 0, 0]
    return {"M": m, "Mh": mh, "D": (mh - m) / h, "b_k": (m - phi[:, 0, 0] * mh) / h,
            "u_i": phi[:, 0, 1] * mh / h, "u_v": gam[:, 0, 1] * mh / h,
            "p10": phi[:, 1, 0], "p11": phi[:, 1, 1], "g10": gam[:, 1, 0], "g11": gam[:, 1, 1],
            "m10": psi[:, 1, 0], "m11": psi[:, 1, 1], "l10": lam[:, 1, 0], "l11": lam[:, 1, 1],
            "m00": psi[:, 0, 0], "m01": psi[:, 0, 1], "l00": lam[:, 0, 0], "l01": lam[:, 0, 1]}


# CoupledMotor.consts rows, one column per arm: the coefficients of the payload's inertia
# (set_inertia), then the fixed ones
(M10, M11, L10, L11, U_I, U_V, C_W, E1, E2, E3, E4, MH_H, MB_H, D_U,
 K, B, F0, ARMATURE0, ILIM, DRIVEN, DGEAR, KE_N, R, DECAY, MEAN_GAIN, H,
 CURRENT_DRIVE, FS, VS, ALPHA, LS, ASYM, EXTRA_FRICTION, TRANSMITTED) = range(34)
N_CONSTS, N_INERTIA_CONSTS = 34, 14
# CoupledMotor.state rows: the motor now, then the step started and not finished (pending)
(CURRENT, F_EXT, VOLTAGE, TORQUE, DAMPING, SUPPLY,
 P_AI, P_MEFF, P_AF, P_IM, P_F, P_V, P_CLAMP, P_I0, P_ICL, ENABLED) = range(16)
N_STATE = 16
# P_CLAMP values: the step runs the exact coupled map, the drive clamps at its current limit,
# or the current is held by the drive (a current-commanded drive, or a disabled one at 0 A)
FREE, CLAMPED, HELD = 0.0, 1.0, 2.0


@kernel
def friction_nm(c, i, w, drives, size):
    """Arm i's friction budget (N*m) for a step from the motor-side speed ``w`` (rad/s) with
    the gear transmitting ``size`` amperes (|predicted mean current|), ``drives`` 1.0 where
    the motor drives the load, 0.0 where the load drives it (see the module docstring):

        F0 (1 + a sign(w)) + Fs s(w) + K |i| (c_q + c_s s(w)),   s(w) = exp(-(|w|/w_s)^alpha)

    the Coulomb level F0 with a direction asymmetry a, the Stribeck excess Fs at rest, and
    the gear's load-dependent loss: c_q its quadrant's coefficient (efficiency), c_s an excess
    of it at rest (static gear friction), both decaying with the same Stribeck curve s(w)."""
    gear = c[DRIVEN, i] + c[DGEAR, i] * drives
    if c[EXTRA_FRICTION, i] == 0.0:  # Coulomb and the efficiency only: the round-3 bits
        return c[F0, i] + gear * size
    s = math.exp(-((abs(w) / c[VS, i]) ** c[ALPHA, i]))
    sign = 1.0 if w > 0.0 else (-1.0 if w < 0.0 else 0.0)
    return (c[F0, i] * (1.0 + c[ASYM, i] * sign) + c[FS, i] * s
            + (gear + c[LS, i] * s * c[K, i]) * size)


@helper
def gear_load(c, s, i, current_a, w):
    """(drives, size) of arm i's gear friction for a step from the speed ``w`` with the
    motor's mean current ``current_a`` (A): 1.0 where the motor side drives the link (0.0:
    the link drives it), and the load in amperes of the ideal gear's torque K.

    ``gear_load = "current"``: the motor's torque K i. ``"transmitted"``: the torque the gear
    passes to the link, K i less the rotor's inertial torque J_r a, with the step's
    acceleration a = (K i - b w + F) / M predicted from the last step's external torque F:

        tau_g = ((M - J_r) K i - J_r (F - b w)) / M

    (K i at rest, where F = -K i; with the drive off, -J_r a: the rotor the link spins up)."""
    if c[TRANSMITTED, i] == 0.0:
        return (1.0 if current_a * w >= 0.0 else 0.0), abs(current_a)
    h, b, jr, k = c[H, i], c[B, i], c[ARMATURE0, i], c[K, i]
    m = c[MB_H, i] * h - h * b
    tau = ((m - jr) * k * current_a - jr * (s[F_EXT, i] - b * w)) / m
    return (1.0 if tau * w >= 0.0 else 0.0), abs(tau) / k


@kernel
def start_arm(c, s, i, voltage_v, w):
    """Arm i's writes into MuJoCo before mj_step, for the voltage command ``voltage_v`` (V)
    and the joint speed ``w`` (rad/s); the step stays pending in the state.

    Returns:
        (ctrl, frictionloss, clamped): the actuator's input (N*m), the joint's frictionloss
        (N*m) and whether the drive clamps in this step (its armature is then N^2 J + h b).
    """
    i0, vhi, f_ext = s[CURRENT, i], s[SUPPLY, i], s[F_EXT, i]
    if c[CURRENT_DRIVE, i] != 0.0 or s[ENABLED, i] == 0.0:
        return _held_start(c, s, i, voltage_v, w)
    v = clip(voltage_v, -vhi, vhi)
    i_m = c[M10, i] * w + c[M11, i] * i0 + c[L10, i] * f_ext + c[L11, i] * v  # predicted mean
    ctrl = c[U_I, i] * i0 + c[U_V, i] * v + c[C_W, i] * w  # the exact step's explicit torque
    size = abs(i_m)
    m_eff = c[MH_H, i]
    clamped = size > c[ILIM, i]
    s[P_CLAMP, i] = 0.0
    if clamped:
        # K i_cl - b w0 (speed-independent, armature + h b), i_cl the held-speed step's mean
        # current at w0; written as the batch's blend with the clamp flag 1, bit for bit
        one, d_u, b = 1.0, c[D_U, i], c[B, i]
        _, i_cl, _ = held_speed_step(i0, v, c[KE_N, i] * w, c[R, i], c[DECAY, i],
                                     c[MEAN_GAIN, i], c[ILIM, i], vhi)
        s[DAMPING, i] = d_u + one * (b - d_u)
        ctrl = ctrl + one * (c[K, i] * i_cl - b * w - ctrl)
        m_eff = m_eff + one * (c[MB_H, i] - m_eff)
        i_m = i_m + one * (i_cl - i_m)
        size = abs(i_m)
        s[P_CLAMP, i], s[P_I0, i], s[P_ICL, i] = 1.0, i0, i_cl
    s[P_AI, i] = c[E1, i] * w + c[E2, i] * i0 + c[E4, i] * v
    s[P_MEFF, i], s[P_AF, i], s[P_IM, i], s[P_F, i], s[P_V, i] = (m_eff, m_eff * w + ctrl, i_m,
                                                                   f_ext, v)
    drives, size = gear_load(c, s, i, i_m, w)
    return ctrl, friction_nm(c, i, w, drives, size), clamped


@helper
def _held_start(c, s, i, command, w):
    """:func:`start_arm` where the drive holds the current: a current-commanded drive (the
    command is the current, A, within the limit; the mechanics see K i and no back-EMF), or
    a disabled one (coast: 0 A, no back-EMF braking, only the friction)."""
    ilim = c[ILIM, i]
    i_h = clip(command, -ilim, ilim) if s[ENABLED, i] != 0.0 else 0.0
    b = c[B, i]
    s[DAMPING, i] = b
    ctrl = c[K, i] * i_h - b * w
    m_eff = c[MB_H, i]
    s[P_CLAMP, i], s[P_I0, i], s[P_ICL, i] = HELD, s[CURRENT, i], i_h
    s[P_AI, i] = i_h
    s[P_MEFF, i], s[P_AF, i], s[P_IM, i], s[P_F, i], s[P_V, i] = (m_eff, m_eff * w + ctrl, i_h,
                                                                   s[F_EXT, i], 0.0)
    drives, size = gear_load(c, s, i, i_h, w)
    return ctrl, friction_nm(c, i, w, drives, size), True


@kernel
def finish_arm(c, s, i, w):
    """Arm i's pending step after mj_step, at the end speed ``w`` (rad/s): the state's
    current, external torque, voltage and torque become the step's."""
    w_eff, v = s[P_MEFF, i], s[P_V, i]
    ilim = c[ILIM, i]
    if s[P_CLAMP, i] == HELD:  # the drive held the current over the step
        i_h = s[P_ICL, i]
        s[DAMPING, i] = c[D_U, i]
        v = 0.0
        if s[ENABLED, i] != 0.0:  # the voltage the drive applied to hold it
            v = clip(c[R, i] * i_h + c[KE_N, i] * w, -s[SUPPLY, i], s[SUPPLY, i])
        s[CURRENT, i], s[F_EXT, i], s[VOLTAGE, i] = i_h, w_eff * w - s[P_AF, i], v
        s[TORQUE, i] = c[K, i] * i_h
        return
    i1 = clip(s[P_AI, i] + c[E3, i] * w, -ilim, ilim)
    f = w_eff * w - s[P_AF, i]  # the external torque MuJoCo applied over the step
    i_mean = s[P_IM, i] + c[L10, i] * (f - s[P_F, i])  # the exact mean current for that torque
    if s[P_CLAMP, i] != 0.0:
        # the held-speed step at the end speed: the end current and the voltage that holds
        # it; the mean current is i_cl (the batch's blend with the clamp flag 1)
        one = 1.0
        i1c, _, v_held = held_speed_step(s[P_I0, i], v, c[KE_N, i] * w, c[R, i], c[DECAY, i],
                                         c[MEAN_GAIN, i], ilim, s[SUPPLY, i])
        s[DAMPING, i] = c[D_U, i]  # unclamped at the next step unless it clamps again
        i1, i_mean, v = (i1 + one * (i1c - i1), i_mean + one * (s[P_ICL, i] - i_mean),
                         v + one * (v_held - v))
    s[CURRENT, i], s[F_EXT, i], s[VOLTAGE, i], s[TORQUE, i] = i1, f, v, c[K, i] * i_mean


@kernel
def _start_all(c, s, volts, w, out) -> bool:
    clamped = False
    for i in range(w.size):
        out[0, i], out[1, i], hit = start_arm(c, s, i, volts[i], w[i])
        clamped = clamped or hit
    for i in range(w.size):
        out[2, i] = c[ARMATURE0, i] + c[H, i] * s[DAMPING, i]
    return clamped


@kernel
def _finish_all(c, s, w, out) -> None:
    for i in range(w.size):
        finish_arm(c, s, i, w[i])
        out[0, i], out[1, i], out[2, i] = s[CURRENT, i], s[VOLTAGE, i], s[TORQUE, i]


class CoupledMotor:
    """Motor, four-quadrant gearhead and joint of one arm or N arms, coupled exactly to
    MuJoCo's update (the module docstring has the equations).

    Per physics step, around ``mj_step``::

        ctrl, frictionloss, armature = motor.start(v_cmd, w0)   # armature None: unchanged
        data.ctrl <- ctrl;  model.dof_frictionloss <- frictionloss
        model.dof_armature <- armature (when not None);  mj_step
        current, voltage, torque = motor.finish(w1)

    :meth:`finish` returns, and leaves in ``current_a``, ``voltage_v`` and ``torque_nm``, the
    current at the end of the step and the step's applied voltage and mean ideal-gear torque
    K mean(i) (the motor's torque at the joint before the gear's friction). Floats for one
    arm, (N,) arrays for N.

    The law is :func:`start_arm` and :func:`finish_arm` (compiled, one arm at a time), on the
    per-arm constants :attr:`consts` and the state :attr:`state` (rows named by this module's
    constants, one column per arm). The plant's compiled loop calls the same two functions
    on the same arrays; the methods here are that law called from Python.

    Args:
        motors: the motor, or one per arm. arms: the arm (its bearing damping b and Coulomb
            friction F0), or one per arm. dt_s: the physics step h (s).
        inertia_kg_m2: total joint inertia M (kg*m^2), one value or one per arm.
        n_motors: N (default: the length of the parameter sequences).
    """

    CACHE_SIZE = 64  # coefficient sets kept, one per payload combination seen

    def __init__(self, motors: MotorParams | Sequence[MotorParams],
                 arms: ArmParams | Sequence[ArmParams], dt_s: float, inertia_kg_m2,
                 n_motors: int | None = None) -> None:
        mlist, n = _plist(motors, MotorParams, n_motors, "MotorParams")
        alist, n = _plist(arms, ArmParams, n, "ArmParams")
        if len(mlist) not in (1, n):
            raise ValueError(f"need one MotorParams or one per motor ({n}), got {len(mlist)}")
        self.n, self.dt_s = n, dt_s
        mlist, alist = mlist * (n // len(mlist)), alist * (n // len(alist))
        h = dt_s

        def per_arm(value, params=mlist) -> np.ndarray:
            return np.array([value(p) for p in params], dtype=float)

        self._r, self._ell = per_arm(lambda p: p.resistance_ohm), per_arm(lambda p: p.inductance_h)
        self._K = per_arm(lambda p: p.ideal_joint_torque_per_amp_nm_per_a)
        self._ke_n = per_arm(lambda p: p.back_emf_constant_v_s_per_rad * p.gear_ratio)
        self._ilim = per_arm(lambda p: p.current_limit_a)
        self._supply = per_arm(lambda p: p.supply_voltage_v)
        self._b = per_arm(lambda a: a.viscous_damping_nm_s_per_rad, alist)
        drive = per_arm(lambda p: (1.0 - p.gear_efficiency) * p.ideal_joint_torque_per_amp_nm_per_a)
        driven = per_arm(lambda p: (1.0 / p.gear_efficiency - 1.0)
                         * p.ideal_joint_torque_per_amp_nm_per_a)
        self.consts = np.zeros((N_CONSTS, n))
        c = self.consts
        c[K], c[B], c[ILIM], c[KE_N], c[R] = self._K, self._b, self._ilim, self._ke_n, self._r
        c[F0] = per_arm(lambda a: a.coulomb_friction_nm, alist)
        c[ARMATURE0] = per_arm(lambda p: p.reflected_inertia_kg_m2)
        # c K = driven + (i w >= 0) (drive - driven)
        c[DRIVEN], c[DGEAR] = driven, drive - driven
        # the held-speed step of the clamped branch: decay and mean gain
        c[DECAY] = per_arm(lambda p: math.exp(-h / p.electrical_time_constant_s))
        c[MEAN_GAIN] = per_arm(lambda p: p.electrical_time_constant_s / h
                               * -math.expm1(-h / p.electrical_time_constant_s))
        c[H] = h
        c[CURRENT_DRIVE] = per_arm(lambda p: float(p.drive == "current"))
        c[LS] = per_arm(lambda p: p.gear_static_loss)
        c[FS] = per_arm(lambda a: a.static_friction_nm, alist)
        c[VS] = per_arm(lambda a: a.stribeck_speed_rad_s, alist)
        c[ALPHA] = per_arm(lambda a: a.stribeck_exponent, alist)
        c[ASYM] = per_arm(lambda a: a.friction_asymmetry, alist)
        c[EXTRA_FRICTION] = ((c[FS] != 0) | (c[LS] != 0) | (c[ASYM] != 0)).astype(float)
        c[TRANSMITTED] = per_arm(lambda p: float(p.gear_load == "transmitted"))
        self.state = np.zeros((N_STATE, n))
        self._out = np.zeros((3, n))
        self._pending = False
        self._rewrite = True  # the armature must be written at the next start
        self._cache: dict[tuple, np.ndarray] = {}
        self.set_inertia(inertia_kg_m2)
        self.reset()

    # -- coefficients ------------------------------------------------------------------------
    def set_inertia(self, inertia_kg_m2) -> None:
        """The joints' total inertia (kg*m^2, one or one per arm): call it at every payload
        change, between steps. Coefficients are cached per inertia (a payload seen before
        costs a dictionary look-up); the armature is rewritten at the next step."""
        key = tuple(np.broadcast_to(np.asarray(inertia_kg_m2, dtype=float), (self.n,)).tolist())
        consts = self._cache.get(key)
        if consts is None:
            if len(self._cache) >= self.CACHE_SIZE:
                self._cache.clear()
            consts = self._cache[key] = self._constants(np.array(key))
        self.consts[:N_INERTIA_CONSTS] = consts
        self.state[DAMPING] = self.consts[D_U]
        self._rewrite = True

    def _constants(self, inertia: np.ndarray) -> np.ndarray:
        h = self.dt_s
        c = coupling_coefficients(inertia, self._r, self._ell, self._K, self._ke_n, self._b, h)
        mh_h, b_k, u_i, u_v, g10 = c["Mh"] / h, c["b_k"], c["u_i"], c["u_v"], c["g10"]
        # MuJoCo's F = (M + h D)(w1 - w0)/h - ctrl: the end current p10 w0 + p11 i0 + g10 F +
        # g11 v is affine in w1, a part known at the start (e1 w0 + e2 i0 + e4 v) + e3 w1.
        c_w = -(b_k + c["D"])  # ctrl = u_i i0 + u_v v + c_w w0
        e1, e2, e3, e4 = (c["p10"] - g10 * (mh_h + c_w), c["p11"] - g10 * u_i, g10 * mh_h,
                          c["g11"] - g10 * u_v)
        return np.array([c["m10"], c["m11"], c["l10"], c["l11"], u_i, u_v, c_w, e1, e2, e3, e4,
                         mh_h, (c["M"] + h * self._b) / h, c["D"]])

    # -- episodes ----------------------------------------------------------------------------
    def reset(self, current_a: float | np.ndarray = 0.0,
              external_torque_nm: float | np.ndarray = 0.0) -> None:
        """Start an episode: current ``current_a`` (A, within the drive's limit), the nominal
        supply and, for the first step's prediction, the joint torque F MuJoCo applies besides
        the motor (gravity at the initial angle: ``-qfrc_bias``)."""
        if np.any(np.abs(current_a) > self._ilim):
            raise ValueError(f"initial current {current_a!r} A is beyond the drive's limit")
        s = self.state
        s[:] = 0.0
        s[CURRENT], s[F_EXT] = current_a, external_torque_nm
        s[DAMPING], s[SUPPLY] = self.consts[D_U], self._supply
        s[ENABLED] = 1.0
        self._rewrite, self._pending = True, False

    @property
    def enabled(self):
        """Whether each drive is enabled now (1.0) or off (0.0: coast, no current, no back-EMF
        braking); the plant's rollout sets it from the episode's ``drive_enabled`` rows."""
        return _out(self.state[ENABLED], self.n)

    @enabled.setter
    def enabled(self, on) -> None:
        self.state[ENABLED] = np.asarray(on, dtype=float) != 0

    current_a = property(lambda self: _out(self.state[CURRENT], self.n),
                         doc="The armature current now (A).")
    voltage_v = property(lambda self: _out(self.state[VOLTAGE], self.n),
                         doc="The voltage applied over the last step (V).")
    torque_nm = property(lambda self: _out(self.state[TORQUE], self.n),
                         doc="The mean ideal-gear torque K mean(i) over the last step (N*m).")

    @property
    def supply_voltage_v(self):
        """The supply now (V); a sag lowers it. The voltage is clipped to +-supply."""
        return _out(self.state[SUPPLY], self.n)

    @supply_voltage_v.setter
    def supply_voltage_v(self, volts) -> None:
        self.state[SUPPLY] = volts

    @property
    def armature_kg_m2(self):
        """The joints' armature for the coupling now: N^2 J_rotor + h D (D = b where clamped)."""
        return _out(self.consts[ARMATURE0] + self.dt_s * self.state[DAMPING], self.n)

    @property
    def armature0_kg_m2(self):
        """The physical armature, N^2 J_rotor (what the model holds between episodes)."""
        return _out(self.consts[ARMATURE0], self.n)

    # -- the step, from Python (the plant's compiled loop calls start_arm and finish_arm) ----
    def start(self, voltage_v, omega_rad_s) -> tuple:
        """Before mj_step: the writes into MuJoCo for a step with the voltage ``voltage_v``
        (V, finite; clipped to the supply) from the joint speed ``omega_rad_s`` (rad/s).

        Returns:
            (ctrl, frictionloss, armature): the actuator's input (N*m, gear 1), the joint's
            frictionloss (N*m: Coulomb + gear friction) and its armature (kg*m^2) or None
            where it is unchanged.
        """
        n, out = self.n, self._out
        clamped = _start_all(self.consts, self.state, _arrays(voltage_v, n),
                             _arrays(omega_rad_s, n), out)
        armature = None
        if clamped or self._rewrite:
            self._rewrite = clamped  # a clamped step: rewrite at the next one too
            armature = _out(out[2], n)
        self._pending = True
        return _out(out[0], n), _out(out[1], n), armature

    def finish(self, omega_rad_s) -> tuple:
        """After mj_step, with the end speed ``omega_rad_s`` (rad/s): the end current (A), the
        voltage applied over the step (V) and its mean ideal-gear torque (N*m)."""
        n, out = self.n, self._out
        _finish_all(self.consts, self.state, _arrays(omega_rad_s, n), out)
        self._pending = False
        return _out(out[0], n), _out(out[1], n), _out(out[2], n)

    def advance(self, voltage_v, omega_rad_s) -> tuple:
        """:meth:`finish` of the step started last, at its end speed ``omega_rad_s``, then
        :meth:`start` of the next from that speed (the plant's compiled loop does the same).

        Returns:
            (current, voltage, torque) of the finished step, then (ctrl, frictionloss,
            armature) for the next.
        """
        return self.finish(omega_rad_s) + self.start(voltage_v, omega_rad_s)

    def pending(self) -> bool:
        """Whether a step was started and not finished."""
        return self._pending
