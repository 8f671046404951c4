"""The coupled simulation: MuJoCo arm + Python DC motor + a controller, recorded step by step.

The one place where the motor meets MuJoCo is :meth:`ArmSim.run`: every physics step the motor
is advanced exactly over the step at the current joint speed, and its mean joint torque is
written to the torque actuator before ``mj_step``. The controller is sampled every
``SimConfig.steps_per_control`` physics steps and its voltage is held in between.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import mujoco
import numpy as np

from armsim.errors import UserError
from armsim.faults import Faults
from armsim.motor import DCMotor
from armsim.params import ArmParams, MotorParams, ParamError, SensorParams, SimConfig

MODEL_DIR = Path(__file__).resolve().parent.parent / "arm_models"
DEFAULT_XML = MODEL_DIR / "scene.xml"
JOINT, LINK, PAYLOAD, ACTUATOR, GHOST = "shoulder", "link", "payload", "motor", "ghost"
PAYLOAD_GEOM, LINK_GEOM, GHOST_GEOM, CAMERA = "payload_geom", "link_geom", "ghost_link", "side"
PAYLOAD_RGBA = (0.15, 0.4, 0.85, 1.0)

COLUMNS = ("time_s", "reference_rad", "angle_rad", "velocity_rad_s", "voltage_v", "current_a",
           "torque_nm", "payload_kg")


class ModelError(UserError):
    """The MJCF file is missing, does not parse, or lacks a named element armsim needs."""


class DivergenceError(RuntimeError):
    """The simulation blew up (NaN/inf state, a speed beyond the physical bound, or a
    controller that returned a non-finite voltage); the message names the time."""


class Controller(Protocol):
    """What the simulation needs of a controller (``controllers.base.Controller`` implements it)."""

    def reset(self) -> None: ...

    def compute(self, t_s: float, reference_rad: float, measured_rad: float) -> float:
        """Armature voltage (V) from the reference and the measured angle at time t."""
        ...


class Reference(Protocol):
    def sample(self, t_s: np.ndarray) -> np.ndarray:
        """Reference angle (rad) at each time (s)."""
        ...


@dataclass
class Trajectory:
    """Recorded run, one row per physics step.

    Row k holds the state at ``time_s[k]`` (angle, velocity, current at that instant), the
    reference at that time, and the voltage applied and mean joint torque delivered over
    ``[time_s[k], time_s[k] + dt)``.
    """

    data: np.ndarray  # shape (n_steps, len(COLUMNS))

    def __getattr__(self, name: str) -> np.ndarray:
        if name in COLUMNS:
            return self.data[:, COLUMNS.index(name)]
        raise AttributeError(name)

    def to_csv(self, path: Path) -> None:
        import io

        from armsim.results import atomic_write_text

        buf = io.StringIO()
        np.savetxt(buf, self.data, delimiter=",", header=",".join(COLUMNS), comments="",
                   fmt="%.9g")
        atomic_write_text(path, buf.getvalue())


def load_spec(xml_path: Path | str = DEFAULT_XML) -> mujoco.MjSpec:
    """Parse the MJCF and check that it has every named element armsim needs."""
    xml_path = Path(xml_path)
    if not xml_path.is_file():
        raise ModelError(f"{xml_path}: MJCF file not found")
    try:
        spec = mujoco.MjSpec.from_file(str(xml_path))
    except Exception as exc:  # mujoco raises ValueError with a multi-line text
        raise ModelError(f"{xml_path}: does not parse: {str(exc).splitlines()[0]}") from None
    named = {"joint": (spec.joint, JOINT), "body": (spec.body, LINK),
             "payload body": (spec.body, PAYLOAD), "actuator": (spec.actuator, ACTUATOR),
             "ghost body": (spec.body, GHOST), "payload geom": (spec.geom, PAYLOAD_GEOM),
             "link geom": (spec.geom, LINK_GEOM), "ghost geom": (spec.geom, GHOST_GEOM),
             "camera": (spec.camera, CAMERA)}
    for what, (find, name) in named.items():
        if find(name) is None:
            raise ModelError(f"{xml_path}: lacks the {what} named '{name}'")
    return spec


def apply_params(spec: mujoco.MjSpec, arm: ArmParams, motor: MotorParams,
                 physics_dt_s: float) -> None:
    """Write every physical number of the parameters into the spec."""
    length = arm.link_length_m
    link = spec.body(LINK)
    link.mass = arm.link_mass_kg
    link.ipos = [0.0, 0.0, -length / 2]
    rod = arm.link_mass_kg * length**2 / 12.0
    link.inertia = [rod, rod, 1e-6]
    payload = spec.body(PAYLOAD)
    payload.pos = [0.0, 0.0, -length]
    payload.mass = arm.payload_kg
    payload.inertia = [arm.payload_inertia_kg_m2()] * 3
    spec.geom(PAYLOAD_GEOM).size = [arm.payload_radius_m, 0, 0]
    for g in (LINK_GEOM, GHOST_GEOM):
        spec.geom(g).fromto = [0, 0, 0, 0, 0, -length]
    joint = spec.joint(JOINT)
    joint.armature = motor.reflected_inertia_kg_m2
    joint.damping = [arm.viscous_damping_nm_s_per_rad, 0.0, 0.0]  # linear term only
    joint.frictionloss = arm.coulomb_friction_nm
    spec.option.timestep = physics_dt_s


def build_model(arm: ArmParams, motor: MotorParams, physics_dt_s: float,
                xml_path: Path | str = DEFAULT_XML) -> mujoco.MjModel:
    """Compile the MJCF with every physical number taken from the parameters."""
    spec = load_spec(xml_path)
    apply_params(spec, arm, motor, physics_dt_s)
    try:
        return spec.compile()
    except ValueError as exc:  # e.g. an element with impossible attributes
        raise ModelError(f"{xml_path}: does not compile: {str(exc).splitlines()[0]}") from None


class ArmSim:
    """One arm, its motor and its sensor. Build once, run many times.

    Args:
        arm, motor, sensor, config: parameters (defaults: the datasheet arm of ``armsim.params``).
        xml_path: MJCF scene with the named joint, bodies, actuator, ghost and camera.
    """

    def __init__(self, arm: ArmParams | None = None, motor: MotorParams | None = None,
                 sensor: SensorParams | None = None, config: SimConfig | None = None,
                 xml_path: Path | str = DEFAULT_XML) -> None:
        self.arm = arm or ArmParams()
        self.motor_params = motor or MotorParams()
        self.sensor = sensor or SensorParams()
        self.config = config or SimConfig()
        self.model = build_model(self.arm, self.motor_params, self.config.physics_dt_s, xml_path)
        self.data = mujoco.MjData(self.model)
        self._scratch = mujoco.MjData(self.model)  # mj_setConst resets qpos: never the live data
        m = self.model
        self._jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, JOINT)
        self._qadr = m.jnt_qposadr[self._jid]
        self._dadr = m.jnt_dofadr[self._jid]
        self._pid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, PAYLOAD)
        self._pgeom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, PAYLOAD_GEOM)
        self._ghost_mocap = m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, GHOST)]
        self.motor = DCMotor(self.motor_params, self.config.physics_dt_s)
        self.payload_kg = self.arm.payload_kg
        self.set_payload(self.arm.payload_kg)
        # A physical bound on the joint speed: ten times the no-load speed.
        self.max_speed_rad_s = 10.0 * self.motor_params.no_load_speed_rad_s

    # -- payload ---------------------------------------------------------------------------
    def set_payload(self, payload_kg: float) -> None:
        """Change the tip mass now, without rebuilding the model (kg, 0 allowed)."""
        if not (isinstance(payload_kg, int | float) and math.isfinite(payload_kg)
                and 0.0 <= payload_kg <= 100.0):
            raise ParamError(f"payload must be a finite mass in [0, 100] kg, got {payload_kg!r}")
        m = self.model
        m.body_mass[self._pid] = payload_kg
        m.body_inertia[self._pid] = self.arm.payload_inertia_kg_m2(payload_kg)
        m.geom_rgba[self._pgeom] = PAYLOAD_RGBA if payload_kg > 0 else (0, 0, 0, 0)
        # Derived constants (body_subtreemass, actuator_acc0, ...) follow the new mass.
        mujoco.mj_setConst(m, self._scratch)
        self.payload_kg = float(payload_kg)

    @property
    def total_inertia_kg_m2(self) -> float:
        """Link + payload + reflected rotor inertia about the joint (kg*m^2)."""
        return (self.arm.link_inertia_about_joint_kg_m2(self.payload_kg)
                + self.motor_params.reflected_inertia_kg_m2)

    def set_ghost(self, angle_rad: float) -> None:
        """Rotate the visual-only ghost link to the commanded angle."""
        self.data.mocap_quat[self._ghost_mocap] = (math.cos(angle_rad / 2), 0.0,
                                                   math.sin(angle_rad / 2), 0.0)

    def reset(self, angle_rad: float | None = None) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._qadr] = self.config.initial_angle_rad if angle_rad is None \
            else angle_rad
        mujoco.mj_forward(self.model, self.data)
        self.motor.reset()

    # -- the loop --------------------------------------------------------------------------
    def run(self, controller: Controller, reference: Reference,
            payload_events: Sequence[tuple[float, float]] = (),
            faults: Faults | None = None) -> Trajectory:
        """Run one closed-loop episode of ``config.duration_s``.

        Args:
            controller: gives volts from (t, reference, measured angle); sampled every
                ``config.control_dt_s`` and held between samples.
            reference: reference angle as a function of time.
            payload_events: ``(time_s, payload_kg)`` pairs; each takes effect at the first
                physics step at or after its time.
            faults: plant faults for this run (``armsim.faults``); None or empty for none.

        Raises:
            DivergenceError: NaN/inf state, a speed beyond ``max_speed_rad_s``, or a
                non-finite voltage from the controller, naming the time.
            ParamError: a payload event or fault outside the run, or out of range.
        """
        cfg = self.config
        dt, n, spc = cfg.physics_dt_s, cfg.n_steps, cfg.steps_per_control
        times = np.arange(n) * dt
        ref = np.asarray(reference.sample(times), dtype=float)
        if ref.shape != (n,) or not np.all(np.isfinite(ref)):
            raise ValueError("reference must give one finite angle per time step")
        faults = faults or Faults()
        sched = (faults.schedule(n, dt, spc, self.motor_params.supply_voltage_v, cfg.seed)
                 if faults else None)
        payload_events = list(payload_events) + list(sched.payload_events if sched else ())
        for t_s, kg in payload_events:
            if not (isinstance(t_s, int | float) and 0 <= t_s < cfg.duration_s):
                raise ParamError(f"payload event time must be in [0, {cfg.duration_s}) s, "
                                 f"got {t_s!r}")
            if not (isinstance(kg, int | float) and math.isfinite(kg) and 0 <= kg <= 100):
                raise ParamError(f"payload event mass must be in [0, 100] kg, got {kg!r}")
        events = sorted((round(t / dt), float(kg)) for t, kg in payload_events)
        initial_payload = self.arm.payload_kg
        self.set_payload(initial_payload)
        self.reset()
        controller.reset()

        rng = np.random.default_rng(cfg.seed)
        n_ctrl = (n + spc - 1) // spc
        noise = (rng.normal(0.0, self.sensor.noise_std_rad, n_ctrl)
                 if self.sensor.noise_std_rad > 0 else np.zeros(n_ctrl))
        res = self.sensor.resolution_rad
        faulty = sched is not None
        if faulty:
            noise = noise + sched.noise_rad
            fresh, stuck = sched.fresh, sched.stuck_rad
            supply, disturbance = sched.supply_v, sched.torque_nm
        y_good = math.nan  # the last reading that was not dropped

        m, d, motor = self.model, self.data, self.motor
        qpos, qvel, ctrl, qfrc = d.qpos, d.qvel, d.ctrl, d.qfrc_applied
        qa, da = self._qadr, self._dadr
        wmax = self.max_speed_rad_s
        half_dt = 0.5 * dt  # d.time runs with k * dt unless MuJoCo resets the data
        out = np.empty((n, len(COLUMNS)))
        payload = self.payload_kg
        next_event = events.pop(0) if events else None
        step, compute, motor_step = mujoco.mj_step, controller.compute, motor.step
        ref_list, noise_list = ref.tolist(), noise.tolist()  # Python floats: faster to index
        v_cmd = 0.0
        try:
            for k in range(n):
                if next_event is not None and k >= next_event[0]:
                    self.set_payload(next_event[1])
                    payload = next_event[1]
                    next_event = events.pop(0) if events else None
                th, w = qpos[qa], qvel[da]
                t = k * dt
                if not abs(w) < wmax or not math.isfinite(th) or d.time < t - half_dt:
                    if d.time < t - half_dt:  # mj_step found NaN/inf/huge values and reset
                        raise DivergenceError(
                            f"simulation diverged at t = {t - dt:.4f} s: MuJoCo found NaN, inf "
                            f"or huge values in the state and reset it")
                    raise DivergenceError(
                        f"simulation diverged at t = {t:.4f} s: angle {th:.4g} rad, speed "
                        f"{w:.4g} rad/s (bound {wmax:.4g} rad/s)")
                if k % spc == 0:
                    j = k // spc
                    y = th + noise_list[j]
                    if res:
                        y = math.floor(y / res + 0.5) * res
                    if faulty:
                        if fresh[j] or y_good != y_good:  # no good reading yet: take this one
                            y_good = y
                        if not fresh[j]:
                            y = y_good if stuck[j] != stuck[j] else stuck[j]
                    v_cmd = compute(t, ref_list[k], y)
                    if not -math.inf < v_cmd < math.inf:
                        raise DivergenceError(
                            f"controller {getattr(controller, 'name', type(controller).__name__)}"
                            f" returned a non-finite voltage ({v_cmd!r} V) at t = {t:.4f} s "
                            f"(reference {ref_list[k]:.4g} rad, measured {y:.4g} rad)")
                if faulty:
                    motor.supply_voltage_v = supply[k]
                    qfrc[da] = disturbance[k]
                i0 = motor.current_a
                tau = motor_step(v_cmd, w)
                ctrl[0] = tau
                out[k] = (t, ref_list[k], th, w, motor.voltage_v, i0, tau, payload)
                step(m, d)
        finally:
            self.set_payload(initial_payload)
            qfrc[da] = 0.0
            motor.supply_voltage_v = self.motor_params.supply_voltage_v
        return Trajectory(out)
