"""The EMPS benchmark (Janot, Gautier, Brunot 2019, nonlinearbenchmark.org): a prismatic axis
driven by a Maxon DC motor through a ball screw, under a current-commanded drive, recorded in
closed loop at 1 kHz; its records replayed on the plant through the rig's own law and its
rigid-body model fitted by CMA-ES (the pattern of :mod:`armsim.training.servo`).

**The records** (:func:`read_emps_mat`): ``DATA_EMPS.mat`` (estimation) and
``DATA_EMPS_PULSES.mat`` (validation), MATLAB files with ``t`` (s), ``qm`` (m, the motor
encoder's position), ``qg`` (m, the reference), ``vir`` (V, the drive's command, the
controller's output), ``gtau`` (N/V, 35.15065), ``kp``, ``kv`` and, in the validation file,
``pulses_N``. The drive's force is gtau x vir.

**The pulses.** ``pulses_N`` (0 or 5) is named in newtons, but the benchmark's own simulation
(``Simulink_EMPS_Rigide_Pulse.slx``: ``Sum3`` adds it to the saturated command before the
gain gtau) adds it to the command in volts, and the recorded ``vir`` holds it: ``vir`` minus
the law recomputed from ``qm`` and ``qg`` is 5.06 V where a pulse is on and 0.01 V where it is
off (correlation 0.999). So a pulse is a force gtau x pulses_N (176 N), applied here as an
external force (``armsim.faults.TorqueImpulse``), and the force compared is gtau x (command +
pulse), as recorded.

**The rig's law** (``controllers.cascade.CascadePP``): from the Simulink model,
vir_k = sat(kv (kp (qg_k - qm_k) - (qm_k - qm_{k-2}) / (2 dt)), +-10 V). The model puts a
``Unit Delay`` between the law and the drive; the records say otherwise: the law recomputed
from the recorded qm and qg matches the recorded ``vir`` to 0.0037 V RMS (of 1.54 V) without
the delay and 0.054 V with it, and the reference model replayed without the delay errs less
(RMS force 2.46 vs 3.07 N on the estimation record, 3.24 vs 4.84 N on the validation record).
So the replay applies each command over the sample it was computed at (``delay_samples`` 0,
:data:`DELAY_SAMPLES`); the model's delay stays an option (``delay_samples=1``).

**The reference model** (:data:`REFERENCE`): gtau vir = M q'' + Fv q' + Fc sign(q') + offset,
M 95.1089 kg, Fv 203.5034 N s/m, Fc 20.3935 N, offset -3.1648 N (``Simulation_EMPS.m``, from
IDIM-LS, :func:`idim_ls`).

**On the plant: the analogy 1 m <-> 1 rad, 1 N <-> 1 N*m** (:meth:`EmpsModel.servo`). The
axis is horizontal and gravity-free; the plant is a MuJoCo hinge with gravity. The mass M is
the motor's reflected inertia (``gear_ratio`` 1, ``rotor_inertia_kg_m2`` = M), the drive is
current-commanded (``MotorParams(drive="current")``: the command, vir in V, is the "current",
torque = Kt x command with Kt = gtau, so 1 V of vir is gtau newtons; no back-EMF reaches the
mechanics), Fv is the viscous damping, Fc the Coulomb friction (MuJoCo's ``frictionloss``:
dry friction that sticks, where the reference's sign(q') chatters), and the offset the
constant joint torque with the opposite sign (``offset_torque_nm`` = -offset: the reference
writes it on the force side). The link is made negligible: 0.1 g on 0.25 m, no payload (the
smallest a MuJoCo body's inertia allows at that length; gravity's moment is at most
m g l/2 sin(0.25) = 3e-5 N*m, 1.5e-6 of Fc; the link's inertia 2e-6 kg*m^2, 2e-8 of M).

**The fit** (:func:`fit_emps`): M, Fv, Fc and the offset (:data:`PARAMETERS`) by CMA-ES
(``armsim.training.ann.cma_search``) on the closed-loop replay of a record, each
generation's population the arms of one plant; the loss (:func:`losses`) is the RMS error
between the replay's drive force and the recorded gtau x vir through IDIM-LS's decimation
filter (0-40 Hz; the closed-loop output error of DIDIM, Gautier, Janot, Vandanjon 2013), or
unfiltered, or the RMS position error. In closed loop the position follows the reference to
micrometres whatever the parameters, while the force the loop needs carries them.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from armsim.errors import DivergenceError, UserError, cut
from armsim.faults import Faults, TorqueImpulse
from armsim.io import input_file
from armsim.params import ArmParams, MotorParams, SensorParams, SimConfig
from armsim.training.servo import SearchConfig, Servo, _plant, rms
from controllers.cascade import CascadePP

MAX_MAT_BYTES = 50_000_000
REQUIRED = ("t", "qm", "qg", "vir", "gtau", "kp", "kv")
VIRADM_V = 10.0  # the command's saturation, Simulation_EMPS.m (viradm) and sat_vir
DELAY_SAMPLES = 0  # the law's output applied at once (module docstring; the Simulink model: 1)
# The plant's stand-in link (see the module docstring): negligible beside M
LINK_MASS_KG, LINK_LENGTH_M = 1e-4, 0.25
PHYSICS_DT_S = 1e-4  # the replay's physics step: a tenth of the record's sample time
# The first sample scored (1-based, n_border of Script_IDIM_LS.m and Simulation_EMPS.m, which
# score from it): the records start in motion (7 mm/s, 2.5 V) where the replay starts at
# rest, and the first 49 samples' force error is that start (a quarter of the whole record's
# squared force error with the reference model), not the model
BORDER = 50


class EmpsDataError(UserError):
    """An EMPS file that cannot be read (one line naming the file and what is wrong)."""


@dataclass(frozen=True)
class EmpsRecord:
    """One EMPS record at its sample times ``time_s`` (s, from 0, uniform).

    Attributes:
        position_m: qm, the motor encoder's position (m).
        reference_m: qg, the reference position (m).
        command_v: vir, the drive's command (V; with the pulse, where there is one).
        pulse_v: pulses_N, the pulse added to the command (V: see the module docstring);
            zeros for the estimation record.
        gtau_n_per_v: the drive's gain, force = gtau x command (N/V).
        kp_per_s, kv_v_s_per_m: the rig's gains (1/s; V/(m/s)).
    """

    time_s: np.ndarray
    position_m: np.ndarray
    reference_m: np.ndarray
    command_v: np.ndarray
    pulse_v: np.ndarray
    gtau_n_per_v: float
    kp_per_s: float
    kv_v_s_per_m: float
    source: str = ""
    label: str = ""

    @property
    def dt_s(self) -> float:
        return float(self.time_s[1] - self.time_s[0])

    @property
    def force_n(self) -> np.ndarray:
        """The drive's recorded force gtau x vir (N)."""
        return self.gtau_n_per_v * self.command_v


def read_emps_mat(path: Path | str) -> EmpsRecord:
    """An EMPS ``.mat`` file (see the module docstring), its times set to k x dt.

    Raises:
        EmpsDataError: not a MATLAB file, a variable missing, not numbers, lengths that
            differ, fewer than 100 samples, times not uniform.
    """
    from scipy.io import loadmat

    path = input_file(path, "EMPS .mat file", EmpsDataError, MAX_MAT_BYTES)
    shown = cut(path)
    try:
        mat = loadmat(path)
    except Exception as exc:  # noqa: BLE001 - scipy raises several types for a bad file
        raise EmpsDataError(f"{shown}: not a readable MATLAB .mat file "
                            f"({type(exc).__name__})") from None
    missing = [k for k in REQUIRED if k not in mat]
    if missing:
        raise EmpsDataError(f"{shown}: missing variable(s) {', '.join(missing)}; an EMPS "
                            f"record has {', '.join(REQUIRED)} (and pulses_N)")
    try:
        cols = {k: np.asarray(mat[k], dtype=float).ravel()
                for k in (*REQUIRED, "pulses_N") if k in mat}
    except (TypeError, ValueError):
        raise EmpsDataError(f"{shown}: a variable is not numeric") from None
    n = len(cols["t"])
    series = ("t", "qm", "qg", "vir") + (("pulses_N",) if "pulses_N" in cols else ())
    if n < 100 or any(len(cols[k]) != n for k in series) or \
            any(len(cols[k]) != 1 for k in ("gtau", "kp", "kv")):
        raise EmpsDataError(f"{shown}: t, qm, qg, vir (and pulses_N) need one value per "
                            f"sample (at least 100), gtau, kp and kv one value each")
    if not all(np.all(np.isfinite(v)) for v in cols.values()):
        raise EmpsDataError(f"{shown}: a value is NaN or infinite")
    gtau, kp, kv = (float(cols[k][0]) for k in ("gtau", "kp", "kv"))
    if min(gtau, kp, kv) <= 0:
        raise EmpsDataError(f"{shown}: gtau, kp and kv must be > 0")
    t = cols["t"] - cols["t"][0]
    dt = t[-1] / (n - 1)
    if np.max(np.abs(np.diff(t) - dt)) > 0.01 * dt:
        raise EmpsDataError(f"{shown}: the times must be uniform (to 1 %)")
    pulse = cols.get("pulses_N", np.zeros(n))
    return EmpsRecord(np.arange(n) * dt, cols["qm"], cols["qg"], cols["vir"], pulse, gtau, kp,
                      kv, str(path), path.stem)


# -- the model and its twin on the plant -----------------------------------------------------------
@dataclass(frozen=True)
class EmpsModel:
    """The reference model's parameters: gtau vir = M q'' + Fv q' + Fc sign(q') + offset."""

    mass_kg: float
    viscous_n_s_per_m: float
    coulomb_n: float
    offset_n: float

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, int | float) and math.isfinite(v)):
                raise UserError(f"EMPS model: {f.name} must be a finite number, got {v!r}")
        if self.mass_kg <= 0 or self.viscous_n_s_per_m < 0 or self.coulomb_n < 0:
            raise UserError("EMPS model: mass_kg must be > 0, viscous_n_s_per_m and "
                            "coulomb_n >= 0")

    def as_dict(self) -> dict[str, float]:
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}

    def servo(self, gtau_n_per_v: float, physics_dt_s: float = PHYSICS_DT_S,
              control_dt_s: float = 1e-3) -> Servo:
        """The model on the plant, by the analogy 1 m <-> 1 rad, 1 N <-> 1 N*m (the module
        docstring): M as the reflected inertia, Kt = gtau on a current drive whose command
        range is +-viradm, Fv, Fc and -offset on the joint, a negligible link, an exact
        encoder."""
        motor = MotorParams(drive="current", gear_ratio=1.0, gear_efficiency=1.0,
                            torque_constant_nm_per_a=gtau_n_per_v,
                            back_emf_constant_v_s_per_rad=gtau_n_per_v,
                            rotor_inertia_kg_m2=self.mass_kg, supply_voltage_v=VIRADM_V,
                            current_limit_a=VIRADM_V)
        arm = ArmParams(link_length_m=LINK_LENGTH_M, link_mass_kg=LINK_MASS_KG, payload_kg=0.0,
                        viscous_damping_nm_s_per_rad=self.viscous_n_s_per_m,
                        coulomb_friction_nm=self.coulomb_n, offset_torque_nm=-self.offset_n)
        return Servo(motor, arm, SensorParams(counts_per_rev=0), control_dt_s, physics_dt_s)

    @classmethod
    def of_servo(cls, servo: Servo) -> EmpsModel:
        """The model a twin on the plant stands for (the inverse of :meth:`servo`)."""
        return cls(servo.motor.reflected_inertia_kg_m2, servo.arm.viscous_damping_nm_s_per_rad,
                   servo.arm.coulomb_friction_nm, -servo.arm.offset_torque_nm)


# Simulation_EMPS.m (from IDIM-LS on DATA_EMPS.mat)
REFERENCE = EmpsModel(mass_kg=95.1089, viscous_n_s_per_m=203.5034, coulomb_n=20.3935,
                      offset_n=-3.1648)


def rig_law(record: EmpsRecord, n_arms: int = 1,
            delay_samples: int = DELAY_SAMPLES) -> CascadePP:
    """The rig's cascaded P-P law with the record's gains (module docstring)."""
    return CascadePP(record.dt_s, VIRADM_V, kp=record.kp_per_s, kv=record.kv_v_s_per_m,
                     delay_samples=delay_samples, n_arms=n_arms)


def pulse_faults(record: EmpsRecord) -> Faults:
    """The record's pulses as external forces gtau x pulse (N), one window per pulse, each
    over the samples it is on."""
    p, dt = record.pulse_v, record.dt_s
    edges = np.flatnonzero(np.diff(np.r_[0.0, p, 0.0]))
    events = [TorqueImpulse(a * dt, (b - a) * dt, record.gtau_n_per_v * float(p[a]))
              for a, b in zip(edges[:-1], edges[1:], strict=True) if p[a] != 0.0]
    return Faults(tuple(events))


@dataclass(frozen=True)
class Replay:
    """A record replayed on N twins, at the record's samples: position (m) and the drive's
    force gtau x (command + pulse) (N), each (n_samples, N)."""

    position_m: np.ndarray
    force_n: np.ndarray


def replay(record: EmpsRecord, models: Sequence[EmpsModel], *,
           physics_dt_s: float = PHYSICS_DT_S, delay_samples: int = DELAY_SAMPLES) -> Replay:
    """The record's reference through the rig's law on one plant with an arm per model, from
    rest at the record's first position, the pulses as external forces (module docstring).

    Raises:
        DivergenceError: a run that blows up.
    """
    h, dt = physics_dt_s, record.dt_s
    spc = round(dt / h)
    n, n_arms = len(record.time_s), len(models)
    servos = [m.servo(record.gtau_n_per_v, h, dt) for m in models]
    cfg = SimConfig(physics_dt_s=h, control_dt_s=spc * h, duration_s=n * spc * h)
    # one plant per config and number of arms, reparameterised (servo's: bit-identical)
    plant = _plant(cfg, [s.arm for s in servos], [s.motor for s in servos],
                   [s.sensor for s in servos])
    law = rig_law(record, n_arms, delay_samples)
    faults = pulse_faults(record)
    traj = plant.run(law, np.repeat(record.reference_m, spc), faults=faults or None,
                     angle_rad=float(record.position_m[0]) if n_arms == 1
                     else np.full(n_arms, float(record.position_m[0])))
    # the state at each sample instant, and the drive's force over the sample that starts
    # there (``torque_nm``: Kt x the held command; ``current_a`` is the state at the instant,
    # the previous sample's command)
    position = traj.columns["angle_rad"][::spc]
    force = traj.columns["torque_nm"][::spc] + record.gtau_n_per_v * record.pulse_v[:, None]
    return Replay(position, force)


@dataclass(frozen=True)
class Score:
    """A twin's closed-loop simulation error on a record: RMS position (m) and force (N)
    errors, and both relative (%, 100 |e| / |measured|, as ``Simulation_EMPS.m``)."""

    position_rms_m: float
    force_rms_n: float
    position_rel_pct: float
    force_rel_pct: float


def score(record: EmpsRecord, models: Sequence[EmpsModel], **kw) -> list[Score]:
    """Each model's :class:`Score` on ``record`` (inf where a run diverges)."""
    try:
        return scores_of(record, replay(record, models, **kw))
    except DivergenceError:
        return [Score(math.inf, math.inf, math.inf, math.inf)] * len(models)


def scores_of(record: EmpsRecord, r: Replay) -> list[Score]:
    """The :class:`Score` of each column of a replay (or of :func:`simulate_exact`), from
    sample :data:`BORDER` on."""
    keep = slice(BORDER - 1, None)
    ep = (r.position_m - record.position_m[:, None])[keep]
    ef = (r.force_n - record.force_n[:, None])[keep]
    q, f = np.linalg.norm(record.position_m[keep]), np.linalg.norm(record.force_n[keep])
    return [Score(float(rms(ep[:, j])), float(rms(ef[:, j])),
                  float(100 * np.linalg.norm(ep[:, j]) / q),
                  float(100 * np.linalg.norm(ef[:, j]) / f)) for j in range(ep.shape[1])]


# -- the fit ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Parameter:
    """A fitted parameter of :class:`EmpsModel`: unit, bounds, coordinate (log or linear)."""

    name: str
    unit: str
    low: float
    high: float
    log: bool = True


PARAMETERS = {p.name: p for p in (
    Parameter("mass_kg", "kg", 10.0, 1000.0),
    Parameter("viscous_n_s_per_m", "N*s/m", 10.0, 1000.0),
    Parameter("coulomb_n", "N", 0.0, 100.0, log=False),
    Parameter("offset_n", "N", -50.0, 50.0, log=False),
)}
LOSSES = ("force", "force-raw", "position")
DECIMATION = 10  # IDIM-LS's: round(0.8 f_nyq / 40 Hz) at 1 kHz


def losses(record: EmpsRecord, models: Sequence[EmpsModel], loss: str = "force",
           **kw) -> np.ndarray:
    """Each model's loss on ``record`` (inf where a run diverges), from sample
    :data:`BORDER` on: ``force``, the RMS force error (N) through IDIM-LS's decimation filter
    (:func:`matlab_decimate`, 0-40 Hz: the closed-loop output error of DIDIM, Gautier, Janot,
    Vandanjon 2013); ``force-raw``, the same at 1 kHz; ``position``, the RMS position error
    (um)."""
    try:
        r = replay(record, models, **kw)
    except DivergenceError:
        return np.full(len(models), math.inf)
    keep = slice(BORDER - 1, None)
    if loss == "position":
        return rms((r.position_m - record.position_m[:, None])[keep]) * 1e6
    err = (r.force_n - record.force_n[:, None])[keep]
    if loss == "force":
        err = matlab_decimate(err, DECIMATION)
    return rms(err)


@dataclass
class EmpsFit:
    """What :func:`fit_emps` found: the model, the loss at the end (N or m), the parameters
    at a bound, the twins replayed and the wall time (s)."""

    model: EmpsModel
    free: tuple[str, ...]
    loss: str
    final_loss: float
    at_bound: list[str]
    evaluations: int
    wall_s: float
    history: list[dict]


FIT_SEARCH = SearchConfig(step=0.2, popsize=16, generations=40)


def fit_emps(record: EmpsRecord, start: EmpsModel = REFERENCE,
             free: Sequence[str] = tuple(PARAMETERS), search: SearchConfig = FIT_SEARCH,
             loss: str = "force",
             physics_dt_s: float = PHYSICS_DT_S, delay_samples: int = DELAY_SAMPLES,
             log: Callable[[str], None] | None = print) -> EmpsFit:
    """Fit ``free`` to ``record`` in closed loop (module docstring) from ``start`` (which also
    holds the fixed parameters): CMA-ES on the RMS ``loss`` error, each generation's
    population the arms of one plant.

    Raises:
        UserError: an unknown parameter or loss.
    """
    from armsim.training.ann import cma_search

    t0 = time.perf_counter()
    unknown = [f for f in free if f not in PARAMETERS]
    if unknown or not free:
        raise UserError(f"cannot fit {', '.join(unknown) or 'nothing'}; EMPS parameters: "
                        f"{', '.join(PARAMETERS)}")
    if loss not in LOSSES:
        raise UserError(f"loss must be one of {', '.join(LOSSES)}, got {loss!r}")
    free = tuple(free)
    bounds = {f: (PARAMETERS[f].low, PARAMETERS[f].high, PARAMETERS[f].log) for f in free}
    runs = [0]

    def models_of(values: np.ndarray) -> list[EmpsModel]:
        return [replace(start, **dict(zip(free, map(float, v), strict=True))) for v in values]

    def objective(values: np.ndarray) -> np.ndarray:
        models = models_of(values)
        runs[0] += len(models)
        return losses(record, models, loss, physics_dt_s=physics_dt_s,
                      delay_samples=delay_samples)

    begin = {f: float(np.clip(getattr(start, f), bounds[f][0], bounds[f][1])) for f in free}
    fitted, history = cma_search(objective, free, bounds, begin, search,
                                 log=(lambda m: log(m.replace("tuning:", "fit:"))) if log
                                 else (lambda _: None))
    model = replace(start, **fitted)
    final = float(losses(record, [model], loss, physics_dt_s=physics_dt_s,
                         delay_samples=delay_samples)[0])
    at_bound = [f for f in free
                if min(abs(fitted[f] - bounds[f][0]), abs(bounds[f][1] - fitted[f]))
                < 1e-3 * (bounds[f][1] - bounds[f][0])]
    return EmpsFit(model, free, loss, final, at_bound, runs[0], time.perf_counter() - t0,
                   history)


# -- IDIM-LS: the benchmark's inverse-model least squares (Script_IDIM_LS.m) -----------------------
@dataclass(frozen=True)
class IdimResult:
    """IDIM-LS estimates (:class:`EmpsModel`), their standard deviations (same units) and
    relative standard deviations (%), the relative force error (%, 100 |e| / |y|) and the
    condition number of the decimated observation matrix."""

    model: EmpsModel
    std: dict[str, float]
    rel_std_pct: dict[str, float]
    rel_error_pct: float
    condition: float
    n_rows: int


def diffcent(y: np.ndarray, dt_s: float) -> np.ndarray:
    """``diffcent.m``: central differences inside, one-sided at the two ends."""
    return np.r_[y[1] - y[0], (y[2:] - y[:-2]) / 2, y[-1] - y[-2]] / dt_s


def matlab_decimate(x: np.ndarray, r: int) -> np.ndarray:
    """MATLAB's ``decimate(x, r)``: an order-8 Chebyshev I low-pass (0.05 dB ripple, cut-off
    0.8/r of Nyquist) run forwards and backwards, then every r-th sample ending at the last
    (scipy's ``decimate`` starts at the first instead); along the first axis."""
    from scipy.signal import cheby1, filtfilt

    b, a = cheby1(8, 0.05, 0.8 / r)
    y = filtfilt(b, a, x, axis=0)
    n_out = -(-len(x) // r)
    first = r * n_out - len(x)  # MATLAB: nbeg = r - (r*nout - nd), 1-based
    return y[r - 1 - first::r]


def idim_ls(record: EmpsRecord, cutoff_hz: float = 100.0, order: int = 4, border: int = BORDER,
            decimation: int | None = None) -> IdimResult:
    """``Script_IDIM_LS.m`` on ``record``: qm through a Butterworth low-pass (``order``,
    ``cutoff_hz``) forwards and backwards, velocity and acceleration by central differences,
    the first ``border`` - 1 samples dropped, every column of [q'', q', sign(q'), 1] and the
    force gtau vir decimated (default r = round(0.8 f_nyq / 40 Hz) = 10 at 1 kHz), then least
    squares."""
    from scipy.signal import butter, filtfilt

    dt = record.dt_s
    nyq = 0.5 / dt
    b, a = butter(order, cutoff_hz / nyq)
    q = filtfilt(b, a, record.position_m)
    dq = diffcent(q, dt)
    ddq = diffcent(dq, dt)
    keep = slice(border - 1, None)  # MATLAB's (n_border:N_pts)
    x0 = np.column_stack([ddq, dq, np.sign(dq), np.ones_like(q)])[keep]
    r = decimation or round(0.8 * nyq / 40.0)
    x = np.column_stack([matlab_decimate(x0[:, j], r) for j in range(x0.shape[1])])
    y = matlab_decimate(record.force_n[keep], r)
    beta, *_ = np.linalg.lstsq(x, y, rcond=None)
    err = y - x @ beta
    std = np.std(err, ddof=1) * np.sqrt(np.diag(np.linalg.inv(x.T @ x)))
    names = [f.name for f in fields(EmpsModel)]
    model = EmpsModel(*map(float, beta))
    return IdimResult(model, dict(zip(names, map(float, std), strict=True)),
                      {k: float(100 * s / abs(v)) for k, s, v in zip(names, std, beta,
                                                                       strict=True)},
                      float(100 * np.linalg.norm(err) / np.linalg.norm(y)),
                      float(np.linalg.cond(x)), len(y))


# -- an independent simulation of the reference model ----------------------------------------------
def simulate_exact(record: EmpsRecord, model: EmpsModel,
                   delay_samples: int = DELAY_SAMPLES) -> Replay:
    """The record's reference through the rig's law on the reference model itself, without
    MuJoCo or the project's motor and controller code: the law written out in numpy, and
    between samples the exact solution of M v' = F - offset - Fv v - Fc s with the force F
    held (s = sign(v); where v reaches 0 inside a sample, the axis sticks while |F - offset|
    <= Fc, else it starts the other way). For checking the plant's replay (:func:`replay`)."""
    m, fv, fc, off = model.mass_kg, model.viscous_n_s_per_m, model.coulomb_n, model.offset_n
    dt, g = record.dt_s, record.gtau_n_per_v
    kp, kv = record.kp_per_s, record.kv_v_s_per_m
    tau = m / fv if fv > 0 else math.inf
    n = len(record.time_s)
    pos, cmd = np.empty(n), np.empty(n)
    x, v = float(record.position_m[0]), 0.0
    y1 = y2 = x
    u_prev = 0.0

    def advance(x, v, a, t):
        """x, v after t under v' = (a - fv v) / m (a: the force besides the viscous one)."""
        if fv == 0:
            return x + v * t + 0.5 * a / m * t * t, v + a / m * t
        v_inf = a / fv
        e = math.exp(-t / tau)
        return x + v_inf * t + (v - v_inf) * tau * (1 - e), v_inf + (v - v_inf) * e

    for k in range(n):
        y = x
        u = kv * (kp * (record.reference_m[k] - y) - (y - y2) / (2 * dt))
        y2, y1 = y1, y
        held = u_prev if delay_samples else u
        u_prev = u
        c = min(max(held, -VIRADM_V), VIRADM_V)
        pos[k], cmd[k] = x, c
        drive = g * (c + record.pulse_v[k]) - off
        left = dt
        while left > 0:
            if v == 0.0:
                if abs(drive) <= fc:
                    break  # sticks for the rest of the sample
                s = math.copysign(1.0, drive)
            else:
                s = math.copysign(1.0, v)
            a = drive - fc * s
            # the time at which v reaches 0, if it does within this sample
            t0 = math.inf
            if v != 0.0 and a * v < 0:
                t0 = tau * math.log1p(-v * fv / a) if fv > 0 else -v * m / a
            if t0 >= left:
                x, v = advance(x, v, a, left)
                left = 0.0
            else:
                x, _ = advance(x, v, a, t0)
                v, left = 0.0, left - t0
    return Replay(pos[:, None], (g * (cmd + record.pulse_v))[:, None])


def fit_exact(record: EmpsRecord, start: EmpsModel = REFERENCE, loss: str = "force",
              delay_samples: int = DELAY_SAMPLES) -> tuple[EmpsModel, float]:
    """The fit's loss (:func:`losses`, force or force-raw) minimised on
    :func:`simulate_exact` (no MuJoCo) by Nelder-Mead from ``start``: an independent check
    of :func:`fit_emps`'s optimum. Returns the model and its loss."""
    from scipy.optimize import minimize

    if loss not in ("force", "force-raw"):
        raise UserError(f"fit_exact takes the force losses, got {loss!r}")

    def objective(x: np.ndarray) -> float:
        try:
            model = EmpsModel(*map(float, x))
        except UserError:
            return math.inf
        err = (simulate_exact(record, model, delay_samples).force_n
               - record.force_n[:, None])[BORDER - 1:]
        return float(rms(matlab_decimate(err, DECIMATION) if loss == "force" else err)[0])

    x0 = np.array(list(start.as_dict().values()))
    res = minimize(objective, x0, method="Nelder-Mead",
                   options={"xatol": 1e-3, "fatol": 1e-5, "maxfev": 1000})
    return EmpsModel(*map(float, res.x)), float(res.fun)
