"""The feedback laws of the controllers as discrete transfer functions, and the loop gains
and sensitivity peaks of a controller on linearised plants: ``armsim analyze``'s laws
(``armsim.experiments.margins``' docstring derives each) at the training layer, so that a
tuner can hold a candidate to a margin (``armsim.training.tuning``'s ``max_ms``).
"""

from __future__ import annotations

import math

import control as ct
import numpy as np

from armsim.errors import UserError
from armsim.params import ArmParams
from controllers.registry import LAW_OF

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
# registered forms whose law is another's (their own checkpoints)
LAWS.update({"ann-structural": LAWS["ann"], "ann-adaptive-structural": LAWS["ann-adaptive"]})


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
    what, name = LAWS[name], LAW_OF.get(name, name)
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
        return _discrete(num, np.polymul([1, -1], [1, -a]), h), what
    if name in ("ann", "ann-adaptive"):
        return _ann_law(controller, name, angle_rad), what
    kp, ki = float(controller.kp), float(controller.ki)
    ka = 0.0
    if getattr(getattr(controller, "ring", None), "ring0", None) is not None:
        what += ("; its ring schedule at 1 (nothing rings): the detuning it makes of a loop "
                 "that rings is a nonlinearity this linearisation leaves out")
    if name == "ctff-adaptive":
        m = controller.model
        _, dv_dp, _, _, _ = m.feedforward(arm.payload_kg, m.coulomb_nm, angle_rad, 0.0, 0.0,
                                          controller.friction_speed_rad_s,
                                          controller.gear_power_w)
        ka = float(controller.gamma_e) * kp * dv_dp**2  # V/(rad*s)
    if ka == 0.0:  # kp + ki h z/(z-1)
        return _discrete([kp + ki * h, -kp], [1.0, -1.0], h), what
    tau = m.inductance_h / m.resistance_ohm  # the feedforward's L di/dt (s)
    # kp + ki h z/(z-1) + ka h/(z-1) + ka tau/z, over z (z-1)
    return _discrete([kp + ki * h, -kp + ka * (h + tau), -ka * tau], [1.0, -1.0, 0.0],
                     h), what


def _ann_law(controller, name: str, angle_rad: float) -> ct.StateSpace:
    """ann's and ann-adaptive's feedback at a hold (armsim.experiments.margins' docstring)."""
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


# -- sensitivity peaks on the training structures -------------------------------------------
MARGIN_PAYLOADS_KG = (0.0, 0.75, 1.5)  # the robust cases' payload range, ends and middle
MS_GRID_POINTS = 4000  # log-spaced up to Nyquist: 0.35 % apart, a tenth of the 7 Hz mode's width
MS_WEIGHT = 10.0  # a tuner's cost per unit of the worst sensitivity peak beyond its bound
MS_UNSTABLE_LOSS = 50.0  # the cost added for a loop unstable on a margin plant


def margin_plants(control_dt_s: float, structures=None, payloads_kg=MARGIN_PAYLOADS_KG,
                  arm: ArmParams | None = None, motor=None, sensor=None
                  ) -> list[tuple[str, ArmParams, ct.StateSpace]]:
    """The sampled, linearised plants a tuner's margin constraint holds candidates to: each
    structure (``armsim.training.cases.TRAINING_STRUCTURES`` by default; a free play is
    linearised as rigid, so it adds nothing) at each payload, hanging at rest.

    Returns:
        ``(label, arm, plant)`` per distinct plant (``armsim.linear.sampled_plant``).
    """
    from armsim.linear import plant_ss, sampled_plant
    from armsim.params import MotorParams, SensorParams
    from armsim.training.cases import TRAINING_STRUCTURES

    arm0, motor, sensor0 = arm or ArmParams(), motor or MotorParams(), sensor or SensorParams()
    out, seen = [], set()
    for st in structures or TRAINING_STRUCTURES:
        key = (st.flex_hz, st.delay_s)
        if key in seen:
            continue
        seen.add(key)
        for p in payloads_kg:
            from dataclasses import replace

            a, s = st.apply(replace(arm0, payload_kg=p), sensor0)
            label = ("rigid" if st.flex_hz is None and not st.delay_s else st.name)
            out.append((f"{label} at {p:g} kg", a,
                        sampled_plant(plant_ss(a, motor, 0.0), control_dt_s, s.delay_s)))
    return out


def sensitivity_peak(loop: ct.StateSpace, w_rad_s: np.ndarray) -> float:
    """max |1 / (1 + L)| of the discrete loop gain ``loop`` over ``w_rad_s`` (rad/s); inf
    when the closed loop u = -L y is unstable (a grid version of ``armsim.linear.margins``'
    Ms, its response computed for all frequencies at once)."""
    cl = ct.feedback(loop, 1)
    # a pole on the unit circle to rounding is a mode the law cancels (kp (z-1)/(z-1) at ki 0)
    if cl.nstates and np.max(np.abs(np.linalg.eigvals(np.asarray(cl.A)))) > 1.0 + 1e-9:
        return math.inf
    a, b, c, d = (np.asarray(x, dtype=complex) for x in (loop.A, loop.B, loop.C, loop.D))
    z = np.exp(1j * w_rad_s * loop.dt)
    x = np.linalg.solve(z[:, None, None] * np.eye(a.shape[0]) - a, b[None])
    resp = (c[None] @ x)[:, 0, 0] + d[0, 0]
    return float(np.max(1.0 / np.abs(1.0 + resp)))


def sensitivity_peaks(controller, name: str, plants) -> list[float]:
    """Ms of ``controller`` (registered ``name``, one arm) on each of ``plants``
    (:func:`margin_plants`), the loop broken at the plant's input."""
    from armsim.linear import frequency_grid

    w = frequency_grid(controller.dt_s, MS_GRID_POINTS)
    out = []
    for _, arm, plant in plants:
        law, _ = feedback_law(controller, name, arm, 0.0)
        out.append(sensitivity_peak(ct.series(plant, law), w))
    return out


def margin_penalty(worst_ms: np.ndarray, max_ms: float) -> np.ndarray:
    """A tuner's cost for candidates' worst sensitivity peaks (``armsim.training.tuning``'s
    docstring): ``MS_WEIGHT`` per unit beyond ``max_ms``, ``MS_UNSTABLE_LOSS`` where
    unstable (inf)."""
    worst_ms = np.asarray(worst_ms, dtype=float)
    return np.where(np.isfinite(worst_ms), MS_WEIGHT * np.maximum(0.0, worst_ms - max_ms),
                    MS_UNSTABLE_LOSS)
