"""The plant: N >= 1 arms in one MuJoCo model, each with its DC motor and encoder, stepped one
control period at a time.

Every run uses this one class: a single arm (N = 1, the scene with its geoms, ghost and
camera) or a batch (arms 1.. physics only, see ``armsim.model``). Each physics step of length
h, for every arm at once::

    payload events due now  ->  divergence checks
    -> [control sample: encoder reading -> controller -> voltage, held for the period]
    -> supply and external torque (faults)  ->  motor start (armsim.motor.CoupledMotor: the
       actuator's input, the joint's frictionloss = Coulomb + gear loss, and its armature
       when the drive's clamp state or the payload changed)  ->  mj_step
    -> state (angle, speed) at the step's end  ->  motor finish at the end speed (the exact
       end current, applied voltage and mean torque of the step)  ->  record the row

The finish of a step and the start of the next are one call (``CoupledMotor.advance``) where
nothing has to look at the state in between; before an observation is yielded, a payload
event or the episode's end, the step is finished on its own. Either way row k holds the state
at t_k and the voltage and torque over [t_k, t_k + h).

The stepping is :func:`rollout`, compiled (``armsim.jit``): the laws of ``armsim.motor`` and
``armsim.sensor`` (compiled functions of one arm, in a loop over the arms), the faults' rows,
the record and ``mj_step`` itself, without the GIL. A controller with a compiled law (the
built-in ones: ``compiled_law()``) is sampled inside it, so a rollout is one compiled call
between payload events; any other controller (a Python plug-in) and the step API get the
reading at each control instant and give the voltage back from Python. Arm k of a batch
matches a single-arm run of the same settings to 1e-9 (``tests/test_plant.py``; MuJoCo's
solver sees the arms together), and the compiled loop gives the bits of the Python one
(``tests/test_kernels.py``).

**Flexible joints and delays** (``ArmParams.joint_stiffness_nm_per_rad``,
``SensorParams.delay_s``). The loop reads and writes each arm's entries of MuJoCo's arrays by
index (the shoulder's qpos and dof, the actuator, and the flexible joint's, ``_index``), so a
batch may mix rigid and flexible arms. For a flexible arm the "angle" and "speed" everywhere
(the encoder's input, the record's ``angle_rad`` and ``velocity_rad_s``, the observation, the
divergence check) are the link's, q_shoulder + q_flex, while the motor's back-EMF, friction
and gear loss see the motor side's speed (the shoulder's) and its coupled step moves the
motor side's inertia N^2 J_rotor alone (``armsim.model`` derives this); an external torque
acts on the link. An episode starts with each flexible joint at its static deflection under
gravity, so the link rests at the initial angle. The encoder reads the angle ``delay_s``
before each control instant from a ring buffer of the angles of the last steps
(``armsim.sensor``), in every mode (compiled laws, Python controllers, the step API). A rigid
arm with no delay runs the arithmetic it ran before these existed, to the bit.

Two ways in:

* :meth:`Plant.reset` then :meth:`Plant.step` ``(volts) -> Observation``, for a loop of
  your own (an RL agent, MPC, the Gymnasium environment);
* :meth:`Plant.run` ``(controller, reference) -> Trajectory``, the rollout every script uses:
  the same stepping with the controller sampled at each control instant.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import mujoco
import numpy as np

from armsim.errors import DivergenceError
from armsim.faults import Faults
from armsim.io import signal_received
from armsim.jit import (
    CompiledLaw,
    address,
    call_law,
    f8_array,
    f8_pointer,
    helper,
    i4_array,
    i8_array,
    kernel,
    mj_step,
)
from armsim.model import (
    ACTUATOR,
    DEFAULT_XML,
    FLEX,
    GHOST,
    JOINT,
    PAYLOAD,
    PAYLOAD_GEOM,
    PAYLOAD_RGBA,
    build_model,
    prefix,
    refresh_backlash_rows,
)
from armsim.motor import (
    ARMATURE0,
    CURRENT,
    DAMPING,
    ENABLED,
    N_CONSTS,
    N_STATE,
    SUPPLY,
    TORQUE,
    VOLTAGE,
    CoupledMotor,
    H,
    finish_arm,
    start_arm,
)
from armsim.params import (
    ArmParams,
    MotorParams,
    ParamError,
    SensorParams,
    SimConfig,
    check_flexible_step,
)
from armsim.quantity import PAYLOAD_MASS
from armsim.resources import check_memory, note_arm_steps
from armsim.sensor import Encoder, delayed_angle, read_arm, record_angle
from armsim.trajectory import ARM_COLUMNS, Trajectory

RECORDED = ("angle_rad", "velocity_rad_s", "voltage_v", "current_a", "torque_nm")

# The compiled loop comes back to Python at least every CHECK_ARM_STEPS arm-steps (about 0.2 s
# for the slowest compiled law on 2 cores), so that a signal acts at once (the main thread runs
# its handler there; a shard's thread stops there once the handler has noted it).
CHECK_ARM_STEPS = 50_000
MAX_PAYLOAD_KG = PAYLOAD_MASS.high
MAX_TORQUE_NM = mujoco.mjMAXVAL  # 1e10: MuJoCo zeroes a larger control (a "huge value" warning)
# Memory of a recorded episode, per physics step and arm: the record (5 x 8 bytes) and the
# reference row (8), then the trajectory's 8 columns and the metrics' working arrays (about
# 20 x 8).
BYTES_PER_ARM_STEP = 5 * 8 + 8 + 20 * 8 + 8 * 8


class ControllerProtocol(Protocol):
    """What a run needs of a controller (``controllers.base.Controller`` implements it): volts
    from the reference and the measured angle, floats for one arm, (N,) arrays for N arms."""

    def reset(self) -> None: ...

    def compute(self, t_s: float, reference_rad, measured_rad): ...


class Reference(Protocol):
    def sample(self, t_s: np.ndarray) -> np.ndarray:
        """Reference angle (rad) at each time (s)."""
        ...


@dataclass(frozen=True)
class Observation:
    """The plant at a control instant: what a controller may use (``measured_rad``: the
    encoder reading with noise, quantisation, delay and sensor faults) and the true state (for
    logging, rewards and privileged observations; with a flexible joint the link's angle and
    speed). Floats for one arm, (N,) arrays for N."""

    time_s: float
    measured_rad: float | np.ndarray
    angle_rad: float | np.ndarray
    velocity_rad_s: float | np.ndarray
    current_a: float | np.ndarray
    payload_kg: float | np.ndarray


def arm_count(arm, motor, sensor, n_arms: int | None, config: SimConfig,
              seeds: Sequence[int] | None) -> tuple[int, list[int]]:
    """(N, one noise seed per arm) of a plant's arguments: ``n_arms``, else the length of the
    per-arm parameter sequences given (all alike), else 1; seeds default to ``config.seed``.

    Raises:
        ParamError: sequences of different lengths, N < 1, or not one seed per arm.
    """
    if n_arms is None:
        lengths = {len(v) for v in (arm, motor, sensor)
                   if v is not None and not isinstance(v, ArmParams | MotorParams |
                                                       SensorParams)}
        if len(lengths) > 1:
            raise ParamError(f"per-arm parameters of different lengths: {sorted(lengths)}")
        n_arms = lengths.pop() if lengths else 1
    if not (isinstance(n_arms, int) and n_arms >= 1):
        raise ParamError(f"a plant needs at least one arm, got n_arms={n_arms!r}")
    seeds = [config.seed] * n_arms if seeds is None else list(seeds)
    if len(seeds) != n_arms:
        raise ParamError(f"need one seed per arm: {len(seeds)} seeds, {n_arms} arms")
    return n_arms, seeds


def _per_arm(value, n: int, kind: type, name: str) -> list:
    values = [value] if isinstance(value, kind) else list(value)
    if len(values) == 1:
        values = values * n
    if len(values) != n:
        raise ParamError(f"need one {name} or one per arm ({n}), got {len(values)}")
    return values


# -- the compiled loop ------------------------------------------------------------------------
# Entries of the pointer table (addresses of the arrays the loop reads and writes: the arms'
# entries of MjData/MjModel arrays and the episode's own arrays), of the integer and float
# settings, and the loop's answers.
# T_QPOS .. T_QFRC: MuJoCo's whole arrays, read and written at each arm's entries (T_IDX).
(T_QPOS, T_QVEL, T_CTRL, T_FRICTION, T_ARMATURE, T_QFRC, T_WARN, T_MC, T_MS, T_PS, T_REF,
 T_NOISE, T_FRESH, T_STUCK, T_GOOD, T_SUPPLY, T_TORQUE, T_REC, T_VCMD, T_Y, T_WMAX, T_CPARAMS,
 T_CSTATE, T_IDX, T_HIST, T_DELAY, T_ENABLE) = range(27)
N_TABLE = 27
(I_K, I_J, I_PENDING, I_PHASE, I_NEXT_EVENT, I_NSTEPS, I_NSAMPLES, I_SPC, I_MODE, I_NREC, I_N,
 I_MODEL, I_DATA, I_SUPPLY, I_TORQUE, I_RECORD, I_END, I_LAW, I_NQ, I_NV, I_NU, I_FLEX,
 I_HLEN, I_ENABLE) = range(24)
N_INTS = 24
F_DT, F_RESOLUTION = range(2)
# the plant state rows: the link's angle and speed now and at the start of the pending step,
# and the motor side's speed now (the shoulder's; the link's for a rigid arm)
P_TH, P_W, P_THP, P_WP, P_WM = range(5)
N_PS = 5
# the index rows (T_IDX), one column per arm: the shoulder's qpos and dof address, the
# actuator, the flexible joint's qpos and dof address (-1: a rigid arm)
X_Q, X_V, X_ACT, X_FQ, X_FV = range(5)
# modes: the step API (finish and yield at every control instant), a Python controller called
# at every control instant, a compiled controller sampled inside the loop
STEP_API, PYTHON, COMPILED = range(3)
# phases: where the loop resumes
AT_INSTANT, AFTER_INSTANT_EVENT, HAVE_VOLTAGE, IN_PERIOD, AFTER_PERIOD_EVENT = range(5)
# answers
DONE, SAMPLE, EVENT, DIVERGED, BAD_VOLTAGE = range(5)
_RESETS = (int(mujoco.mjtWarning.mjWARN_BADQPOS), int(mujoco.mjtWarning.mjWARN_BADQVEL),
           int(mujoco.mjtWarning.mjWARN_BADQACC))
_BAD_CTRL = int(mujoco.mjtWarning.mjWARN_BADCTRL)
W_BADQPOS, W_BADQVEL, W_BADQACC = _RESETS


@kernel
def _state_ok(w, wmax, warn) -> bool:
    """No speed at or beyond its bound (nor NaN), and, where a speed is exactly 0, no reset of
    the data by mj_step (it resets on NaN, inf or huge values, with a warning)."""
    nonzero = True
    for i in range(w.size):
        if not abs(w[i]) < wmax[i]:
            return False
        nonzero = nonzero and w[i] != 0.0
    # warn holds MuJoCo's (lastinfo, number) pairs: number at 2 w + 1
    return nonzero or (warn[2 * W_BADQPOS + 1] + warn[2 * W_BADQVEL + 1]
                       + warn[2 * W_BADQACC + 1]) == 0


@helper
def _arm_state(qpos, qvel, idx, i):
    """Arm i's (link angle, link speed, motor-side speed) from MuJoCo's arrays: the shoulder's
    angle and speed, plus the flexible joint's where the arm has one (rad, rad/s)."""
    th, wm = qpos[idx[X_Q, i]], qvel[idx[X_V, i]]
    w = wm
    if idx[X_FQ, i] >= 0:
        th, w = th + qpos[idx[X_FQ, i]], wm + qvel[idx[X_FV, i]]
    return th, w, wm


@kernel
def _finish_step(mc, ms, ps, w, rec, ints) -> None:
    """Finish every arm's pending step at the motor-side end speed w; record its row."""
    r = ints[I_NREC]
    record = ints[I_RECORD] != 0
    for i in range(w.size):
        i0 = ms[CURRENT, i]
        finish_arm(mc, ms, i, w[i])
        if record:
            rec[0, r, i], rec[1, r, i], rec[2, r, i] = ps[P_THP, i], ps[P_WP, i], ms[VOLTAGE, i]
            rec[3, r, i], rec[4, r, i] = i0, ms[TORQUE, i]
    ints[I_NREC] = r + 1
    ints[I_PENDING] = 0


@kernel
def rollout(table, ints, floats) -> int:
    """The plant's episode (``Plant._steps``), compiled: runs from where ``ints`` says until
    the episode ends (DONE), a voltage is needed from Python (SAMPLE), a payload event is due
    (EVENT, the step before it finished), or a failure (DIVERGED, BAD_VOLTAGE), and returns
    which; ``ints`` then says where to resume; ``ints[I_LAW]``: the address of the compiled
    controller (COMPILED mode)."""
    n = ints[I_N]
    n_steps, n_samples, spc = ints[I_NSTEPS], ints[I_NSAMPLES], ints[I_SPC]
    mode = ints[I_MODE]
    m_addr, d_addr = ints[I_MODEL], ints[I_DATA]
    dt, q = floats[F_DT], floats[F_RESOLUTION]
    nq, nv = ints[I_NQ], ints[I_NV]
    qpos, qvel = f8_array(table[T_QPOS], nq), f8_array(table[T_QVEL], nv)
    ctrl, friction = f8_array(table[T_CTRL], ints[I_NU]), f8_array(table[T_FRICTION], nv)
    armature, qfrc = f8_array(table[T_ARMATURE], nv), f8_array(table[T_QFRC], nv)
    idx = i8_array(table[T_IDX], (5, n))
    has_flex = ints[I_FLEX] != 0
    delayed = ints[I_HLEN] > 1
    hist = f8_array(table[T_HIST], (ints[I_HLEN], n))
    delay = i8_array(table[T_DELAY], n)
    warn = i4_array(table[T_WARN], 2 * (_BAD_CTRL + 1))
    mc, ms = f8_array(table[T_MC], (N_CONSTS, n)), f8_array(table[T_MS], (N_STATE, n))
    ps = f8_array(table[T_PS], (N_PS, n))
    noise, fresh = f8_array(table[T_NOISE], (n_samples, n)), f8_array(table[T_FRESH],
                                                                       (n_samples, n))
    stuck, good = f8_array(table[T_STUCK], (n_samples, n)), f8_array(table[T_GOOD], n)
    has_supply, has_torque = ints[I_SUPPLY] != 0, ints[I_TORQUE] != 0
    has_enable = ints[I_ENABLE] != 0
    enable = f8_array(table[T_ENABLE], (n_steps if has_enable else 0, n))
    supply = f8_array(table[T_SUPPLY], (n_steps if has_supply else 0, n))
    torque = f8_array(table[T_TORQUE], (n_steps if has_torque else 0, n))
    rec = f8_array(table[T_REC], (5, n_steps if ints[I_RECORD] != 0 else 0, n))
    vcmd, y, wmax = f8_array(table[T_VCMD], n), f8_array(table[T_Y], n), f8_array(table[T_WMAX],
                                                                                  n)
    th, w, wm = ps[P_TH], ps[P_W], ps[P_WM]
    k, phase = ints[I_K], ints[I_PHASE]
    while True:
        if phase == AT_INSTANT:  # a control instant at step k (k = n_steps ends the episode)
            if k >= ints[I_NEXT_EVENT]:
                if ints[I_PENDING]:
                    _finish_step(mc, ms, ps, wm, rec, ints)
                ints[I_K], ints[I_PHASE] = k, AFTER_INSTANT_EVENT
                return EVENT
            phase = AFTER_INSTANT_EVENT
        if phase == AFTER_INSTANT_EVENT:
            # a huge control is looked for once a control period (MuJoCo's counter)
            if not _state_ok(w, wmax, warn) or warn[2 * _BAD_CTRL + 1] != 0 or \
                    (has_flex and not _state_ok(wm, wmax, warn)):
                ints[I_K] = k
                return DIVERGED
            j = ints[I_J]
            for i in range(n):
                angle = delayed_angle(hist, k, delay[i], i) if delayed else th[i]
                y[i], good[i] = read_arm(angle, noise[j, i], q, fresh[j, i], stuck[j, i],
                                         good[i])
            ints[I_J] = j + 1
            if mode == COMPILED and k < n_steps:
                call_law(ints[I_LAW], n, k * dt, f8_pointer(table[T_REF] + 8 * n * k),
                         f8_pointer(table[T_Y]), f8_pointer(table[T_VCMD]),
                         f8_pointer(table[T_CPARAMS]), f8_pointer(table[T_CSTATE]))
            elif mode == PYTHON and k < n_steps:
                ints[I_K], ints[I_PHASE] = k, HAVE_VOLTAGE
                return SAMPLE
            else:  # the step API's instants, and the end of a rollout
                if ints[I_PENDING]:
                    _finish_step(mc, ms, ps, wm, rec, ints)
                ints[I_K], ints[I_PHASE] = k, HAVE_VOLTAGE
                return SAMPLE if mode == STEP_API else DONE
            phase = HAVE_VOLTAGE
        if phase == HAVE_VOLTAGE:
            for i in range(n):
                if not np.isfinite(vcmd[i]):
                    ints[I_K] = k
                    return BAD_VOLTAGE
            phase = IN_PERIOD
            ints[I_END] = k + spc if k + spc < n_steps else n_steps
        end = ints[I_END]
        while True:
            if phase == IN_PERIOD:
                pending = ints[I_PENDING] != 0
                r = ints[I_NREC]
                record = ints[I_RECORD] != 0
                for i in range(n):
                    dof = idx[X_V, i]
                    if has_supply:
                        ms[SUPPLY, i] = supply[k, i]
                    if has_enable:
                        ms[ENABLED, i] = enable[k, i]
                    if has_torque:  # on the link: both hinges of a flexible arm
                        qfrc[dof] = torque[k, i]
                        if idx[X_FV, i] >= 0:
                            qfrc[idx[X_FV, i]] = torque[k, i]
                    if pending:  # finish the last step and start the next: one pass
                        i0 = ms[CURRENT, i]
                        finish_arm(mc, ms, i, wm[i])
                        if record:
                            rec[0, r, i], rec[1, r, i] = ps[P_THP, i], ps[P_WP, i]
                            rec[2, r, i], rec[3, r, i] = ms[VOLTAGE, i], i0
                            rec[4, r, i] = ms[TORQUE, i]
                    ctrl[idx[X_ACT, i]], friction[dof], _ = start_arm(mc, ms, i, vcmd[i], wm[i])
                    armature[dof] = mc[ARMATURE0, i] + mc[H, i] * ms[DAMPING, i]
                if pending:
                    ints[I_NREC] = r + 1
                ints[I_PENDING] = 1
                mj_step(m_addr, d_addr)
                k += 1
                for i in range(n):
                    ps[P_THP, i], ps[P_WP, i] = th[i], w[i]
                    th[i], w[i], wm[i] = _arm_state(qpos, qvel, idx, i)
                    if delayed:
                        record_angle(hist, k, i, th[i])
                if k >= end:
                    phase = AT_INSTANT
                    break
                if k >= ints[I_NEXT_EVENT]:
                    _finish_step(mc, ms, ps, wm, rec, ints)
                    ints[I_K], ints[I_PHASE] = k, AFTER_PERIOD_EVENT
                    return EVENT
            phase = IN_PERIOD
            if not _state_ok(w, wmax, warn) or (has_flex and not _state_ok(wm, wmax, warn)):
                ints[I_K] = k
                return DIVERGED


def compiled_law(controller) -> CompiledLaw | None:
    """The controller's compiled law (``compiled_law()``, see ``armsim.jit``), or None where it
    has none or where its ``compute`` is not the one that law is (a subclass or an instance
    that replaces it): that controller runs as Python."""
    cls = type(controller)
    owner = next((k for k in cls.__mro__ if "compiled_law" in vars(k)), None)
    if owner is None or "compute" in vars(controller) or \
            getattr(cls, "compute", None) is not getattr(owner, "compute", None):
        return None
    return controller.compiled_law()


def controller_words(controller) -> str:
    """A controller in an error message: its class (the classes of the copies it holds), and
    its ``name`` where that says more (``my-pdg (MyPDG)``)."""
    parts = getattr(controller, "parts", None) or [controller]
    classes = "+".join(dict.fromkeys(type(p).__name__ for p in parts))
    name = getattr(controller, "name", "")
    return classes if not isinstance(name, str) or name in ("", "controller", classes) \
        else f"{name} ({classes})"


class Plant:
    """N arms, their motors and encoders, in one MuJoCo model. Build once, reset and run many
    times.

    Args:
        arm, motor, sensor: parameters, each one for all arms or a sequence of one per arm
            (defaults: the datasheet arm of ``armsim.params``). The arm's ``payload_kg`` is
            the payload each episode starts with.
        config: physics step, control period, episode length, initial angle and seed.
        xml_path: MJCF scene with the named joint, bodies, actuator, ghost and camera.
        n_arms: N >= 1 (default: the length of the parameter sequences given, else 1).
        seeds: per-arm seeds of the sensor noise (default ``config.seed`` for every arm).
        islands: solve each arm's friction rows as its own constraint island (MuJoCo's
            islands). By default one Newton solve covers every arm's rows at once
            (``armsim.model.build_model``), about twice as fast for arms that behave alike;
            but there every arm waits for the slowest to converge, so a batch of unlike arms
            (a tuner's population, where a few candidates chatter in stick-slip) runs up to
            3x faster with islands. Each arm then gets the forces of its own solve.
    """

    def __init__(self, arm: ArmParams | Sequence[ArmParams] | None = None,
                 motor: MotorParams | Sequence[MotorParams] | None = None,
                 sensor: SensorParams | Sequence[SensorParams] | None = None,
                 config: SimConfig | None = None, xml_path: Path | str = DEFAULT_XML, *,
                 n_arms: int | None = None, seeds: Sequence[int] | None = None,
                 islands: bool = False) -> None:
        self.config = config or SimConfig()
        n, self.seeds = arm_count(arm, motor, sensor, n_arms, self.config, seeds)
        self.n_arms = n
        self.arms = _per_arm(arm or ArmParams(), n, ArmParams, "ArmParams")
        self.motors = _per_arm(motor or MotorParams(), n, MotorParams, "MotorParams")
        self.xml_path = Path(xml_path)
        self.model = build_model(self.arms, self.motors, self.config.physics_dt_s, xml_path)
        if islands:
            self.model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_ISLAND)
        self.data = mujoco.MjData(self.model)
        self._scratch = mujoco.MjData(self.model)  # mj_setConst resets qpos: never the live data
        m = self.model

        def ids(kind, name) -> np.ndarray:
            return np.array([mujoco.mj_name2id(m, kind, prefix(k) + name) for k in range(n)])

        jnt = ids(mujoco.mjtObj.mjOBJ_JOINT, JOINT)
        qadr, dadr = m.jnt_qposadr[jnt], m.jnt_dofadr[jnt]
        act = ids(mujoco.mjtObj.mjOBJ_ACTUATOR, ACTUATOR)
        flex = ids(mujoco.mjtObj.mjOBJ_JOINT, FLEX)  # -1: a rigid arm
        fq, fv = (np.where(flex >= 0, adr[np.maximum(flex, 0)], -1)
                  for adr in (m.jnt_qposadr, m.jnt_dofadr))
        self._payload_body = ids(mujoco.mjtObj.mjOBJ_BODY, PAYLOAD)
        self._payload_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, PAYLOAD_GEOM)
        self._ghost_mocap = m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, GHOST)]
        # each arm's entries of MuJoCo's arrays, for the compiled loop (X_Q .. X_FV rows)
        self._index = np.ascontiguousarray(np.stack([qadr, dadr, act, fq, fv]), dtype=np.int64)
        self._flex = flex >= 0
        self._flex_q, self._flex_v = fq[self._flex], fv[self._flex]
        self._second_hinge = [a for a in self.arms if a.two_hinges]  # flexible or backlash
        self._flex_joint = flex
        if n == 1:  # plain indices: a float per read
            self._qadr, self._dadr, self._act = int(qadr[0]), int(dadr[0]), int(act[0])
        else:
            self._qadr, self._dadr, self._act = (np.asarray(a, dtype=np.int64)
                                                 for a in (qadr, dadr, act))
        self._episode: Iterator | None = None
        self._record: list | np.ndarray | None = None
        self._set_parameters(sensor or SensorParams())

    # Arm fields the model holds only through the coupled step and the friction row, which
    # the plant rewrites every step, and the payload, which every episode writes at its start
    # (set_payload) (set_parameters may change them).
    RUN_TIME_ARM_FIELDS = frozenset((
        "viscous_damping_nm_s_per_rad", "coulomb_friction_nm", "static_friction_nm",
        "stribeck_speed_rad_s", "stribeck_exponent", "friction_asymmetry", "offset_torque_nm",
        "payload_kg"))

    def set_parameters(self, arm: ArmParams | Sequence[ArmParams] | None = None,
                       motor: MotorParams | Sequence[MotorParams] | None = None,
                       sensor: SensorParams | Sequence[SensorParams] | None = None) -> None:
        """New parameters for the arms without recompiling the MuJoCo model: the result is
        the plant built with them, to the bit (``tests/test_plant.py``), for a search that runs
        many candidates on one structure. ``None`` keeps a part as it is.

        Only what the compiled model does not hold may change: every motor and sensor
        parameter, and the arm's friction terms, offset torque and payload
        (:attr:`RUN_TIME_ARM_FIELDS`), on rigid arms (no flexible joint or backlash). The
        reflected inertia and the payload the model does hold are written into the joints'
        armature and the payload bodies and MuJoCo's derived constants recomputed
        (``mj_setConst``), as at every episode's start; so are the two statistics the compiler
        takes from them (``stat.meaninertia``, the solver's scale, and ``stat.meanmass``).

        Raises:
            ParamError: another number of arms, an arm with a second hinge, or a change of an
                arm's geometry, masses or joint.
        """
        n = self.n_arms
        arms = self.arms if arm is None else _per_arm(arm, n, ArmParams, "ArmParams")
        motors = self.motors if motor is None else _per_arm(motor, n, MotorParams,
                                                             "MotorParams")
        keep = [f for f in ArmParams.__dataclass_fields__ if f not in self.RUN_TIME_ARM_FIELDS]
        for k, (old, new) in enumerate(zip(self.arms, arms, strict=True)):
            if old.two_hinges or new.two_hinges:
                raise ParamError("set_parameters takes rigid arms only (no flexible joint or "
                                 "backlash): build a new Plant")
            changed = [f for f in keep if getattr(old, f) != getattr(new, f)]
            if changed:
                raise ParamError(f"set_parameters cannot change {', '.join(changed)}"
                                 f"{self._arm_label(k)}: the compiled model holds it; build "
                                 f"a new Plant")
        if self._episode is not None:
            self._episode.close()
            self._episode = None
        self.arms, self.motors = arms, motors
        self.model.dof_frictionloss[self._dadr] = self._per_arm_value(
            [a.coulomb_friction_nm for a in arms])
        self._set_parameters(self.encoder.sensors if sensor is None else sensor)
        # as the compiler: the mean of M's diagonal at qpos0 (the physical armature), the
        # mean mass of the bodies but the world
        m, s = self.model, self._scratch
        mujoco.mj_resetData(m, s)
        mujoco.mj_forward(m, s)
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, s, full)
        trace = 0.0
        for i in range(m.nv):
            trace += full[i, i]
        mass = 0.0
        for b in range(1, m.nbody):
            mass += m.body_mass[b]
        m.stat.meaninertia, m.stat.meanmass = trace / m.nv, mass / (m.nbody - 1)

    def _set_parameters(self, sensor) -> None:
        """What follows from ``self.arms``, ``self.motors`` and ``sensor`` beside the model:
        the coupled motor, the encoder, the checks, the speed bound and the payload."""
        n = self.n_arms
        self._payload_kg = self._per_arm_value([a.payload_kg for a in self.arms])
        self.motor = CoupledMotor(self.motors if n > 1 else self.motors[0],
                                  self.arms if n > 1 else self.arms[0],
                                  self.config.physics_dt_s, self.coupled_inertia_kg_m2, n)
        self.encoder = Encoder(sensor, n, self.config.physics_dt_s)
        for k, (a, mp) in enumerate(zip(self.arms, self.motors, strict=True)):
            check_flexible_step(a, mp, self.config.physics_dt_s, self._arm_label(k))
        for k, mp in enumerate(self.motors):  # MuJoCo zeroes a control above mjMAXVAL
            peak = mp.joint_torque_per_amp_nm_per_a * mp.current_limit_a
            if not peak < MAX_TORQUE_NM:
                raise ParamError(f"the motor's peak joint torque (gear_ratio * gear_efficiency "
                                 f"* torque_constant_nm_per_a * current_limit_a = {peak:.3g} "
                                 f"N*m{self._arm_label(k)}) must be below {MAX_TORQUE_NM:g} "
                                 f"N*m, the largest control MuJoCo accepts")
        # A physical bound on the joint speed: ten times the no-load speed.
        self.max_speed_rad_s = self._per_arm_value(
            [10.0 * p.no_load_speed_rad_s for p in self.motors])
        self._restore_armature()
        self.set_payload(self._per_arm_value([a.payload_kg for a in self.arms]))

    def _arm_label(self, k: int) -> str:
        return "" if self.n_arms == 1 else f", arm {k}"

    def record_bytes(self, n_steps: int | None = None) -> int:
        """Memory an episode of ``n_steps`` (default: the config's) needs for its record, the
        trajectory made from it and the metrics computed on it (bytes, an estimate)."""
        n_steps = self.config.n_steps if n_steps is None else n_steps
        return int(n_steps * BYTES_PER_ARM_STEP * self.n_arms)

    def check_memory(self, n_steps: int | None = None) -> None:
        """Refuse (``ResourceError``, a UserError) an episode whose record would take more
        than half the memory available now (``armsim.resources``)."""
        n_steps = self.config.n_steps if n_steps is None else n_steps
        check_memory(self.record_bytes(n_steps),
                     f"a run of {n_steps:,} physics steps x {self.n_arms} arm(s)",
                     "shorten the run (duration_s, --duration) or use fewer arms")

    def _per_arm_value(self, values: Sequence[float]):
        return float(values[0]) if self.n_arms == 1 else np.array(values, dtype=float)

    # -- payload and visuals -----------------------------------------------------------------
    @property
    def initial_payload_kg(self) -> float | np.ndarray:
        """The payload every episode starts with (the arm parameters')."""
        return self._per_arm_value([a.payload_kg for a in self.arms])

    def set_payload(self, payload_kg) -> None:
        """Change the tip mass now, without rebuilding the model (kg, 0 allowed; one value for
        every arm or one per arm)."""
        p = np.broadcast_to(np.asarray(payload_kg, dtype=float), (self.n_arms,))
        if not np.all(np.isfinite(p) & (p >= 0) & (p <= MAX_PAYLOAD_KG)):
            raise ParamError(f"payload must be a finite mass in [0, {MAX_PAYLOAD_KG:g}] kg, "
                             f"got {payload_kg!r}")
        m = self.model
        m.body_mass[self._payload_body] = p
        m.body_inertia[self._payload_body] = np.array(
            [a.payload_inertia_kg_m2(float(pk)) for a, pk in zip(self.arms, p, strict=True)]
        )[:, None]
        m.geom_rgba[self._payload_geom] = PAYLOAD_RGBA if p[0] > 0 else (0.0, 0.0, 0.0, 0.0)
        # Derived constants (body_subtreemass, actuator_acc0, dof_invweight0, ...) follow the
        # new mass. They are computed with the physical armature, whatever the coupled step
        # holds in it now, so that they never depend on when the payload changes.
        dofs = self._dadr
        coupled = m.dof_armature[dofs].copy()
        m.dof_armature[dofs] = self.motor.armature0_kg_m2
        mujoco.mj_setConst(m, self._scratch)
        m.dof_armature[dofs] = coupled
        refresh_backlash_rows(m, self.arms, self._flex_joint)  # the flanks' K, C at this mass
        self._payload_kg = self._per_arm_value(p)
        self.motor.set_inertia(self.coupled_inertia_kg_m2)  # the coupled step's coefficients

    @property
    def payload_kg(self) -> float | np.ndarray:
        """The tip mass now (kg; one per arm for N arms)."""
        return self._payload_kg

    @property
    def total_inertia_kg_m2(self) -> float | np.ndarray:
        """Link + payload + reflected rotor inertia about each joint (kg*m^2)."""
        payloads = np.broadcast_to(self._payload_kg, (self.n_arms,))
        return self._per_arm_value([a.link_inertia_about_joint_kg_m2(float(pk))
                                    + mp.reflected_inertia_kg_m2
                                    for a, mp, pk in zip(self.arms, self.motors, payloads,
                                                         strict=True)])

    @property
    def coupled_inertia_kg_m2(self) -> float | np.ndarray:
        """The inertia the motor's coupled step moves (kg*m^2): the total for a rigid arm, the
        motor side's N^2 J_rotor alone for a flexible one (the link rides on the spring)."""
        total = np.broadcast_to(self.total_inertia_kg_m2, (self.n_arms,))
        return self._per_arm_value([mp.reflected_inertia_kg_m2 if a.two_hinges else float(t)
                                    for a, mp, t in zip(self.arms, self.motors, total,
                                                        strict=True)])

    def _link_state(self) -> tuple:
        """Each arm's link angle (rad) and speed (rad/s) now (floats for one arm)."""
        d = self.data
        th, w = d.qpos[self._qadr], d.qvel[self._dadr]
        if np.any(self._flex):
            th, w = np.array(th, dtype=float, ndmin=1), np.array(w, dtype=float, ndmin=1)
            th[self._flex] += d.qpos[self._flex_q]
            w[self._flex] += d.qvel[self._flex_v]
            if self.n_arms == 1:
                th, w = th[0], w[0]
        return (float(th), float(w)) if self.n_arms == 1 else (th, w)

    def set_ghost(self, angle_rad: float) -> None:
        """Rotate the visual-only ghost link (arm 0's commanded angle)."""
        self.data.mocap_quat[self._ghost_mocap] = (math.cos(angle_rad / 2), 0.0,
                                                   math.sin(angle_rad / 2), 0.0)

    # -- episodes ----------------------------------------------------------------------------
    def reset(self, *, reference: Reference | np.ndarray | Sequence[Reference] | None = None,
              faults: Faults | Sequence[Faults] | None = None,
              payload_events: Sequence[tuple[float, object]] = (),
              seed: int | Sequence[int] | None = None, angle_rad=None,
              duration_s: float | None = None, record: bool = True,
              drive_enabled=None) -> Observation:
        """Start an episode: the arms at rest at ``angle_rad`` (default the config's initial
        angle), the starting payload, motors and controllers' inputs fresh.

        Args:
            reference: what to record in the reference column: a Reference (all arms), one
                per arm, or an array (n_steps,) or (n_steps, N); None records NaN.
            faults: plant faults (``armsim.faults``), one Faults for every arm or one per arm.
            payload_events: ``(time_s, payload_kg)`` pairs, a payload for every arm or one
                per arm; each takes effect at the first physics step at or after its time.
            seed: sensor-noise seed(s) for this episode (default: the plant's ``seeds``).
            angle_rad: initial angle(s), rad.
            duration_s: the episode's horizon (default ``config.duration_s``); stepping past
                it raises.
            record: keep every physics step for :meth:`trajectory`.
            drive_enabled: the drives on (true) or off (false: coast, no current and no
                back-EMF braking; a servo with its torque disabled) at each physics step,
                (n_steps,) or (n_steps, N); None: on throughout.

        Raises:
            ParamError: a payload event or fault outside the episode or out of range.
        """
        self._begin(reference, faults, payload_events, seed, angle_rad, duration_s, record,
                    drive_enabled=drive_enabled)
        self._measured = next(self._episode)
        return self.observe()

    def _begin(self, reference, faults, payload_events, seed, angle_rad, duration_s, record,
               compute=None, law: CompiledLaw | None = None, drive_enabled=None) -> None:
        """:meth:`reset` up to the episode's generator (not started). With ``compute`` (a
        controller's), the generator samples it at every control instant itself and yields
        once, at the end: :meth:`run`'s rollout without a ``send`` per sample; with ``law``
        (its compiled form) too, the whole episode runs compiled."""
        if self._episode is not None:
            self._episode.close()
            self._episode = None
        cfg, n = self.config, self.n_arms
        dt, spc = cfg.physics_dt_s, cfg.steps_per_control
        duration = cfg.duration_s if duration_s is None else duration_s
        if not (isinstance(duration, int | float) and 0 < duration <= 1e5):
            raise ParamError(f"episode duration must be in (0, 1e5] s, got {duration!r}")
        n_steps = max(1, round(duration / dt))
        n_samples = (n_steps + spc - 1) // spc + 1  # the last: the state at the end
        seeds = ([seed] * n if isinstance(seed, int) else list(seed)) if seed is not None \
            else self.seeds
        if len(seeds) != n:
            raise ParamError(f"need one seed per arm: {len(seeds)} seeds, {n} arms")
        fault_list = _per_arm(faults or Faults(), n, Faults, "Faults")
        supply = [mp.supply_voltage_v for mp in self.motors]
        scheds = [f.schedule(n_steps, dt, spc, v, s) if f else None
                  for f, v, s in zip(fault_list, supply, seeds, strict=True)]
        noise = self.encoder.noise(n_samples, seeds)
        fresh = stuck = None
        supply_rows = torque_rows = None
        events = [list(payload_events)] * n
        if any(scheds):
            def column(attr, default):
                return np.column_stack([getattr(s, attr) if s else default for s in scheds])

            noise = noise + column("noise_rad", np.zeros(n_samples))
            fresh = column("fresh", np.ones(n_samples, dtype=bool))
            stuck = column("stuck_rad", np.full(n_samples, np.nan))
            sup = np.column_stack([s.supply_v if s else np.full(n_steps, v)
                                   for s, v in zip(scheds, supply, strict=True)])
            tor = column("torque_nm", np.zeros(n_steps))
            if np.any(sup != np.asarray(supply)):
                supply_rows = np.ascontiguousarray(sup, dtype=float)
            if np.any(tor != 0.0):
                torque_rows = np.ascontiguousarray(tor, dtype=float)
            events = [list(payload_events) + list(s.payload_events if s else ())
                      for s in scheds]
        offset = np.array([a.offset_torque_nm for a in self.arms])
        if np.any(offset != 0.0):  # a constant torque on the joint: part of the torque rows
            base = torque_rows if torque_rows is not None else np.zeros((n_steps, n))
            torque_rows = np.ascontiguousarray(base + offset, dtype=float)
        enable_rows = self._enable_rows(drive_enabled, n_steps)
        self.encoder.start(noise, fresh, stuck)
        schedule = self._payloads = self._payload_schedule(events, n_steps, duration)
        self._ref = ref = self._reference_rows(reference, n_steps)

        self._restore_armature()
        self.set_payload(self.initial_payload_kg)
        d = self.data
        mujoco.mj_resetData(self.model, d)
        angle = cfg.initial_angle_rad if angle_rad is None else angle_rad
        d.qpos[self._qadr] = angle
        mujoco.mj_forward(self.model, d)
        bias = d.qfrc_bias[self._dadr]  # gravity at the initial angle: the first prediction
        if np.any(self._flex):
            bias = self._flex_equilibrium()
        self.motor.reset(external_torque_nm=-float(bias) if n == 1 else -bias)
        self.encoder.start_history(angle)
        self.n_steps = n_steps
        if record:
            self.check_memory(n_steps)
        self._record = np.empty((len(RECORDED), n_steps, n)) if record else None
        self._n_recorded = 0
        self._controller_name = None  # the step API: the caller gives the volts
        self._episode = self._steps(n_steps, ref, supply_rows, torque_rows, schedule, compute,
                                    law, enable_rows)

    def _enable_rows(self, drive_enabled, n_steps: int) -> np.ndarray | None:
        """The drives' on/off state per physics step, (n_steps, N) of 1.0/0.0, or None (on
        throughout)."""
        if drive_enabled is None:
            return None
        on = np.asarray(drive_enabled)
        if on.ndim == 1:
            on = on[:, None]
        if on.shape[0] != n_steps or on.shape[1] not in (1, self.n_arms) or on.ndim != 2:
            raise ParamError(f"drive_enabled must hold one flag per physics step ({n_steps}) "
                             f"for every arm or per arm ({self.n_arms}); got shape "
                             f"{np.shape(drive_enabled)}")
        return np.ascontiguousarray(np.broadcast_to(on != 0, (n_steps, self.n_arms)),
                                    dtype=float)

    def _flex_equilibrium(self) -> np.ndarray:
        """Deflect each flexible joint to its static equilibrium at the link angle set (the
        shoulder's, with the spring relaxed): q_flex = tau_gravity / k, q_shoulder = angle -
        q_flex, so the link starts at rest at that angle. Returns minus the motor side's load
        for the coupled step's first prediction (its qfrc_bias, per arm): the spring's pull
        k q_flex, which equals the link's gravity torque, as the rigid arm's gravity load."""
        m, d, fq, fv = self.model, self.data, self._flex_q, self._flex_v
        shoulder_q = np.atleast_1d(self._qadr)[self._flex]
        shoulder_v = np.atleast_1d(self._dadr)[self._flex]
        deflection = np.array([a.static_deflection_rad(-t) for a, t in  # gravity: link angle only
                               zip(self._second_hinge, d.qfrc_bias[fv], strict=True)])
        d.qpos[fq] = deflection
        d.qpos[shoulder_q] -= deflection
        mujoco.mj_forward(m, d)
        bias = np.array(d.qfrc_bias[self._dadr], dtype=float, ndmin=1)
        # the motor side's row: shoulder minus flex (armsim.model), the spring in qfrc_passive
        bias[self._flex] = (d.qfrc_bias[shoulder_v] - d.qfrc_bias[fv]
                            + d.qfrc_passive[fv] - d.qfrc_passive[shoulder_v])
        # a backlash flank carries the link's gravity torque, as the spring does
        lash = np.array([a.has_backlash for a in self._second_hinge], dtype=bool)
        bias[np.flatnonzero(self._flex)[lash]] = d.qfrc_bias[shoulder_v][lash]
        return bias if self.n_arms > 1 else bias[0]

    def _payload_schedule(self, events: list[list], n_steps: int, duration_s: float
                          ) -> list[tuple[int, object]]:
        """``(physics step, payload of every arm from then on)`` for each step with a change."""
        n = self.n_arms
        for arm_events in events:
            for t_s, kg in arm_events:
                if not (isinstance(t_s, int | float) and 0 <= t_s < duration_s):
                    raise ParamError(f"payload event time must be in [0, {duration_s:g}) s, "
                                     f"got {t_s!r}")
                kgs = np.broadcast_to(np.asarray(kg, dtype=float), (n,))
                if not np.all(np.isfinite(kgs) & (kgs >= 0) & (kgs <= MAX_PAYLOAD_KG)):
                    raise ParamError(f"payload event mass must be in [0, {MAX_PAYLOAD_KG:g}] "
                                     f"kg, got {kg!r}")
        dt = self.config.physics_dt_s
        # per arm: (step, kg), sorted; an event for all arms counts for each
        per_arm = [sorted((round(t / dt), float(np.broadcast_to(np.asarray(kg, float),
                                                                (n,))[k]))
                          for t, kg in arm_events) for k, arm_events in enumerate(events)]
        steps = sorted({s for arm in per_arm for s, _ in arm})
        payload = np.broadcast_to(np.asarray(self.initial_payload_kg, float), (n,)).copy()
        out = []
        for s in steps:
            for k, arm in enumerate(per_arm):
                for step, kg in arm:
                    if step == s:
                        payload[k] = kg
            out.append((s, self._per_arm_value(payload)))
        return out

    def _reference_rows(self, reference, n_steps: int):
        n = self.n_arms
        times = np.arange(n_steps) * self.config.physics_dt_s
        if reference is None:
            ref = np.full((n_steps, n), np.nan)
        elif isinstance(reference, np.ndarray):
            ref = np.asarray(reference, dtype=float).reshape(n_steps, -1)
            ref = np.broadcast_to(ref, (n_steps, n))
        else:
            refs = [reference] if hasattr(reference, "sample") else list(reference)
            if len(refs) not in (1, n):
                raise ParamError(f"need one reference per arm: {len(refs)} for {n} arms")
            cols = [np.asarray(r.sample(times), dtype=float) for r in refs]
            ref = np.broadcast_to(np.column_stack(cols), (n_steps, n))
        if ref.shape != (n_steps, n) or (reference is not None and not np.all(np.isfinite(ref))):
            raise ValueError(f"references must be finite, one angle per step and arm "
                             f"({n_steps}, {n})")
        return np.ascontiguousarray(ref, dtype=float)

    def _steps(self, n_steps: int, ref, supply_rows, torque_rows, schedule, compute=None,
               law: CompiledLaw | None = None, enable_rows=None) -> Iterator:
        """The episode as a generator: yields the encoder reading at each control instant and
        receives the voltage to hold until the next (see the module docstring); with
        ``compute``, gets the voltage from it and yields the last reading only. The stepping
        is :func:`rollout` (compiled); this drives it: payload events, the controller when it
        is Python, the errors."""
        m, d, cfg, n = self.model, self.data, self.config, self.n_arms
        dt, spc = cfg.physics_dt_s, cfg.steps_per_control
        motor, enc = self.motor, self.encoder
        schedule = list(schedule)  # popped as the events are applied
        ps = np.zeros((N_PS, n))
        ps[P_TH], ps[P_W] = self._link_state()
        ps[P_WM] = d.qvel[self._dadr]
        vcmd, y = np.zeros(n), np.zeros(n)
        wmax = np.ascontiguousarray(np.broadcast_to(self.max_speed_rad_s, (n,)), dtype=float)
        empty = np.zeros((0, n))
        supply = empty if supply_rows is None else supply_rows
        torque = empty if torque_rows is None else torque_rows
        enable = empty if enable_rows is None else enable_rows
        rec = np.zeros((5, 0, n)) if self._record is None else self._record
        cparams = cstate = np.zeros(1)
        if law is not None:
            cparams, cstate = law.params, law.state
        # MuJoCo's arrays, whole (each arm's entries at self._index)
        views = [d.qpos, d.qvel, d.ctrl, m.dof_frictionloss, m.dof_armature, d.qfrc_applied]
        table = np.zeros(N_TABLE, dtype=np.intp)
        for i, arr in zip((T_QPOS, T_QVEL, T_CTRL, T_FRICTION, T_ARMATURE, T_QFRC), views,
                          strict=True):
            table[i] = address(arr)
        table[T_WARN] = d.warning.lastinfo.ctypes.data  # (lastinfo, number) int32 pairs
        for i, arr in ((T_MC, motor.consts), (T_MS, motor.state), (T_PS, ps), (T_REF, ref),
                       (T_NOISE, enc.noise_rad), (T_FRESH, enc.fresh), (T_STUCK, enc.stuck),
                       (T_GOOD, enc.good), (T_SUPPLY, supply), (T_TORQUE, torque),
                       (T_REC, rec), (T_VCMD, vcmd), (T_Y, y), (T_WMAX, wmax),
                       (T_CPARAMS, cparams), (T_CSTATE, cstate), (T_IDX, self._index),
                       (T_HIST, enc.history), (T_DELAY, enc.delay_steps), (T_ENABLE, enable)):
            table[i] = address(arr)
        ints = np.zeros(N_INTS, dtype=np.int64)
        ints[I_NQ], ints[I_NV], ints[I_NU] = m.nq, m.nv, m.nu
        ints[I_FLEX] = bool(np.any(self._flex))
        ints[I_HLEN] = enc.history.shape[0] if enc.delayed else 1
        chunk = max(1, CHECK_ARM_STEPS // n)

        def next_stop(k: int) -> int:  # the next payload event, or a return to Python
            return min(schedule[0][0] if schedule else n_steps + 1, k + chunk)

        ints[I_NEXT_EVENT] = next_stop(0)
        ints[I_NSTEPS], ints[I_NSAMPLES], ints[I_SPC] = n_steps, enc.noise_rad.shape[0], spc
        ints[I_MODE] = STEP_API if compute is None else (PYTHON if law is None else COMPILED)
        ints[I_N], ints[I_MODEL], ints[I_DATA] = n, m._address, d._address
        ints[I_SUPPLY], ints[I_TORQUE] = supply_rows is not None, torque_rows is not None
        ints[I_ENABLE] = enable_rows is not None
        ints[I_RECORD] = self._record is not None
        ints[I_PHASE] = AT_INSTANT
        floats = np.array([dt, enc.resolution_rad])
        if law is not None:
            ints[I_LAW] = law.fn.address
        # alive while stepping (the table holds their addresses)
        keep = (views, supply, torque, enable, rec, cparams, cstate, law)  # noqa: F841
        while True:
            status = rollout(table, ints, floats)
            k = int(ints[I_K])
            if status == EVENT:
                if schedule and k >= schedule[0][0]:
                    self._apply_event(schedule)
                elif signal_received() is not None:  # a stop, seen here in a shard's thread
                    raise KeyboardInterrupt
                ints[I_NEXT_EVENT] = next_stop(k)
                continue
            recorded = k - int(ints[I_PENDING])
            if status == DIVERGED:
                self._diverged(k, ps[P_TH].copy(), ps[P_W].copy(), recorded)
            reading = float(y[0]) if n == 1 else y.copy()
            if status == BAD_VOLTAGE:
                self._bad_voltage(k, vcmd.copy(), ref[k], reading, recorded)
            if status == DONE:
                self._n_recorded = k
                yield reading
                return
            if compute is not None:
                v_cmd = compute(k * dt, float(ref[k, 0]) if n == 1 else ref[k], reading)
            else:
                self._n_recorded = k
                v_cmd = yield reading
                if k >= n_steps:
                    raise RuntimeError(f"the episode's horizon of {n_steps * dt:g} s is over; "
                                       f"reset() the plant (or reset with a longer "
                                       f"duration_s)")
            vcmd[:] = v_cmd

    def _restore_armature(self) -> None:
        """The joints' physical armature (N^2 J_rotor), as between episodes."""
        self.model.dof_armature[self._dadr] = self.motor.armature0_kg_m2

    def _apply_event(self, schedule: list) -> None:
        _, payload = schedule.pop(0)
        self.set_payload(payload)

    def _arms(self, bad) -> str:
        if self.n_arms == 1:
            return ""
        idx = np.nonzero(np.broadcast_to(bad, (self.n_arms,)))[0]
        return f" in arm(s) {', '.join(map(str, idx[:10]))}"

    def _diverged(self, k: int, th, w, recorded: int):
        self._n_recorded = recorded  # the rows recorded: the trajectory up to the failure
        dt = self.config.physics_dt_s
        bad_ctrl = int(mujoco.mjtWarning.mjWARN_BADCTRL)
        if self.data.warning.number[bad_ctrl]:
            act = int(self.data.warning.lastinfo[bad_ctrl])
            name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, act) or act
            raise DivergenceError(
                f"simulation diverged by t = {k * dt:.4f} s: MuJoCo found a NaN, infinite or "
                f"huge (> {MAX_TORQUE_NM:g}) control of actuator {name!r} and zeroed it")
        if self.data.time < k * dt - 0.5 * dt:  # mj_step found NaN/inf/huge values and reset
            raise DivergenceError(
                f"simulation diverged at t = {(k - 1) * dt:.4f} s: MuJoCo found NaN, inf or "
                f"huge values in the state and reset it")
        bad = ~((np.abs(w) < self.max_speed_rad_s) & np.isfinite(th))
        first = int(np.argmax(np.broadcast_to(bad, (self.n_arms,))))
        th0, w0 = (np.broadcast_to(x, (self.n_arms,))[first] for x in (th, w))
        wmax = np.broadcast_to(self.max_speed_rad_s, (self.n_arms,))[first]
        raise DivergenceError(
            f"simulation diverged at t = {k * dt:.4f} s{self._arms(bad)}: angle {th0:.4g} rad, "
            f"speed {w0:.4g} rad/s (bound {wmax:.4g} rad/s)")

    def _bad_voltage(self, k: int, v, r, y, recorded: int):
        self._n_recorded = recorded
        bad = ~np.isfinite(np.asarray(v, dtype=float))
        first = int(np.argmax(np.broadcast_to(bad, (self.n_arms,))))
        v0 = np.broadcast_to(v, (self.n_arms,))[first]
        r0 = np.broadcast_to(r, (self.n_arms,))[first]
        y0 = np.broadcast_to(y, (self.n_arms,))[first]
        who = "step() was given" if self._controller_name is None else \
            f"controller {self._controller_name} returned"
        raise DivergenceError(
            f"{who} a non-finite voltage ({float(v0)!r} V) at t = "
            f"{k * self.config.physics_dt_s:.4f} s{self._arms(bad)} (reference "
            f"{float(r0):.4g} rad, measured {float(y0):.4g} rad)")

    # -- the step API ------------------------------------------------------------------------
    def observe(self) -> Observation:
        """The plant now (at the last control instant)."""
        angle, speed = self._link_state()
        return Observation(time_s=self._n_recorded * self.config.physics_dt_s,
                           measured_rad=self._measured, angle_rad=angle, velocity_rad_s=speed,
                           current_a=self.motor.current_a, payload_kg=self.payload_kg)

    def step(self, volts) -> Observation:
        """Hold ``volts`` (V; a float, or one per arm) for one control period.

        Raises:
            DivergenceError: non-finite volts, a NaN/inf state or a speed beyond the bound.
            RuntimeError: no episode (call :meth:`reset`), or its horizon is over.
        """
        if self._episode is None:
            raise RuntimeError("no episode: call reset() first")
        try:
            self._measured = self._episode.send(volts)
        except BaseException:
            self._episode = None
            raise
        return self.observe()

    @property
    def time_s(self) -> float:
        """Simulated time of the episode (s)."""
        return self._n_recorded * self.config.physics_dt_s

    def trajectory(self) -> Trajectory:
        """The physics steps recorded so far in this episode (the reference and payload
        columns from the episode's reference and payload schedule)."""
        if self._record is None:
            raise RuntimeError("nothing recorded: reset(record=True) first")
        k, n = self._n_recorded, self.n_arms
        cols = {c: self._record[i, :k] for i, c in enumerate(RECORDED)}
        ref = np.asarray(self._ref, dtype=float).reshape(len(self._ref), -1)[:k]
        payload = np.empty((k, n))
        payload[:] = self.initial_payload_kg
        for step, kgs in self._payloads:
            payload[step:] = kgs
        cols = {"reference_rad": ref, **cols, "payload_kg": payload}
        return Trajectory(np.arange(k) * self.config.physics_dt_s,
                          {c: cols[c] for c in ARM_COLUMNS})

    # -- the rollout -------------------------------------------------------------------------
    def run(self, controller: ControllerProtocol, reference: Reference | np.ndarray |
            Sequence[Reference], payload_events: Sequence[tuple[float, object]] = (),
            faults: Faults | Sequence[Faults] | None = None,
            seed: int | Sequence[int] | None = None, drive_enabled=None,
            angle_rad=None) -> Trajectory:
        """One closed-loop episode of ``config.duration_s``: :meth:`reset`, then the
        controller sampled every ``config.control_dt_s`` with its voltage held in between.

        Args:
            controller: volts from (t, reference, measured angle) (arrays for N arms).
            reference: a Reference for every arm, one per arm, or an array (n_steps[, N]).
            payload_events, faults, seed, drive_enabled, angle_rad: as for :meth:`reset`.

        Raises:
            DivergenceError: NaN/inf state, a speed beyond ``max_speed_rad_s``, or a
                non-finite voltage from the controller, naming the time (and the arm).
            ParamError: a payload event or fault outside the run, or out of range.
        """
        controller.reset()
        law = compiled_law(controller)
        self._begin(reference, faults, payload_events, seed, angle_rad, None, True,
                    controller.compute, law, drive_enabled)
        self._controller_name = controller_words(controller)
        try:
            self._measured = next(self._episode)  # the whole episode
            note_arm_steps(self._n_recorded * self.n_arms, self.config.physics_dt_s)
            return self.trajectory()
        finally:
            self._episode.close()
            self._episode = None
            self.data.qfrc_applied[self._dadr] = 0.0
            self.data.qfrc_applied[self._flex_v] = 0.0
            self._restore_armature()
            self.set_payload(self.initial_payload_kg)
