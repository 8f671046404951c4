"""Linear model of motor + arm from the same parameters, for python-control.

Linearised about the hanging rest position (angle 0, sin(theta) ~ theta), Coulomb friction
left out (it is not linear), current limit and voltage saturation not active:

    J w' = N eta Kt i - b w - m g l_c theta,   L i' = v - R i - Ke N w,   theta' = w

with J the total inertia about the joint (link, payload, reflected rotor inertia). The torque
gain N eta Kt is the gearbox's while the motor drives the load; the plant's gear passes
N Kt / eta when the load drives the motor and holds anything between at standstill
(``armsim.motor``): that is a friction proportional to the transmitted torque, with no linear
model either. The model is the plant's exactly (up to sin(theta)) for an ideal gear,
efficiency 1 (``tests/test_core_closed_loop.py``), and in the driving quadrant otherwise.

With a flexible joint (``ArmParams.joint_stiffness_nm_per_rad`` k, damping c) the model is the
two-inertia one, A = N^2 J_rotor on the motor side (with b), I_link on the link:

    A wm' = N eta Kt i - b wm + k (thl - thm) + c (wl - wm)
    I_link wl' = -k (thl - thm) - c (wl - wm) - m g l_c thl
    L i' = v - R i - Ke N wm

and the output is the link angle thl (``tests/test_flex_delay.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import control as ct
import numpy as np
from scipy import optimize

from armsim.params import ArmParams, MotorParams


def plant_ss(arm: ArmParams, motor: MotorParams, angle_rad: float = 0.0) -> ct.StateSpace:
    """Voltage (V) -> angle (rad); states theta (rad), omega (rad/s), current (A). With a
    flexible joint: voltage -> link angle, states motor angle, motor speed, link angle, link
    speed, current.

    Linearised about the link at rest at ``angle_rad`` (rad, 0 hangs down): gravity's
    stiffness is m g l_c cos(angle_rad) (N*m/rad)."""
    k_g = arm.gravity_moment_nm() * math.cos(angle_rad)  # N*m/rad
    b = arm.viscous_damping_nm_s_per_rad
    kt = motor.joint_torque_per_amp_nm_per_a
    ke = motor.back_emf_constant_v_s_per_rad * motor.gear_ratio
    r, ind = motor.resistance_ohm, motor.inductance_h
    if arm.flexible:
        ja, jl = motor.reflected_inertia_kg_m2, arm.link_inertia_about_joint_kg_m2()
        k, c = arm.joint_stiffness_nm_per_rad, arm.joint_damping_nm_s_per_rad
        a = np.array([[0.0, 1.0, 0.0, 0.0, 0.0],
                      [-k / ja, -(b + c) / ja, k / ja, c / ja, kt / ja],
                      [0.0, 0.0, 0.0, 1.0, 0.0],
                      [k / jl, c / jl, -(k + k_g) / jl, -c / jl, 0.0],
                      [0.0, -ke / ind, 0.0, 0.0, -r / ind]])
        return ct.ss(a, [[0.0]] * 4 + [[1.0 / ind]], [[0.0, 0.0, 1.0, 0.0, 0.0]], 0.0)
    j = arm.link_inertia_about_joint_kg_m2() + motor.reflected_inertia_kg_m2
    a = np.array([[0.0, 1.0, 0.0], [-k_g / j, -b / j, kt / j], [0.0, -ke / ind, -r / ind]])
    return ct.ss(a, [[0.0], [0.0], [1.0 / ind]], [[1.0, 0.0, 0.0]], 0.0)


def pid_closed_loop(plant: ct.LTI, kp: float, ki: float, kd: float, tau_d: float,
                    dt_s: float | None = None) -> ct.StateSpace:
    """Reference -> angle with u = (kp + ki/s) e - kd s/(tau_d s + 1) y.

    With ``dt_s`` the loop is discrete: the plant under zero-order hold, the integral by
    forward rectangles and the filtered derivative by backward Euler, as ``controllers.PID``.
    """
    if dt_s is None:
        s = ct.tf("s")
        c_pi, c_d = kp + ki / s, kd * s / (tau_d * s + 1)
        p = plant
    else:
        z = ct.tf([1.0, 0.0], [1.0], dt_s)
        # PID.compute: I_k = I_{k-1} + ki e_k dt, output uses I_k (integral includes e_k)
        c_pi = kp + ki * dt_s * z / (z - 1)
        a = tau_d / (tau_d + dt_s)
        c_d = kd / (tau_d + dt_s) * (z - 1) / (z - a)
        p = ct.c2d(plant, dt_s, method="zoh")
    # y/r = P C_pi / (1 + P (C_pi + C_d)), built in state space: polynomial algebra on
    # transfer functions with poles near z = 1 loses all accuracy.
    c_all = ct.tf2ss(ct.minreal(c_pi + c_d, verbose=False))
    loop = ct.feedback(p * c_all, 1)
    return loop * ct.tf2ss(ct.minreal(c_pi / (c_pi + c_d), verbose=False))


def sampled_plant(plant: ct.StateSpace, dt_s: float, delay_s: float = 0.0) -> ct.StateSpace:
    """The plant as the controller samples it: its input held (zero-order hold) over each
    control period ``dt_s`` (s), its output read ``delay_s`` (s, >= 0) late, exactly.

    With delay tau = m h + f (0 <= f < h, h = ``dt_s``) the reading at sample k is
    y(k h - tau). For f = 0 that is the ZOH model's output delayed by z^-m. For f > 0, the
    state at k h - f follows from the last sample's exactly, x(k h - f) = Phi(h - f) x[k-1] +
    Gamma(h - f) u[k-1] (Phi, Gamma the ZOH matrices over h - f), so the reading is the system
    (A_d, B_d, C Phi(h - f), C Gamma(h - f)) delayed by z^-(m + 1): no Pade approximation.

    Returns:
        A discrete state space (dt ``dt_s``): voltage (V) -> angle read (rad).
    """
    if not (dt_s > 0 and delay_s >= 0):
        raise ValueError(f"need dt_s > 0 and delay_s >= 0, got {dt_s!r}, {delay_s!r}")
    d = ct.c2d(plant, dt_s, method="zoh")
    m = int(math.floor(delay_s / dt_s + 1e-9))
    f = delay_s - m * dt_s
    if f > 1e-9 * dt_s:
        part = ct.c2d(plant, dt_s - f, method="zoh")  # Phi(h - f), Gamma(h - f)
        d = ct.ss(d.A, d.B, plant.C @ part.A, plant.C @ part.B + plant.D, dt_s)
        m += 1
    if m == 0:
        return d
    shift = ct.ss(np.eye(m, k=-1), np.eye(m, 1), np.eye(1, m, m - 1), 0.0, dt_s)  # z^-m
    return ct.series(d, shift)


# -- the margins of a sampled loop (armsim.experiments.margins' docstring defines them) ----
GRID_POINTS = 20000  # frequency grid per loop, log-spaced up to the Nyquist frequency
LOWEST_HZ = 1e-3


@dataclass
class Margins:
    """The margins of one loop (``armsim.experiments.margins`` defines them); frequencies in
    Hz, delays in s."""

    gain_margin: float  # ratio (inf: no phase crossover)
    gain_margin_db: float
    phase_crossover_hz: float
    phase_margin_deg: float
    gain_crossover_hz: float
    delay_margin_s: float
    sensitivity_peak: float  # Ms (inf when the closed loop is unstable)
    sensitivity_peak_hz: float
    bandwidth_hz: float
    closed_loop_stable: bool
    unstable_pole_hz: float  # frequency of the least stable closed-loop pole
    all_gain_margins: list = field(default_factory=list)  # (ratio, Hz) per crossing
    all_phase_margins: list = field(default_factory=list)  # (deg, Hz) per crossing

    @property
    def worst_margin_hz(self) -> float:
        """Where the loop comes closest to -1 (stable), or where it is predicted to oscillate
        (unstable): the phase crossover with |L| > 1 nearest the least stable pole."""
        if self.closed_loop_stable:
            return self.sensitivity_peak_hz
        over = [hz for g, hz in self.all_gain_margins if g < 1.0]
        if not over:
            return self.unstable_pole_hz
        return min(over, key=lambda hz: abs(hz - self.unstable_pole_hz))

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["worst_margin_hz"] = self.worst_margin_hz
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in d.items()}


def frequency_grid(dt_s: float, n: int = GRID_POINTS) -> np.ndarray:
    """rad/s, log-spaced from LOWEST_HZ to just below the Nyquist frequency pi / dt_s."""
    return np.logspace(math.log10(2 * math.pi * LOWEST_HZ), math.log10(math.pi / dt_s),
                       n)[:-1]


def response(loop: ct.LTI, w_rad_s) -> np.ndarray:
    """L(e^{j w h}) (discrete) or L(j w) (continuous) at ``w_rad_s``."""
    w = np.atleast_1d(np.asarray(w_rad_s, dtype=float))
    s = np.exp(1j * w * loop.dt) if loop.isdtime(strict=True) else 1j * w
    a, b, c, d = (np.asarray(x) for x in (loop.A, loop.B, loop.C, loop.D))
    eye = np.eye(a.shape[0])
    x = np.linalg.solve(s[:, None, None] * eye - a, np.broadcast_to(b, (len(s), *b.shape)))
    return (c @ x + d)[:, 0, 0]  # one solve per frequency, as numpy's loop over the stack


def _roots(f, w: np.ndarray, values: np.ndarray) -> list[float]:
    """Zeros of f on the grid ``w`` (sign changes of ``values``), refined by Brent."""
    idx = np.nonzero(np.signbit(values[:-1]) != np.signbit(values[1:]))[0]
    return [optimize.brentq(f, w[i], w[i + 1], xtol=1e-14, rtol=1e-13) for i in idx]


def margins(loop: ct.LTI, w: np.ndarray | None = None) -> Margins:
    """The margins of the loop gain ``loop`` (SISO, discrete or continuous;
    ``armsim.experiments.margins``' docstring defines each figure).

    Args:
        loop: L, the loop gain (negative feedback u = -L y closes it).
        w: the search grid, rad/s (default :func:`frequency_grid`; continuous loops need one).
    """
    if w is None:
        if not loop.isdtime(strict=True):
            raise ValueError("a continuous loop needs its frequency grid w (rad/s)")
        w = frequency_grid(loop.dt)
    loop = ct.ss(loop)
    resp = response(loop, w)

    def mag1(x):
        return abs(response(loop, x)[0]) - 1.0

    def imag(x):
        return response(loop, x)[0].imag

    gms = []
    for wc in _roots(imag, w, resp.imag):
        val = response(loop, wc)[0]
        if val.real < 0:
            gms.append((1.0 / abs(val), wc))
    pms = []
    for wc in _roots(mag1, w, np.abs(resp) - 1.0):
        ph = math.degrees(np.angle(response(loop, wc)[0]))
        pms.append(((ph % 360.0) - 180.0, wc))
    gm, wpc = min(gms, key=lambda g: abs(math.log(g[0]))) if gms else (math.inf, math.nan)
    pm, wgc = min(pms, key=lambda p: abs(p[0])) if pms else (math.inf, math.nan)
    delays = [math.radians(p) / wc for p, wc in pms]
    dm = min(delays) if delays else math.inf
    dist = np.abs(resp + 1.0)
    k = int(np.argmin(dist))
    lo, hi = w[max(k - 1, 0)], w[min(k + 1, len(w) - 1)]
    best = optimize.minimize_scalar(lambda x: abs(response(loop, x)[0] + 1.0),
                                    bounds=(lo, hi), method="bounded",
                                    options={"xatol": 1e-12 * hi})
    sm, wms = (best.fun, best.x) if best.fun < dist[k] else (dist[k], w[k])
    t = np.abs(resp / (1.0 + resp))
    below = np.nonzero(t < 1.0 / math.sqrt(2.0))[0]
    bw = w[below[0]] / (2 * math.pi) if below.size else math.nan
    cl = ct.feedback(loop, 1)
    poles = np.linalg.eigvals(np.asarray(cl.A)) if cl.nstates else np.zeros(0)
    if loop.isdtime(strict=True):
        growth = np.abs(poles)
        stable = bool(np.all(growth < 1.0))
        worst = poles[np.argmax(growth)] if poles.size else 0.0
        pole_hz = abs(np.angle(worst)) / (2 * math.pi * loop.dt)
    else:
        stable = bool(np.all(poles.real < 0))
        worst = poles[np.argmax(poles.real)] if poles.size else 0.0
        pole_hz = abs(worst.imag) / (2 * math.pi)
    two_pi = 2 * math.pi
    ms = 1.0 / sm if stable else math.inf  # S has unstable poles: no finite peak
    return Margins(gm, 20 * math.log10(gm) if math.isfinite(gm) else math.inf, wpc / two_pi,
                   pm, wgc / two_pi, dm, ms, wms / two_pi, bw, stable, pole_hz,
                   [(g, x / two_pi) for g, x in gms], [(p, x / two_pi) for p, x in pms])
