"""Many arms in ONE MuJoCo model, stepped by one ``mj_step``, with the motor vectorised.

Arm k of a batch is the single-arm model of ``armsim.sim`` (without its visual ghost) under
the prefix ``a{k}_`` (arm 0 keeps the plain names), each with its own payload, motor current,
reference, sensor noise seed and controller state. The arms share the arm and motor
parameters except the payload. The per-step arithmetic is the scalar loop's, done elementwise
in numpy, so arm k reproduces a single-arm run with the same settings (tests/test_batch.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import mujoco
import numpy as np

from armsim.params import ArmParams, MotorParams, ParamError, SensorParams, SimConfig
from armsim.sim import (
    ACTUATOR,
    DEFAULT_XML,
    JOINT,
    LINK,
    PAYLOAD,
    PAYLOAD_GEOM,
    PAYLOAD_RGBA,
    DivergenceError,
    Reference,
    apply_params,
    load_spec,
)


class BatchController(Protocol):
    def reset(self) -> None: ...

    def compute(self, t_s: float, reference_rad: np.ndarray, measured_rad: np.ndarray
                ) -> np.ndarray:
        """Volts for every arm."""
        ...


def prefix(k: int) -> str:
    return "" if k == 0 else f"a{k}_"


def build_batch_model(n_arms: int, arm: ArmParams, motor: MotorParams, physics_dt_s: float,
                      xml_path: Path | str = DEFAULT_XML, spacing_m: float = 0.8
                      ) -> mujoco.MjModel:
    """The scene with ``n_arms`` copies of the arm, ``spacing_m`` apart along x.

    Arm 0 is the scene's own arm. Arms 1.. are its physics only: the link and payload bodies
    with their inertials, joint and actuator, and no geoms or static bodies (all visual here),
    which halves the kinematics MuJoCo computes per arm. Batches are never rendered.
    """
    spec = load_spec(xml_path)
    apply_params(spec, arm, motor, physics_dt_s)
    physics = spec.copy()
    for geom in list(physics.body(LINK).find_all(mujoco.mjtObj.mjOBJ_GEOM)):
        physics.delete(geom)
    base_pos = np.asarray(physics.body(LINK).parent.pos, dtype=float)
    for k in range(1, n_arms):
        frame = spec.worldbody.add_frame(pos=list(base_pos + [spacing_m * k, 0.0, 0.0]))
        frame.attach_body(physics.copy().body(LINK), prefix(k), "")
    model = spec.compile()
    # The arms never interact, so every arm is its own constraint island; building and solving
    # hundreds of one-row islands costs about twice one Newton solve over all the friction
    # rows at once. That solve shares one line search across arms, so it is run to a tighter
    # tolerance (1e-10 instead of 1e-8) to give each arm its own forces within 1e-9
    # (tests/test_batch.py).
    if n_arms > 1:
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_ISLAND
        model.opt.tolerance = min(model.opt.tolerance, 1e-10)
    return model


@dataclass
class BatchTrajectory:
    """Per-column arrays of shape (n_steps, n_arms); rows as in ``armsim.sim.Trajectory``."""

    time_s: np.ndarray
    reference_rad: np.ndarray
    angle_rad: np.ndarray
    velocity_rad_s: np.ndarray
    voltage_v: np.ndarray
    current_a: np.ndarray
    torque_nm: np.ndarray
    payload_kg: np.ndarray

    def arm(self, k: int) -> np.ndarray:
        """Arm k as the (n_steps, 8) array of a single-arm ``Trajectory.data``."""
        cols = [self.time_s] + [getattr(self, c)[:, k] for c in (
            "reference_rad", "angle_rad", "velocity_rad_s", "voltage_v", "current_a",
            "torque_nm", "payload_kg")]
        return np.column_stack(cols)


class BatchSim:
    """N arms, their motors and sensors, in one model.

    Args:
        payloads_kg: one payload per arm (its length sets N).
        arm, motor, sensor, config: shared parameters (``arm.payload_kg`` is ignored).
        seeds: per-arm sensor-noise seeds (default: ``config.seed`` for every arm).
    """

    def __init__(self, payloads_kg: Sequence[float], arm: ArmParams | None = None,
                 motor: MotorParams | None = None, sensor: SensorParams | None = None,
                 config: SimConfig | None = None, seeds: Sequence[int] | None = None,
                 xml_path: Path | str = DEFAULT_XML) -> None:
        self.n = len(payloads_kg)
        if self.n < 1:
            raise ParamError("a batch needs at least one arm")
        self.arm = arm or ArmParams()
        self.motor_params = motor or MotorParams()
        self.sensor = sensor or SensorParams()
        self.config = config or SimConfig()
        self.seeds = list(seeds) if seeds is not None else [self.config.seed] * self.n
        if len(self.seeds) != self.n:
            raise ParamError(f"need one seed per arm: {len(self.seeds)} seeds, {self.n} arms")
        self.model = build_batch_model(self.n, self.arm, self.motor_params,
                                       self.config.physics_dt_s, xml_path)
        self.data = mujoco.MjData(self.model)
        self._scratch = mujoco.MjData(self.model)
        m = self.model

        def ids(kind, name):
            return np.array([mujoco.mj_name2id(m, kind, prefix(k) + name) for k in range(self.n)])

        jnt = ids(mujoco.mjtObj.mjOBJ_JOINT, JOINT)
        self._qadr, self._dadr = m.jnt_qposadr[jnt], m.jnt_dofadr[jnt]
        self._act = ids(mujoco.mjtObj.mjOBJ_ACTUATOR, ACTUATOR)
        self._pid = ids(mujoco.mjtObj.mjOBJ_BODY, PAYLOAD)
        self._pgeom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, PAYLOAD_GEOM)  # arm 0's
        # contiguous addresses let the loop use views instead of fancy indexing
        ar = np.arange(self.n)
        if not (np.array_equal(self._qadr, ar) and np.array_equal(self._dadr, ar)
                and np.array_equal(self._act, ar)):
            raise RuntimeError("batched arms' joints and actuators are not contiguous")
        self.initial_payloads = np.array(payloads_kg, dtype=float)
        self.set_payloads(self.initial_payloads)
        self.max_speed_rad_s = 10.0 * self.motor_params.no_load_speed_rad_s

    def set_payloads(self, payloads_kg: np.ndarray) -> None:
        p = np.broadcast_to(np.asarray(payloads_kg, dtype=float), (self.n,))
        if not np.all(np.isfinite(p) & (p >= 0) & (p <= 100)):
            raise ParamError("payloads must be finite masses in [0, 100] kg")
        m = self.model
        m.body_mass[self._pid] = p
        m.body_inertia[self._pid] = (0.4 * p * self.arm.payload_radius_m**2)[:, None]
        m.geom_rgba[self._pgeom] = PAYLOAD_RGBA if p[0] > 0 else (0.0, 0.0, 0.0, 0.0)
        mujoco.mj_setConst(m, self._scratch)
        self.payloads_kg = p.copy()

    def run(self, controller: BatchController, references: Sequence[Reference] | np.ndarray,
            payload_events: Sequence[tuple[float, np.ndarray | float]] = ()
            ) -> BatchTrajectory:
        """Run every arm for ``config.duration_s``.

        Args:
            controller: vectorised controller (volts for all arms from all measurements).
            references: one Reference per arm, or an array (n_steps, n_arms).
            payload_events: ``(time_s, payloads)`` with a payload per arm or one for all.
        """
        cfg = self.config
        dt, n_steps, spc, n = cfg.physics_dt_s, cfg.n_steps, cfg.steps_per_control, self.n
        times = np.arange(n_steps) * dt
        if isinstance(references, np.ndarray):
            ref = np.asarray(references, dtype=float)
        else:
            if len(references) != n:
                raise ParamError(f"need one reference per arm: {len(references)} for {n} arms")
            ref = np.column_stack([np.asarray(r.sample(times), dtype=float) for r in references])
        if ref.shape != (n_steps, n) or not np.all(np.isfinite(ref)):
            raise ValueError(f"references must be finite, shape ({n_steps}, {n})")
        events = sorted((round(t / dt), np.broadcast_to(np.asarray(p, float), (n,)).copy())
                        for t, p in payload_events)
        self.set_payloads(self.initial_payloads)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:n] = cfg.initial_angle_rad
        mujoco.mj_forward(m, d)
        controller.reset()

        n_ctrl = (n_steps + spc - 1) // spc
        sigma = self.sensor.noise_std_rad
        noise = (np.column_stack([np.random.default_rng(s).normal(0.0, sigma, n_ctrl)
                                  for s in self.seeds]) if sigma > 0
                 else np.zeros((n_ctrl, n)))
        res = self.sensor.resolution_rad

        p = self.motor_params
        tau = p.electrical_time_constant_s
        decay = math.exp(-dt / tau)
        mean_gain = tau / dt * (1.0 - decay)
        ke_n, r_ohm = p.back_emf_constant_v_s_per_rad * p.gear_ratio, p.resistance_ohm
        kt, vmax, ilim = p.joint_torque_per_amp_nm_per_a, p.supply_voltage_v, p.current_limit_a

        cols = {c: np.empty((n_steps, n)) for c in ("angle_rad", "velocity_rad_s", "voltage_v",
                                                     "current_a", "torque_nm", "payload_kg")}
        qpos, qvel, ctrl = d.qpos[:n], d.qvel[:n], d.ctrl[:n]
        angle, speed = cols["angle_rad"], cols["velocity_rad_s"]
        volts, amps, torques = cols["voltage_v"], cols["current_a"], cols["torque_nm"]
        payload_col = cols["payload_kg"]
        payload_from = 0  # the payload column is filled per interval between events
        current = np.zeros(n)
        payload = self.payloads_kg.copy()
        v_cmd = np.zeros(n)
        wmax = self.max_speed_rad_s
        step = mujoco.mj_step
        next_event = events.pop(0) if events else None
        for k in range(n_steps):
            if next_event is not None and k >= next_event[0]:
                payload_col[payload_from:k] = payload
                payload_from = k
                self.set_payloads(next_event[1])
                payload = next_event[1]
                next_event = events.pop(0) if events else None
            th, w = angle[k], speed[k]  # record the state in place, then use the rows
            th[:] = qpos
            w[:] = qvel
            if d.time < (k - 0.5) * dt:  # mj_step found NaN/inf/huge values and reset
                self.set_payloads(self.initial_payloads)
                raise DivergenceError(f"simulation diverged at t = {(k - 1) * dt:.4f} s: MuJoCo "
                                      f"found NaN, inf or huge values in the state and reset it")
            if not (np.abs(w).max() < wmax and np.abs(th).max() < math.inf):  # NaN fails too
                bad = np.nonzero(~(np.abs(w) < wmax) | ~np.isfinite(th))[0]
                self.set_payloads(self.initial_payloads)
                raise DivergenceError(
                    f"simulation diverged at t = {k * dt:.4f} s in arm(s) "
                    f"{', '.join(map(str, bad[:10]))}: speed {w[bad[0]]:.4g} rad/s "
                    f"(bound {wmax:.4g} rad/s)")
            if k % spc == 0:
                y = th + noise[k // spc] if sigma > 0 else th.copy()  # + 0.0 changes nothing
                if res:
                    y = np.floor(y / res + 0.5) * res
                v_cmd = np.asarray(controller.compute(k * dt, ref[k], y), dtype=float)
                if not np.all(np.isfinite(v_cmd)):
                    bad = np.nonzero(~np.isfinite(v_cmd))[0]
                    self.set_payloads(self.initial_payloads)
                    raise DivergenceError(
                        f"controller returned a non-finite voltage at t = {k * dt:.4f} s in "
                        f"arm(s) {', '.join(map(str, bad[:10]))} ({v_cmd[bad[0]]!r} V)")
            # the motor: DCMotor.step, elementwise
            v = np.minimum(np.maximum(v_cmd, -vmax), vmax)
            emf = ke_n * w
            i_ss = (v - emf) / r_ohm
            gap = current - i_ss
            i1 = i_ss + gap * decay
            i_mean = i_ss + gap * mean_gain
            # the mean lies between i(t) and i(t+h), and |i(t)| <= ilim: checking i1 suffices
            if np.abs(i1).max() > ilim:
                hit = np.abs(i1) > ilim
                i1 = np.where(hit, np.where(i1 > 0, ilim, -ilim), i1)
                i_mean = np.where(hit, np.minimum(np.maximum(i_mean, -ilim), ilim), i_mean)
                v = np.where(hit, np.minimum(np.maximum(r_ohm * i1 + emf, -vmax), vmax), v)
            torque = kt * i_mean
            volts[k] = v
            amps[k] = current
            torques[k] = torque
            current = i1
            ctrl[:] = torque
            step(m, d)
        payload_col[payload_from:] = payload
        self.set_payloads(self.initial_payloads)
        return BatchTrajectory(time_s=times, reference_rad=ref, **cols)
