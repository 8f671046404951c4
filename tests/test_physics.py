"""The coupled motor step and the four-quadrant gearbox (``armsim.motor``) in the plant.

* One law: the float path equals the array path to the bit, and the fused ``advance`` equals
  ``finish`` then ``start``; the drive's limits hold.
* Exactness: the end current, the step's mean current and MuJoCo's end speed are the exact
  solution of the linear motor + inertia system (``scipy.linalg.expm``), for random motors,
  in the plant too (every unclamped step of a run with a payload change and a torque impulse).
* Energy in four quadrants: in runs where the arm back-drives the motor, the gear's loss and
  the Coulomb loss are never negative in any step, and the electrical energy in balances the
  copper, gear, Coulomb and viscous losses, the kinetic and potential energy and MuJoCo's own
  numerical dissipation.
* Standstill: the gear holds the load across its static band [eta, 1/eta] without chatter.
* Coarse steps: open-loop voltage steps at 5 ms stay within 0.5 % RMS of the same model at
  0.05 ms (24 cases).
* An independent implementation: MuJoCo's native ``<dcmotor>`` agrees with the plant.
"""

from __future__ import annotations

import functools
import math
import shutil
from dataclasses import replace

import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

from armsim.model import DEFAULT_XML, MODEL_DIR, build_model, can_collide, friction_rows
from armsim.motor import CoupledMotor, coupling_coefficients
from armsim.params import ArmParams, MotorParams, SimConfig
from armsim.plant import Plant

FAST = settings(max_examples=60, derandomize=True, deadline=None,
                suppress_health_check=[HealthCheck.too_slow])
MOTOR, ARM = MotorParams(), ArmParams()
K = MOTOR.ideal_joint_torque_per_amp_nm_per_a
KE_N = MOTOR.back_emf_constant_v_s_per_rad * MOTOR.gear_ratio

motors = st.builds(
    MotorParams,
    resistance_ohm=st.floats(0.05, 20.0),
    inductance_h=st.floats(1e-5, 1e-2),
    torque_constant_nm_per_a=st.floats(0.005, 0.5),
    back_emf_constant_v_s_per_rad=st.floats(0.005, 0.5),
    rotor_inertia_kg_m2=st.floats(1e-6, 1e-4),
    gear_ratio=st.floats(1.0, 200.0),
    gear_efficiency=st.floats(0.3, 1.0),
    supply_voltage_v=st.floats(1.0, 100.0),
    current_limit_a=st.floats(0.1, 50.0),
)
steps_s = st.sampled_from([1e-4, 1e-3, 5e-3, 2e-2])
commands = st.lists(st.tuples(st.floats(-100.0, 100.0), st.floats(-30.0, 30.0)), min_size=1,
                    max_size=40)


def inertia(payload_kg, arm=ARM, motor=MOTOR) -> float:
    return arm.link_inertia_about_joint_kg_m2(payload_kg) + motor.reflected_inertia_kg_m2


# -- one law ----------------------------------------------------------------------------------
@FAST
@given(commands, st.floats(0.0, 2.0), st.sampled_from([1e-3, 5e-3]))
def test_float_and_array_paths_agree_to_the_bit(seq, kg, h):
    """Three identical arms on arrays follow the one-arm law on floats exactly, clamped steps
    (large voltages) included."""
    one = CoupledMotor(MOTOR, ARM, h, inertia(kg))
    many = CoupledMotor(MOTOR, ARM, h, np.full(3, inertia(kg)), 3)
    for v, w in seq:
        a = one.start(v, w)
        b = many.start(np.full(3, v), np.full(3, w))
        for x, y in zip(a[:2], b[:2], strict=True):
            assert np.all(y == x)
        assert (a[2] is None) == (b[2] is None) and (a[2] is None or np.all(b[2] == a[2]))
        w1 = 0.9 * w + 0.3
        for x, y in zip(one.finish(w1), many.finish(np.full(3, w1)), strict=True):
            assert np.all(y == x)


@FAST
@given(commands, st.floats(0.0, 2.0), st.integers(1, 30), st.floats(0.5, 24.0))
def test_advance_is_finish_then_start_to_the_bit(seq, kg, change_at, sag_v):
    """The plant's fused call is the same arithmetic as the two calls, across a payload
    change and a supply sag."""
    a = CoupledMotor(MOTOR, ARM, 1e-3, inertia(kg))
    b = CoupledMotor(MOTOR, ARM, 1e-3, inertia(kg))
    a.start(seq[0][0], seq[0][1])
    b.start(seq[0][0], seq[0][1])
    for j, (v, w) in enumerate(seq[1:], start=1):
        if j == change_at:
            for m in (a, b):
                m.finish(w)
                m.set_inertia(inertia(kg + 0.7))
                m.supply_voltage_v = sag_v
                m.start(v, w)
            continue
        fused = a.advance(v, w)
        two = b.finish(w) + b.start(v, w)
        assert len(fused) == len(two)
        for x, y in zip(fused, two, strict=True):
            assert x is y is None or x == y


@FAST
@given(motors, steps_s, commands, st.floats(0.0, 1.0))
def test_current_limit_and_supply_hold(p, h, seq, sag):
    motor = CoupledMotor(p, ARM, h, inertia(0.5, motor=p))
    motor.supply_voltage_v = sag * p.supply_voltage_v
    w = 0.0
    for v, w1 in seq:
        motor.start(v, w)
        i1, v_applied, _ = motor.finish(w1)
        assert abs(i1) <= p.current_limit_a
        assert abs(v_applied) <= motor.supply_voltage_v * (1 + 1e-12) + 1e-15
        w = w1


# -- exactness --------------------------------------------------------------------------------
@functools.lru_cache(maxsize=64)
def step_maps(p: MotorParams, b: float, m_kg_m2: float, h: float, quadratic: bool = True
              ) -> dict:
    """The exact step of M w' = -b w + K i + F, L i' = -R i - Ke N w + v with F and v held,
    as matrices acting on z = (w0, i0, F, v): ``end`` (w1, i1), ``mean`` (mean w, mean i), and
    the quadratic forms ``ii``, ``wi``, ``ww`` (int i^2, int w i, int w^2 dt = z' W z), by
    block exponentials (Van Loan) with scipy's expm: independent of the plant's closed form."""
    k, ke = p.ideal_joint_torque_per_amp_nm_per_a, p.back_emf_constant_v_s_per_rad * p.gear_ratio
    az = np.zeros((4, 4))
    az[0, :3] = [-b / m_kg_m2, k / m_kg_m2, 1.0 / m_kg_m2]
    az[1] = [-ke / p.inductance_h, -p.resistance_ohm / p.inductance_h, 0.0,
             1.0 / p.inductance_h]
    lin = np.zeros((8, 8))
    lin[:4, :4], lin[:4, 4:] = az, np.eye(4)
    e = expm(lin * h)
    out = {"end": e[:2, :4], "mean": e[:2, 4:] / h}
    if not quadratic:
        return out
    # The Van Loan block loses accuracy over steps much longer than L/R (its -A' block grows
    # like exp(h R/L)): take it over h/64 and double up, W(2t) = W(t) + Phi(t)' W(t) Phi(t).
    sub = h / 64
    for name, (r_, c_) in (("ii", (1, 1)), ("wi", (0, 1)), ("ww", (0, 0))):
        q = np.zeros((4, 4))
        q[r_, c_] += 0.5
        q[c_, r_] += 0.5
        y = np.zeros((8, 8))
        y[:4, :4], y[:4, 4:], y[4:, 4:] = -az.T, q, az
        e = expm(y * sub)
        phi, gram = e[4:, 4:], e[4:, 4:].T @ e[:4, 4:]
        for _ in range(6):
            gram, phi = gram + phi.T @ gram @ phi, phi @ phi
        out[name] = gram
    return out


def exact_step(p: MotorParams, b: float, m_kg_m2: float, h: float, w0, i0, f, v):
    """(w1, i1, mean w, mean i) of the exact step from (w0, i0) with F and v held."""
    maps = step_maps(p, b, m_kg_m2, h, quadratic=False)
    z = np.array([w0, i0, f, v], dtype=float)
    (w1, i1), (w_mean, i_mean) = maps["end"] @ z, maps["mean"] @ z
    return w1, i1, w_mean, i_mean


@FAST
@given(motors, st.sampled_from([1e-4, 1e-3, 5e-3]), st.floats(0.0, 2.0),
       st.floats(-5.0, 5.0), st.floats(-1.0, 1.0), st.floats(-5.0, 5.0), st.floats(-1.0, 1.0))
def test_step_is_the_exact_solution(p, h, kg, w0, i0_frac, f, v_frac):
    """Given the exact end speed, the end current and mean current are the exact ones, and
    MuJoCo's Euler update with the motor's ctrl and armature gives that end speed. (The first
    step's prediction uses the F given to reset, here the F held: it is exact, so the drive
    clamps exactly where the exact mean current passes the limit.)"""
    m_kg = inertia(kg, motor=p)
    i0, v = 0.9 * i0_frac * p.current_limit_a, v_frac * p.supply_voltage_v
    w1, i1, _, i_mean = exact_step(p, ARM.viscous_damping_nm_s_per_rad, m_kg, h, w0, i0, f, v)
    assume(max(abs(i1), abs(i_mean)) < 0.99 * p.current_limit_a)
    motor = CoupledMotor(p, ARM, h, m_kg)
    motor.reset(current_a=i0, external_torque_nm=f)
    ctrl, _, armature = motor.start(v, w0)
    # MuJoCo: (M + h D)(w1 - w0) = h (ctrl + F), M + h D = link + payload + the armature
    w1_mujoco = w0 + h * (ctrl + f) / (m_kg - p.reflected_inertia_kg_m2 + armature)
    scale = 1.0 + abs(w0) + abs(w1)
    assert w1_mujoco == pytest.approx(w1, rel=1e-9, abs=1e-9 * scale)
    end, _, torque = motor.finish(w1)
    tol = 1e-9 * (1.0 + abs(i0) + abs(i1))
    assert end == pytest.approx(i1, rel=1e-8, abs=tol)
    assert torque / p.ideal_joint_torque_per_amp_nm_per_a == pytest.approx(i_mean, rel=1e-8,
                                                                              abs=tol)


@pytest.mark.parametrize("m_kg_m2", [None, 0.01, 1.0])
def test_coefficients_match_expm_also_where_eigenvalues_coincide(m_kg_m2):
    """The closed form (eigendecomposition) against expm; at the inertia where the two
    eigenvalues of the motor + inertia system coincide (critical damping), the block
    exponential takes over."""
    r, ell, k, ke, b, h = 0.3, 8.2e-5, 1.3, 1.3, 0.01, 1e-3
    if m_kg_m2 is None:  # (R/L - b/M)^2 = 4 (K Ke + b R)/(M L): solve for M
        from scipy.optimize import brentq

        def disc(m):
            return (r / ell - b / m) ** 2 - 4 * (k * ke + b * r) / (m * ell)

        m_kg_m2 = brentq(disc, 1e-4, 1.0)
    c = coupling_coefficients(m_kg_m2, r, ell, k, ke, b, h)
    a = np.array([[-b / m_kg_m2, k / m_kg_m2], [-ke / ell, -r / ell]])
    z = np.zeros((6, 6))
    z[0:2, 0:2], z[0:2, 2:4], z[2:4, 4:6] = a, np.eye(2), np.eye(2)
    e = expm(z * h)
    phi, gam = e[0:2, 0:2], e[0:2, 2:4] @ np.diag([1 / m_kg_m2, 1 / ell])
    lam = e[0:2, 4:6] @ np.diag([1 / m_kg_m2, 1 / ell]) / h
    for name, value in (("p10", phi[1, 0]), ("p11", phi[1, 1]), ("g10", gam[1, 0]),
                        ("g11", gam[1, 1]), ("l10", lam[1, 0]), ("l11", lam[1, 1]),
                        ("Mh", h / gam[0, 0])):
        assert c[name][0] == pytest.approx(value, rel=1e-9, abs=1e-12), name


def external_torque(d: mujoco.MjData, dofs) -> np.ndarray:
    """F: every joint torque MuJoCo applied over the last step besides the motor's."""
    return d.qfrc_constraint[dofs] + d.qfrc_applied[dofs] - d.qfrc_bias[dofs]


def test_every_unclamped_step_of_a_plant_run_is_exact():
    """Through the plant (step API, closed loop), across a payload change and a torque
    impulse: each step's end current and mean current are the exact solution for the voltage
    and the external torque MuJoCo applied, and MuJoCo's end speed is the exact one."""
    from armsim.faults import Faults, TorqueImpulse

    plant = Plant(config=SimConfig(duration_s=1.0))
    plant.reset(payload_events=[(0.5, 1.6)], faults=Faults((TorqueImpulse(0.3, 0.05, 2.0),)))
    d, dof, b = plant.data, plant._dadr, ARM.viscous_damping_nm_s_per_rad
    checked = 0
    for k in range(1000):
        w0, i0, m_kg = float(d.qvel[dof]), plant.motor.current_a, plant.total_inertia_kg_m2
        obs = plant.step(8.0 * (0.4 - plant.observe().measured_rad))
        f = float(external_torque(d, dof))
        v, i_mean = plant.motor.voltage_v, plant.motor.torque_nm / K
        w1, i1, _, i_mean_x = exact_step(MOTOR, b, m_kg, 1e-3, w0, i0, f, v)
        if max(abs(i0), abs(i1), abs(i_mean_x)) < 0.99 * MOTOR.current_limit_a:
            assert obs.velocity_rad_s == pytest.approx(w1, rel=1e-9, abs=1e-10), k
            assert obs.current_a == pytest.approx(i1, rel=1e-8, abs=1e-9), k
            assert i_mean == pytest.approx(i_mean_x, rel=1e-8, abs=1e-9), k
            checked += 1
    assert checked > 900


# -- energy in four quadrants -----------------------------------------------------------------
SCENARIOS = {"12 V": lambda t: 12.0, "12 V then 0 V": lambda t: 12.0 if t < 0.5 else 0.0,
             "12 V then -12 V": lambda t: 12.0 if t < 0.5 else -12.0}
PAYLOADS = (0.5, 1.0, 2.0)


def energy_run(scenario: str, h: float, duration_s: float = 2.0) -> dict:
    """Per-step energy terms (steps, arms) of an open-loop run of three arms (PAYLOADS)."""
    n = len(PAYLOADS)
    plant = Plant([replace(ARM, payload_kg=kg) for kg in PAYLOADS],
                  config=SimConfig(physics_dt_s=h, control_dt_s=h, duration_s=duration_s))
    plant.reset()
    m, d, dofs = plant.model, plant.data, plant._dadr
    rows = {key: [] for key in ("fc", "bias", "fl", "f")}
    volts = SCENARIOS[scenario]
    for k in range(plant.n_steps):
        plant.step(np.full(n, volts(k * h)))
        rows["fc"].append(d.qfrc_constraint[dofs].copy())
        rows["bias"].append(d.qfrc_bias[dofs].copy())
        rows["fl"].append(m.dof_frictionloss[dofs].copy())
        rows["f"].append(external_torque(d, dofs))
    tr = plant.trajectory()
    out = {key: np.array(v) for key, v in rows.items()}
    th = np.vstack([tr.angle_rad, d.qpos[dofs]])
    w = np.vstack([tr.velocity_rad_s, d.qvel[dofs]])
    i = np.vstack([tr.current_a, plant.motor.current_a])
    v, i_mean = tr.voltage_v, tr.torque_nm / K
    mass = np.array([inertia(kg) for kg in PAYLOADS])
    mgl = np.array([ARM.gravity_moment_nm(kg) for kg in PAYLOADS])
    r, ell, b, f0 = MOTOR.resistance_ohm, MOTOR.inductance_h, ARM.viscous_damping_nm_s_per_rad, \
        ARM.coulomb_friction_nm
    dq = th[1:] - th[:-1]
    share = (out["fl"] - f0) / out["fl"]  # the gear's part of the friction row
    z = np.stack([w[:-1], i[:-1], out["f"], v], axis=-1)  # (steps, arms, 4)
    quad = {key: np.empty(dq.shape) for key in ("ii", "wi", "ww", "mean")}
    for j in range(n):
        maps = step_maps(MOTOR, b, mass[j], h)
        for key in ("ii", "wi", "ww"):
            quad[key][:, j] = np.einsum("ki,ij,kj->k", z[:, j], maps[key], z[:, j])
        quad["mean"][:, j] = z[:, j] @ maps["mean"][1]
    # where the drive clamped, the step is not the linear system's (its mean current differs)
    clamped = np.abs(i_mean - quad["mean"]) > 1e-9 * (1.0 + np.abs(i_mean))
    e = {"electrical": v * i_mean * h,
         "copper": np.where(clamped, r * i_mean**2 * h, r * quad["ii"]),
         "magnetic": 0.5 * ell * (i[1:] ** 2 - i[:-1] ** 2),
         "conversion": np.where(clamped, KE_N * 0.5 * (w[:-1] + w[1:]) * i_mean * h,
                                KE_N * quad["wi"]),
         "gear": -out["fc"] * share * dq, "coulomb": -out["fc"] * (1 - share) * dq,
         "viscous": b * np.where(clamped, w[1:] ** 2 * h, quad["ww"]),
         "kinetic": 0.5 * mass * (w[1:] ** 2 - w[:-1] ** 2),
         "potential": mgl * (np.cos(th[:-1]) - np.cos(th[1:])),
         # the work of the forces on MuJoCo's dq = h w1 exceeds the kinetic energy change by
         # 1/2 M (w1 - w0)^2 (its semi-implicit Euler update): a numerical loss, >= 0
         "numerical": 0.5 * mass * (w[1:] - w[:-1]) ** 2,
         "clamped": clamped, "back_driven": tr.torque_nm * w[1:] < 0.0}
    return e


def closure(e: dict) -> np.ndarray:
    """Per arm: electrical energy in minus every store and loss (J)."""
    keys = ("copper", "magnetic", "gear", "coulomb", "viscous", "kinetic", "potential",
            "numerical")
    return e["electrical"].sum(0) - sum(e[key].sum(0) for key in keys)


@pytest.mark.parametrize("h,tol", [(1e-3, 0.002), (5e-3, 0.01)])
@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_gear_never_creates_energy_and_the_balance_closes(scenario, h, tol):
    """Electrical energy in = copper + magnetic + gear + Coulomb + viscous + kinetic +
    potential + MuJoCo's numerical dissipation, in runs where the arm back-drives the motor.

    * The gear's loss (its share of the friction row's work, -f dq F_gear / (F0 + F_gear)) and
      the Coulomb loss are >= 0 in every step, back-driven steps included.
    * The electrical identity v mean(i) h = R int i^2 + L/2 d(i^2) + Ke N int w i holds in
      every step where the drive does not clamp (exact step), to 1e-9 of the step's energy
    * The run's balance closes within ``tol`` of the electrical energy: 0.2 % at 1 ms, 1 % at
      5 ms. What is left is first order in h: gravity taken at the step's start angle (the
      potential energy is exact), the motor's work on MuJoCo's dq = h w1 against its
      conversion Ke N int w i, and the clamped steps (the drive's current limit idealised).
    """
    e = energy_run(scenario, h)
    assert np.all(e["gear"] >= 0.0) and np.all(e["coulomb"] >= 0.0)
    # the load drives the motor (braking, or gravity speeding the arm past its no-load speed
    # on the way down), and the gear still loses energy there
    assert np.all(e["back_driven"].sum(0) > 100)
    assert np.all((e["gear"] * e["back_driven"]).sum(0) > 0.1)
    free = ~e["clamped"]
    identity = e["electrical"] - e["copper"] - e["magnetic"] - e["conversion"]
    scale = np.abs(e["electrical"]) + e["copper"] + np.abs(e["conversion"]) + 1e-12
    assert np.all(np.abs(identity[free]) <= 1e-9 * scale[free])
    assert np.all(np.abs(closure(e)) <= tol * e["electrical"].sum(0))


# -- standstill: the static band ----------------------------------------------------------------
def test_static_band_holds_without_chatter():
    """1 kg held at 1 rad by a constant voltage (2 s). The gear holds the load G wherever
    eta T - F0 <= G <= T / eta + F0 (T = N Kt V / R, the ideal torque at standstill) and
    slides outside it; the motor torque never jumps from step to step (no chatter)."""
    volts = np.array([0.30, 0.45, 0.60, 0.75, 0.92, 1.10])
    n, theta0 = len(volts), 1.0
    plant = Plant([replace(ARM, payload_kg=1.0)] * n,
                  config=SimConfig(control_dt_s=2.0, duration_s=2.0))
    plant.reset(angle_rad=np.full(n, theta0))
    plant.step(volts)
    tr = plant.trajectory()
    g = ARM.gravity_moment_nm(1.0) * math.sin(theta0)
    t = K * volts / MOTOR.resistance_ohm
    eta, f0 = MOTOR.gear_efficiency, ARM.coulomb_friction_nm
    band = (eta * t - f0 <= g) & (g <= t / eta + f0)
    assert list(band) == [False, True, True, True, True, False]
    drift = plant.data.qpos[plant._dadr] - theta0
    np.testing.assert_array_equal(np.abs(drift) < 1e-3, band)
    assert np.abs(np.diff(tr.torque_nm[1000:], axis=0)).max() < 0.01


# -- coarse steps -------------------------------------------------------------------------------
GRID_V = np.repeat([3.0, 6.0, 12.0, 24.0], 6)
GRID_KG = np.tile([0.0, 0.4, 0.8, 1.2, 1.6, 2.0], 4)


def open_loop(h: float, duration_s: float = 2.0, payloads=GRID_KG, volts=GRID_V,
              motor: MotorParams = MOTOR, xml_path=DEFAULT_XML) -> dict:
    """Voltage steps from rest, hanging down, every arm in one plant: the states at every
    step (steps + 1, arms)."""
    plant = Plant([replace(ARM, payload_kg=float(kg)) for kg in payloads], motor,
                  config=SimConfig(physics_dt_s=h, control_dt_s=duration_s,
                                   duration_s=duration_s), xml_path=xml_path)
    plant.reset()
    plant.step(np.asarray(volts, dtype=float))
    tr, d, dofs = plant.trajectory(), plant.data, plant._dadr
    return {"angle": np.vstack([tr.angle_rad, d.qpos[dofs]]),
            "speed": np.vstack([tr.velocity_rad_s, d.qvel[dofs]]),
            "current": np.vstack([tr.current_a, plant.motor.current_a])}


def rms_percent(run: dict, ref: dict, every: int) -> dict:
    """RMS difference at the coarse run's step times, % of the reference's range, per arm."""
    out = {}
    for key in ("angle", "speed", "current"):
        r = ref[key][::every]
        out[key] = 100 * np.sqrt(np.mean((run[key] - r) ** 2, axis=0)) / np.ptp(r, axis=0)
    return out


def test_5ms_steps_stay_within_half_a_percent_of_0_05ms():
    """24 open-loop cases (3, 6, 12, 24 V x 0-2 kg, 2 s): angle, speed and current at a 5 ms
    physics step within 0.5 % RMS (of each signal's range) of the same plant at 0.05 ms.
    Measured worst: angle 0.135 %, speed 0.075 %, current 0.280 % (6 V, 0 kg); at 1 ms
    0.029 / 0.039 / 0.067 %. The 0.05 ms run is 40000 steps of the 24 arms (about 4 s here)."""
    ref = open_loop(5e-5)
    err = rms_percent(open_loop(5e-3), ref, 100)
    for key, value in err.items():
        assert np.all(value < 0.5), (key, value.max())
    assert err["current"].max() > 0.1  # the comparison resolves the coupling's error
    fine = rms_percent(open_loop(1e-3), ref, 20)
    for key, value in fine.items():
        assert np.all(value < 0.1), (key, value.max())


# -- MuJoCo's native dcmotor --------------------------------------------------------------------
def native_dcmotor(tmp_path, payloads, volts, h: float, duration_s: float) -> dict:
    """The same scene with MuJoCo's ``<dcmotor>`` (same R, L, Kt, Ke, gear; no efficiency and
    no current limit): its current is the actuator's activation. The joint's damping b goes
    back into MuJoCo (the plant's coupling owns it otherwise)."""
    for name in ("arm.xml", "scene.xml"):
        shutil.copy(MODEL_DIR / name, tmp_path / name)
    arm_xml = tmp_path / "arm.xml"
    text = arm_xml.read_text()
    motor_line = '<motor name="motor" joint="shoulder" gear="1"/>'
    assert motor_line in text
    arm_xml.write_text(text.replace(motor_line, (
        f'<dcmotor name="motor" joint="shoulder" gear="{MOTOR.gear_ratio}" motorconst='
        f'"{MOTOR.torque_constant_nm_per_a} {MOTOR.back_emf_constant_v_s_per_rad}" '
        f'resistance="{MOTOR.resistance_ohm}" inductance="{MOTOR.inductance_h} 0"/>')))
    arms = [replace(ARM, payload_kg=float(kg)) for kg in payloads]
    m = build_model(arms, [MOTOR] * len(arms), h, tmp_path / "scene.xml", check=False)
    n = len(arms)
    assert m.na == n and m.actuator_dyntype[0] == mujoco.mjtDyn.mjDYN_DCMOTOR
    m.dof_damping[:n] = ARM.viscous_damping_nm_s_per_rad
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    steps = round(duration_s / h)
    out = {key: np.empty((steps + 1, n)) for key in ("angle", "speed", "current")}
    d.ctrl[:n] = volts
    for k in range(steps + 1):
        out["angle"][k], out["speed"][k], out["current"][k] = d.qpos[:n], d.qvel[:n], d.act[:n]
        if k < steps:
            mujoco.mj_step(m, d)
    return out


@pytest.mark.parametrize("h,tol", [(1e-4, 0.05), (1e-3, 0.5)])
def test_agrees_with_mujocos_native_dcmotor(tmp_path, h, tol):
    """An independent implementation of the same motor: 24 open-loop cases, the plant with
    efficiency 1 and a current limit that never binds beside ``<dcmotor>``, within ``tol`` %
    RMS of range. Measured: 0.032 % (speed) at 0.1 ms, 0.31 % (current) at 1 ms. The
    difference is the native actuator's, first order in h: it takes the back-EMF at the
    start-of-step speed and applies the end-of-step current over the whole step (the plant:
    the exact mean current); both converge to the plant's 0.05 ms solution."""
    ideal = replace(MOTOR, gear_efficiency=1.0, current_limit_a=1e9)
    ours = open_loop(h, motor=ideal)
    native = native_dcmotor(tmp_path, GRID_KG, GRID_V, h, 2.0)
    err = rms_percent(native, ours, 1)
    for key, value in err.items():
        assert np.all(value < tol), (key, value.max())


# -- the model's settings ---------------------------------------------------------------------
def test_model_settings_for_the_coupling(tmp_path):
    """Rigid friction rows, no joint damping, and the collision stage off where nothing can
    collide, for the shipped scene and a custom MJCF alike; a model with colliding geoms keeps
    its contacts."""
    h = 2e-3
    for xml in (DEFAULT_XML, None):
        if xml is None:
            for name in ("arm.xml", "scene.xml"):
                shutil.copy(MODEL_DIR / name, tmp_path / name)
            xml = tmp_path / "scene.xml"
        m = build_model([ARM, ARM], [MOTOR, MOTOR], h, xml)
        solref, solimp = friction_rows(h)
        np.testing.assert_allclose(m.dof_solref[:2], [solref] * 2)
        np.testing.assert_allclose(m.dof_solimp[:2], [solimp] * 2)
        assert np.all(m.dof_damping == 0.0)
        assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    text = (tmp_path / "scene.xml").read_text().replace(
        'class="visual" name="floor"', 'name="floor" contype="1" conaffinity="1"')
    (tmp_path / "scene.xml").write_text(text)
    m = build_model([ARM], [MOTOR], h, tmp_path / "scene.xml")
    assert can_collide(m) and not m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
