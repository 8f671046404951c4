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
from dataclasses import dataclass

import control as ct
import numpy as np

from armsim.linear import (  # noqa: F401 (the analysis' API, here since it began)
    GRID_POINTS,
    LOWEST_HZ,
    Margins,
    frequency_grid,
    margins,
    plant_ss,
    response,
    sampled_plant,
)
from armsim.params import ArmParams, MotorParams, SensorParams
from armsim.training.loop_laws import LAWS, NotLinearisable, feedback_law  # noqa: F401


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
