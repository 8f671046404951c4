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

One motor object is one arm (state and constants Python floats) or N arms (numpy arrays,
per-arm constants arrays where the arms differ); every law here is one body for both
(``armsim.ops``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from armsim.ops import ops_for
from armsim.params import ArmParams, MotorParams


def _constant(params: Sequence, value) -> float | np.ndarray:
    """A float when every motor shares it (cheaper against arrays), else one per motor."""
    values = [value(p) for p in params]
    return values[0] if len(set(values)) == 1 else np.array(values)


def _plist(params, kind: type, n: int | None, what: str) -> tuple[list, int]:
    plist = [params] if isinstance(params, kind) else list(params)
    n = n or len(plist)
    if len(plist) not in (1, n):
        raise ValueError(f"need one {what} or one per motor ({n}), got {len(plist)}")
    return plist, n


def held_speed_step(i0, v, emf, resistance, decay, mean_gain, limit, vmax, ops):
    """One exact zero-order-hold step of the circuit with the back-EMF ``emf`` held.

    Args:
        i0: current at the start (A), within +-limit. v: voltage (V), within +-vmax.
        emf: Ke N omega (V) held over the step. decay: exp(-h R/L). mean_gain:
            (L/(R h)) (1 - exp(-h R/L)). limit: the drive's current limit (A).
        ops: ``armsim.ops.SCALAR`` or ``ARRAY``.

    Returns:
        (end current, mean current, voltage applied): where the drive clamps, the current is
        held at the limit and the voltage is the one that holds it there, within +-vmax.
    """
    i_ss = (v - emf) / resistance
    gap = i0 - i_ss
    i1 = i_ss + gap * decay
    i_mean = i_ss + gap * mean_gain
    # The mean lies between i0 and i1, and |i0| <= limit: checking the end current suffices.
    hit = abs(i1) > limit
    if ops.any(hit):
        held = ops.where(i1 > 0, limit, -limit)
        i_mean = ops.where(hit, ops.clip(i_mean, -limit, limit), i_mean)
        v = ops.where(hit, ops.clip(resistance * held + emf, -vmax, vmax), v)
        i1 = ops.where(hit, held, i1)
    return i1, i_mean, v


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
        self._torque_per_a = _constant(plist, lambda p: p.ideal_joint_torque_per_amp_nm_per_a)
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
        self.torque_nm = zeros  # ideal-gear joint torque over the last step
        self.supply_voltage_v = self._supply  # the supply now (a sag lowers it)

    def step(self, voltage_v, omega_rad_s):
        """Advance one physics step; returns the ideal-gear joint torque N Kt mean(i) (N*m).

        Args:
            voltage_v: commanded armature voltage (V), a float or one per motor.
            omega_rad_s: joint speed held over the step (rad/s), likewise.

        Raises:
            ValueError: ``voltage_v`` is NaN or infinite.
        """
        ops = self._ops
        if not ops.all_finite(voltage_v):
            raise ValueError(f"motor voltage command must be finite, got {voltage_v!r} V")
        vmax = self.supply_voltage_v
        i1, i_mean, v = held_speed_step(self.current_a, ops.clip(voltage_v, -vmax, vmax),
                                        self._ke_n * omega_rad_s, self._resistance,
                                        self._decay, self._mean_gain, self._limit, vmax, ops)
        self.current_a = i1
        self.voltage_v = v
        self.torque_nm = self._torque_per_a * i_mean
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


class CoupledMotor:
    """Motor, four-quadrant gearhead and joint of one arm (floats) or N arms (arrays), coupled
    exactly to MuJoCo's update (the module docstring has the equations).

    Per physics step, around ``mj_step``::

        ctrl, frictionloss, armature = motor.start(v_cmd, w0)   # armature None: unchanged
        data.ctrl <- ctrl;  model.dof_frictionloss <- frictionloss
        model.dof_armature <- armature (when not None);  mj_step
        current, voltage, torque = motor.finish(w1)

    :meth:`finish` returns, and leaves in ``current_a``, ``voltage_v`` and ``torque_nm``, the
    current at the end of the step and the step's applied voltage and mean ideal-gear torque
    K mean(i) (the motor's torque at the joint before the gear's friction).

    ``start`` and ``finish`` are closures over the per-step constants and the state (a plain
    Python function body: no attribute look-ups or tuple unpacking per step on the one-arm
    path, where every float operation counts); :meth:`set_inertia` rebinds the constants.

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
        self._ops = ops_for(n)
        mlist, alist = mlist * (n // len(mlist)), alist * (n // len(alist))
        h = dt_s

        def per_arm(value, params=mlist):
            """A float for one arm; an (n,) array for N (against arrays, numpy is faster with
            arrays than with Python floats)."""
            values = [value(p) for p in params]
            return float(values[0]) if n == 1 else np.array(values, dtype=float)

        self._r, self._ell = per_arm(lambda p: p.resistance_ohm), per_arm(lambda p: p.inductance_h)
        self._K = per_arm(lambda p: p.ideal_joint_torque_per_amp_nm_per_a)
        self._ke_n = per_arm(lambda p: p.back_emf_constant_v_s_per_rad * p.gear_ratio)
        self._ilim = per_arm(lambda p: p.current_limit_a)
        self._supply = per_arm(lambda p: p.supply_voltage_v)
        self._armature0 = per_arm(lambda p: p.reflected_inertia_kg_m2)
        self._f0 = per_arm(lambda a: a.coulomb_friction_nm, alist)
        self._b = per_arm(lambda a: a.viscous_damping_nm_s_per_rad, alist)
        drive = per_arm(lambda p: (1.0 - p.gear_efficiency) * p.ideal_joint_torque_per_amp_nm_per_a)
        driven = per_arm(lambda p: (1.0 / p.gear_efficiency - 1.0)
                         * p.ideal_joint_torque_per_amp_nm_per_a)
        self._gear = (driven, drive - driven)  # c K = driven + (i w >= 0) (drive - driven)
        # the held-speed step of the clamped branch: emf per rad/s, R, decay, mean gain
        self._held = (self._ke_n, self._r,
                      per_arm(lambda p: math.exp(-h / p.electrical_time_constant_s)),
                      per_arm(lambda p: p.electrical_time_constant_s / h
                              * -math.expm1(-h / p.electrical_time_constant_s)))
        self._cache: dict[tuple, tuple] = {}
        self._bind_law()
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
        self._set_constants(consts)

    def _constants(self, inertia: np.ndarray) -> tuple:
        h = self.dt_s
        c = coupling_coefficients(inertia, self._r, self._ell, self._K, self._ke_n, self._b, h)
        if self.n == 1:
            c = {name: float(v[0]) for name, v in c.items()}
        mh_h, b_k, u_i, u_v, g10 = c["Mh"] / h, c["b_k"], c["u_i"], c["u_v"], c["g10"]
        # MuJoCo's F = (M + h D)(w1 - w0)/h - ctrl: the end current p10 w0 + p11 i0 + g10 F +
        # g11 v is affine in w1, a part known at the start (e1 w0 + e2 i0 + e4 v) + e3 w1.
        c_w = -(b_k + c["D"])  # ctrl = u_i i0 + u_v v + c_w w0
        e1, e2, e3, e4 = (c["p10"] - g10 * (mh_h + c_w), c["p11"] - g10 * u_i, g10 * mh_h,
                          c["g11"] - g10 * u_v)
        return (c["m10"], c["m11"], c["l10"], c["l11"], u_i, u_v, c_w, e1, e2, e3, e4, mh_h,
                (c["M"] + h * self._b) / h, c["D"])

    def _bind_law(self) -> None:
        """Create :meth:`start`, :meth:`finish` and the closures that set their constants and
        state (one body for floats and arrays)."""
        ops = self._ops
        clip, any_ = ops.clip, ops.any
        h, k, b, f0, armature0 = self.dt_s, self._K, self._b, self._f0, self._armature0
        ilim, driven, dgear = self._ilim, *self._gear
        nilim = -ilim
        ke_n, r, decay, mean_gain = self._held
        zero = ops.zeros(self.n)
        # per-step constants (set_inertia) and state (reset, start, finish)
        m10 = m11 = l10 = l11 = u_i = u_v = c_w = e1 = e2 = e3 = e4 = mh_h = mb_h = d_u = zero
        current = f_ext = voltage = torque = damping = zero
        vlo, vhi = -self._supply, self._supply
        rewrite = True
        pend = None  # the step started and not finished: a_i, m_eff, a_f, i_m, f, v, clamp

        def set_constants(consts) -> None:
            nonlocal m10, m11, l10, l11, u_i, u_v, c_w, e1, e2, e3, e4, mh_h, mb_h, d_u
            nonlocal damping, rewrite
            m10, m11, l10, l11, u_i, u_v, c_w, e1, e2, e3, e4, mh_h, mb_h, d_u = consts
            damping, rewrite = d_u, True

        def set_state(current_a, external_torque_nm, supply_v) -> None:
            nonlocal current, f_ext, voltage, torque, vlo, vhi, rewrite, pend
            current, f_ext = zero + current_a, zero + external_torque_nm
            voltage = torque = zero
            vlo, vhi = -supply_v, supply_v
            rewrite, pend = True, None

        def set_supply(supply_v) -> None:
            nonlocal vlo, vhi
            vlo, vhi = -supply_v, supply_v

        def state() -> tuple:
            return current, voltage, torque, vhi, armature0 + h * damping

        def clamp_start(w, i0, v, ctrl, i_m) -> tuple:
            """The arms whose drive clamps: K i_cl - b w0 (speed-independent, armature + h b),
            i_cl the held-speed step's mean current at w0."""
            nonlocal damping
            s = 1.0 * (abs(i_m) > ilim)
            _, i_cl, _ = held_speed_step(i0, v, ke_n * w, r, decay, mean_gain, ilim, vhi, ops)
            damping = d_u + s * (b - d_u)
            return ((s, i0, i_cl), ctrl + s * (k * i_cl - b * w - ctrl), mh_h + s * (mb_h - mh_h),
                    i_m + s * (i_cl - i_m))

        def clamp_finish(clamp, w, v, i1, i_mean) -> tuple:
            """The clamped arms after the step: the held-speed step at the end speed gives the
            end current and the voltage that holds it; the mean current is i_cl."""
            nonlocal damping
            s, i0, i_cl = clamp
            i1c, _, v_held = held_speed_step(i0, v, ke_n * w, r, decay, mean_gain, ilim, vhi,
                                             ops)
            damping = d_u  # unclamped at the next step unless it clamps again
            return i1 + s * (i1c - i1), i_mean + s * (i_cl - i_mean), v + s * (v_held - v)

        # start, finish and advance (= finish then start, fused into one call for the plant's
        # inner loop) spell out the same unclamped arithmetic; tests/test_physics.py checks
        # that advance equals finish + start to the bit.
        def start(voltage_v, omega_rad_s) -> tuple:
            nonlocal pend, rewrite
            w, i0 = omega_rad_s, current
            v = clip(voltage_v, vlo, vhi)
            i_m = m10 * w + m11 * i0 + l10 * f_ext + l11 * v  # predicted mean (last step's F)
            ctrl = u_i * i0 + u_v * v + c_w * w  # the exact step's torque, explicit part
            size = abs(i_m)
            m_eff, clamp = mh_h, None
            if any_(size > ilim):
                clamp, ctrl, m_eff, i_m = clamp_start(w, i0, v, ctrl, i_m)
                size = abs(i_m)
            pend = (e1 * w + e2 * i0 + e4 * v, m_eff, m_eff * w + ctrl, i_m, f_ext, v, clamp)
            armature = None
            if clamp is not None or rewrite:
                rewrite = clamp is not None  # a clamped step: rewrite at the next one too
                armature = armature0 + h * damping
            return ctrl, f0 + (driven + dgear * (i_m * w >= zero)) * size, armature

        def finish(omega_rad_s) -> tuple:
            nonlocal current, f_ext, voltage, torque, pend
            a_i, m_eff, a_f, i_m, f_prev, v, clamp = pend
            w = omega_rad_s
            i1 = clip(a_i + e3 * w, nilim, ilim)
            f = m_eff * w - a_f  # the external torque MuJoCo applied over the step
            i_mean = i_m + l10 * (f - f_prev)  # the exact mean current for that torque
            if clamp is not None:
                i1, i_mean, v = clamp_finish(clamp, w, v, i1, i_mean)
            tau = k * i_mean
            current, f_ext, voltage, torque, pend = i1, f, v, tau, None
            return i1, v, tau

        def advance(voltage_v, omega_rad_s) -> tuple:
            nonlocal current, f_ext, voltage, torque, pend, rewrite
            # finish the pending step at its end speed w ...
            a_i, m_eff, a_f, i_m, f_prev, v, clamp = pend
            w = omega_rad_s
            i1 = clip(a_i + e3 * w, nilim, ilim)
            f = m_eff * w - a_f
            i_mean = i_m + l10 * (f - f_prev)
            if clamp is not None:
                i1, i_mean, v = clamp_finish(clamp, w, v, i1, i_mean)
            tau = k * i_mean
            current, f_ext, voltage, torque = i1, f, v, tau
            # ... and start the next from it
            v1 = clip(voltage_v, vlo, vhi)
            i_m = m10 * w + m11 * i1 + l10 * f + l11 * v1
            ctrl = u_i * i1 + u_v * v1 + c_w * w
            size = abs(i_m)
            m_eff, clamp = mh_h, None
            if any_(size > ilim):
                clamp, ctrl, m_eff, i_m = clamp_start(w, i1, v1, ctrl, i_m)
                size = abs(i_m)
            pend = (e1 * w + e2 * i1 + e4 * v1, m_eff, m_eff * w + ctrl, i_m, f, v1, clamp)
            armature = None
            if clamp is not None or rewrite:
                rewrite = clamp is not None
                armature = armature0 + h * damping
            return (i1, v, tau, ctrl, f0 + (driven + dgear * (i_m * w >= zero)) * size,
                    armature)

        def pending() -> bool:
            return pend is not None

        self._set_constants, self._set_state, self._set_supply = set_constants, set_state, \
            set_supply
        self._state, self.pending = state, pending
        self.start, self.finish, self.advance = start, finish, advance

    # -- episodes ----------------------------------------------------------------------------
    def reset(self, current_a: float | np.ndarray = 0.0,
              external_torque_nm: float | np.ndarray = 0.0) -> None:
        """Start an episode: current ``current_a`` (A, within the drive's limit), the nominal
        supply and, for the first step's prediction, the joint torque F MuJoCo applies besides
        the motor (gravity at the initial angle: ``-qfrc_bias``)."""
        if np.any(np.abs(current_a) > self._ilim):
            raise ValueError(f"initial current {current_a!r} A is beyond the drive's limit")
        self._set_state(current_a, external_torque_nm, self._supply)

    @property
    def current_a(self):
        """The armature current now (A)."""
        return self._state()[0]

    @property
    def voltage_v(self):
        """The voltage applied over the last step (V)."""
        return self._state()[1]

    @property
    def torque_nm(self):
        """The mean ideal-gear torque K mean(i) over the last step (N*m)."""
        return self._state()[2]

    @property
    def supply_voltage_v(self):
        """The supply now (V); a sag lowers it. The voltage is clipped to +-supply."""
        return self._state()[3]

    @supply_voltage_v.setter
    def supply_voltage_v(self, volts) -> None:
        self._set_supply(volts)

    @property
    def armature_kg_m2(self):
        """The joints' armature for the coupling now: N^2 J_rotor + h D (D = b where clamped)."""
        return self._state()[4]

    @property
    def armature0_kg_m2(self):
        """The physical armature, N^2 J_rotor (what the model holds between episodes)."""
        return self._armature0

    def start(self, voltage_v, omega_rad_s):  # replaced per instance by _bind_law
        """Before mj_step: the writes into MuJoCo for a step with the voltage ``voltage_v``
        (V, finite; clipped to the supply) from the joint speed ``omega_rad_s`` (rad/s).

        Returns:
            (ctrl, frictionloss, armature): the actuator's input (N*m, gear 1), the joint's
            frictionloss (N*m: Coulomb + gear friction) and its armature (kg*m^2) or None
            where it is unchanged.
        """
        raise NotImplementedError

    def finish(self, omega_rad_s) -> tuple:  # replaced per instance by _bind_law
        """After mj_step, with the end speed ``omega_rad_s`` (rad/s): the end current (A), the
        voltage applied over the step (V) and its mean ideal-gear torque (N*m)."""
        raise NotImplementedError

    def advance(self, voltage_v, omega_rad_s) -> tuple:  # replaced per instance by _bind_law
        """:meth:`finish` of the step started last, at its end speed ``omega_rad_s``, then
        :meth:`start` of the next from that speed, in one call (the same arithmetic).

        Returns:
            (current, voltage, torque) of the finished step, then (ctrl, frictionloss,
            armature) for the next.
        """
        raise NotImplementedError

    def pending(self) -> bool:  # replaced per instance by _bind_law
        """Whether a step was started and not finished."""
        raise NotImplementedError
