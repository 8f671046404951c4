"""Stability margins of the sampled control loop: the plant linearised at an operating point
(``armsim.linear``), the controller's feedback law as a discrete transfer function, the loop
broken at the plant's input.

The loop is the sampled one: the controller runs every ``control_dt_s`` h with its voltage
held (zero-order hold), so the plant is discretised at h (``armsim.linear.sampled_plant``,
with the sensor's delay exact, z^-m and a fractional part). The loop gain is

    L(z) = C(z) P_d(z),   u = -C(z) y (+ what does not depend on y),

and the margins are read from L(e^{j w h}) for 0 < w < pi / h (the Nyquist frequency):

| figure | definition |
|---|---|
| gain margin | 1 / \\|L\\| where L crosses the negative real axis (the one closest to 1 in dB) |
| phase margin | 180 deg + arg L where \\|L\\| = 1 (the one smallest in magnitude) |
| delay margin | min over gain crossovers of phase margin (rad) / w_c (s) |
| Ms | max \\|S\\| = 1 / min \\|1 + L\\| (inf when the closed loop is unstable) |
| bandwidth | lowest frequency where \\|T\\| = \\|L / (1 + L)\\| falls below 1/sqrt(2) |

These follow python-control's ``stability_margins`` (its choice of the reported crossing),
but are computed here on the state-space frequency response, crossings by bracketing on a
dense grid and refining (Brent): python-control's polynomial method loses its accuracy for
loops with poles near z = 1 (``tests/test_analyze.py`` checks the two agree where it holds).
**The closed loop's poles** decide stability; where it is unstable the margins are negative
and the loop's oscillation is predicted at the phase crossover where \\|L\\| > 1: a describing-
function argument, since the drive's saturation lowers the loop's gain until the oscillation's
amplitude makes the gain there 1 (Slotine and Li, *Applied Nonlinear Control*, 1991, 5.4).

**Feedback laws** (:data:`LAWS`), from the controller object itself (its gains as it runs):

* ``pid``, ``pid2dof``: C = kp + ki h z / (z - 1) + kd / (tau_d + h) (z - 1) / (z - a),
  a = tau_d / (tau_d + h), as ``controllers.pid`` computes it; pid2dof's prefilter and
  feedforward act on the reference only, outside the loop.
* ``ctff``: C = kp + ki h z / (z - 1): the PI on the model's error around the feedforward,
  which sees only the reference model's states (outside the loop).
* ``ctff-adaptive``: linearised about its converged state at a hold (the model at rest):
  the noise schedule's gain at 1 (no noise), the friction estimate's regressor 0 (the
  model at rest) and the payload law p_hat += h Y gamma_e kp e adding a delayed integral
  ka h / (z - 1), ka = gamma_e kp Y^2, with Y = dV_ff/dp at the operating angle, and, through
  the feedforward's L di/dt, ka (L/R) / z.
* ``ann``: its PI around the network's feedforward (which sees the model only) and its
  payload law p_hat += h f1 (gamma_i I + gamma_e kp e), f1 = dV/dp of the network at the
  operating angle at rest: C = kp + ki h z / (z - 1) + f1^2 h / (z - 1) (gamma_e kp +
  gamma_i ki h z / (z - 1)); noise gain 1.
* ``ann-adaptive``: the same at a hold, where its speed gates shut the weights' law and the
  payload law's integrator share: C = kp + ki h z / (z - 1) + f1^2 h gamma_pe kp / (z - 1)
  (``adapt=false``: ``ann``'s).

``tests/test_analyze.py`` checks each C(z) against the controller's own response to a small
perturbation of the reading at a hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import control as ct
import numpy as np
from scipy import optimize

from armsim.errors import UserError
from armsim.linear import plant_ss, sampled_plant
from armsim.params import ArmParams, MotorParams, SensorParams

LAWS = {"pid": "PID (derivative on the measurement)",
        "pid2dof": "its PID (the prefilter and feedforward act outside the loop)",
        "ctff": "its PI around the computed-torque feedforward",
        "ctff-adaptive": "its PI and payload law, converged at a hold (noise gain 1, model at "
                         "rest)",
        "ann": "its PI and payload law around the network's feedforward, converged at a hold "
               "(noise gain 1, model at rest)",
        "ann-adaptive": "its PI and payload law, converged at a hold (noise gain 1, model at "
                        "rest: the weights' speed gate shut)",
        "neural-fly": "its PI (ctff-adaptive's gains, the model's own rates off), converged at "
                      "a hold (noise gain 1, model at rest: both speed gates shut, a frozen)"}
GRID_POINTS = 20000  # frequency grid per loop, log-spaced up to the Nyquist frequency
LOWEST_HZ = 1e-3


class NotLinearisable(UserError):
    """A controller whose law has no linear form here."""


def _discrete(num, den, dt_s: float) -> ct.StateSpace:
    return ct.tf2ss(ct.tf(num, den, dt_s))


def feedback_law(controller, name: str, arm: ArmParams, angle_rad: float
                 ) -> tuple[ct.StateSpace, str]:
    """The controller's feedback C(z) (u = -C y) and what it stands for.

    Args:
        controller: the built controller (one arm).
        name: its registered name (a key of :data:`LAWS`).
        arm: the plant's arm (ctff-adaptive's payload law at its payload).
        angle_rad: the operating angle (rad).

    Raises:
        NotLinearisable: ``name`` is not one of :data:`LAWS`.
    """
    if name not in LAWS:
        raise NotLinearisable(f"controller {name} has no linear form for analyze; supported: "
                              f"{', '.join(LAWS)} (and their gains files)")
    h = controller.dt_s
    if name in ("pid", "pid2dof"):
        pid = controller if name == "pid" else controller.pid
        kp, ki, kd, tau = float(pid.kp), float(pid.ki), float(pid.kd), pid.tau_d
        a = tau / (tau + h)
        g = kd / (tau + h)
        # kp + ki h z/(z-1) + g (z-1)/(z-a), over (z-1)(z-a)
        num = np.polyadd(np.polyadd(kp * np.polymul([1, -1], [1, -a]),
                                    ki * h * np.array([1.0, -a, 0.0])),
                         g * np.polymul([1, -1], [1, -1]))
        return _discrete(num, np.polymul([1, -1], [1, -a]), h), LAWS[name]
    if name in ("ann", "ann-adaptive"):
        return _ann_law(controller, name, angle_rad), LAWS[name]
    kp, ki = float(controller.kp), float(controller.ki)
    ka = 0.0
    if name == "ctff-adaptive":
        m = controller.model
        _, dv_dp, _, _, _ = m.feedforward(arm.payload_kg, m.coulomb_nm, angle_rad, 0.0, 0.0,
                                          math, controller.friction_speed_rad_s,
                                          controller.gear_power_w)
        ka = float(controller.gamma_e) * kp * dv_dp**2  # V/(rad*s)
    if ka == 0.0:  # kp + ki h z/(z-1)
        return _discrete([kp + ki * h, -kp], [1.0, -1.0], h), LAWS[name]
    tau = m.inductance_h / m.resistance_ohm  # the feedforward's L di/dt (s)
    # kp + ki h z/(z-1) + ka h/(z-1) + ka tau/z, over z (z-1)
    return _discrete([kp + ki * h, -kp + ka * (h + tau), -ka * tau], [1.0, -1.0, 0.0],
                     h), LAWS[name]


def _ann_law(controller, name: str, angle_rad: float) -> ct.StateSpace:
    """ann's and ann-adaptive's feedback at a hold (module docstring)."""
    from controllers.ann.network import features

    h, sc = controller.dt_s, controller.scalars
    kp, ki = float(np.ravel(sc["kp"])[0]), float(np.ravel(sc["ki"])[0])
    _, f1 = controller.net.parts(features(angle_rad, 0.0, 0.0))
    f1 = float(f1[0])  # V/kg
    if name == "ann-adaptive" and controller.adapt:
        ge, gi = float(np.ravel(controller.adaptive["gamma_e_adaptive"])[0]), 0.0
    else:
        ge, gi = float(np.ravel(sc["gamma_e"])[0]), float(np.ravel(sc["gamma_i"])[0])
    a, b = f1 * f1 * h * ge * kp, f1 * f1 * h * h * gi * ki
    if b == 0.0:  # kp + ki h z/(z-1) + a/(z-1)
        return _discrete([kp + ki * h, -kp + a], [1.0, -1.0], h)
    # over (z-1)^2: kp (z-1)^2 + ki h z (z-1) + a (z-1) + b z
    num = np.array([kp + ki * h, -2 * kp - ki * h + a + b, kp - a])
    return _discrete(num, [1.0, -2.0, 1.0], h)


@dataclass
class Margins:
    """The margins of one loop (module docstring); frequencies in Hz, delays in s."""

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
    return np.array([(c @ np.linalg.solve(si * eye - a, b) + d)[0, 0] for si in s])


def _roots(f, w: np.ndarray, values: np.ndarray) -> list[float]:
    """Zeros of f on the grid ``w`` (sign changes of ``values``), refined by Brent."""
    idx = np.nonzero(np.signbit(values[:-1]) != np.signbit(values[1:]))[0]
    return [optimize.brentq(f, w[i], w[i + 1], xtol=1e-14, rtol=1e-13) for i in idx]


def margins(loop: ct.LTI, w: np.ndarray | None = None) -> Margins:
    """The margins of the loop gain ``loop`` (SISO, discrete or continuous; module docstring).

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


@dataclass
class Analysis:
    """One analysed loop: its parts, its loop gain and margins."""

    plant: str
    law: str
    loop: ct.StateSpace
    margins: Margins
    dt_s: float
    delay_s: float
    angle_rad: float
    payload_kg: float


def analyse(controller, name: str, arm: ArmParams, motor: MotorParams, sensor: SensorParams,
            control_dt_s: float, angle_rad: float = 0.0) -> Analysis:
    """Linearise plant and ``controller`` (registered ``name``) at ``angle_rad`` and the arm's
    payload, and compute the sampled loop's margins.

    Raises:
        NotLinearisable: the controller has no linear form here.
    """
    law, what = feedback_law(controller, name, arm, angle_rad)
    plant = sampled_plant(plant_ss(arm, motor, angle_rad), control_dt_s, sensor.delay_s)
    loop = ct.series(plant, law)
    kind = (f"flexible joint {arm.locked_motor_frequency_hz():.3g} Hz (k "
            f"{arm.joint_stiffness_nm_per_rad:.4g} N*m/rad)" if arm.flexible else
            f"backlash {arm.backlash_rad:g} rad linearised as rigid (a free play has no "
            f"linear model)" if arm.has_backlash else "rigid")
    return Analysis(f"{kind}, ZOH at {control_dt_s:g} s, delay {sensor.delay_s:g} s", what,
                    loop, margins(loop), control_dt_s, sensor.delay_s, angle_rad,
                    arm.payload_kg)


# -- what analyze writes ----------------------------------------------------------------------
TABLE = (("gain margin", "gain_margin_db", "dB"), ("phase margin", "phase_margin_deg", "deg"),
         ("delay margin", "delay_margin_s", "s"), ("Ms (sensitivity peak)", "sensitivity_peak",
                                                    "1"),
         ("closed-loop bandwidth", "bandwidth_hz", "Hz"),
         ("worst-margin frequency", "worst_margin_hz", "Hz"),
         ("phase crossover", "phase_crossover_hz", "Hz"),
         ("gain crossover", "gain_crossover_hz", "Hz"),
         ("closed loop stable", "closed_loop_stable", ""),
         ("least stable closed-loop pole's frequency", "unstable_pole_hz", "Hz"))


def _cell(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "NO"
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "inf" if isinstance(v, float) and v > 0 else "n/a"
    return f"{v:.4g}"


def markdown(a: Analysis, label: str) -> str:
    """The margins as a markdown table, with what was linearised."""
    d = a.margins.to_dict()
    d["worst_margin_hz"] = a.margins.worst_margin_hz
    lines = [f"### Margins of {label}", "",
             f"Plant: {a.plant}; linearised at {a.angle_rad:g} rad, payload "
             f"{a.payload_kg:g} kg (driving quadrant of the gear, Coulomb friction left out). "
             f"Law: {a.law}. Loop broken at the plant's input, sampled (discrete at "
             f"{a.dt_s:g} s).", "", "| figure | value | unit |", "|---|---|---|"]
    for what, key, unit in TABLE:
        v = a.margins.gain_margin_db if key == "gain_margin_db" else d.get(key)
        lines.append(f"| {what} | {_cell(v if v is not None else math.inf)} | {unit} |")
    if not a.margins.closed_loop_stable:
        lines += ["", f"The closed loop is **unstable**: expect a limit cycle near "
                      f"{a.margins.worst_margin_hz:.3g} Hz (the phase crossover where |L| > "
                      f"1), its amplitude set by the drive's limits."]
    return "\n".join(lines) + "\n"


def plot(a: Analysis, path, label: str) -> None:
    """Bode of the loop gain (crossovers marked) and its Nyquist curve near -1."""
    from armsim.plots import figure

    w = frequency_grid(a.dt_s, 4000)
    resp = response(a.loop, w)
    hz = w / (2 * math.pi)
    m = a.margins
    with figure(path, 2, 2, title=f"{label}: loop gain L = C P ({a.plant})",
                figsize=(11, 6.5)) as (fig, ax):
        gs = ax[0, 1].get_gridspec()
        for x in ax[:, 1]:
            x.remove()
        nyq = fig.add_subplot(gs[:, 1])
        mag, ph = ax[0, 0], ax[1, 0]
        mag.semilogx(hz, 20 * np.log10(np.abs(resp)))
        mag.axhline(0.0, color="k", lw=0.8)
        mag.set_ylabel("|L| (dB)")
        ph.semilogx(hz, np.degrees(np.unwrap(np.angle(resp))))
        ph.axhline(-180.0, color="k", lw=0.8)
        ph.set_ylabel("arg L (deg)")
        ph.set_xlabel("frequency (Hz)")
        for x, colour, text in ((m.gain_crossover_hz, "C1", f"PM {m.phase_margin_deg:.3g} deg"),
                                (m.phase_crossover_hz, "C3",
                                 f"GM {m.gain_margin_db:.3g} dB")):
            if math.isfinite(x):
                for axis in (mag, ph):
                    axis.axvline(x, color=colour, ls="--", lw=0.8, label=text)
        mag.legend(fontsize=8)
        for sign in (1, -1):
            nyq.plot(resp.real, sign * resp.imag, color="C0", lw=1.0)
        nyq.plot([-1], [0], "r+", ms=12)
        circle = np.exp(1j * np.linspace(0, 2 * math.pi, 200))
        if math.isfinite(m.sensitivity_peak):
            r = 1.0 / m.sensitivity_peak
            nyq.plot(-1 + r * circle.real, r * circle.imag, "r:", lw=0.8,
                     label=f"1/Ms = {r:.3g}")
        nyq.set_xlim(-3, 1.5)
        nyq.set_ylim(-2.5, 2.5)
        nyq.set_aspect("equal")
        nyq.set_xlabel("Re L")
        nyq.set_ylabel("Im L")
        nyq.set_title("stable" if m.closed_loop_stable else "closed loop UNSTABLE",
                      fontsize=9)
        if nyq.get_legend_handles_labels()[1]:
            nyq.legend(fontsize=8, loc="lower right")
