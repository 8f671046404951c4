"""`armsim analyze`: the sampled loop's margins against python-control, the delay model against
a continuous simulation, the predictions against the nonlinear plant (issue 32)."""

from __future__ import annotations

import json
import math
import warnings

import control as ct
import numpy as np
import pytest

from armsim.experiments.cli import run as run_cli
from armsim.experiments.margins import analyse, feedback_law, margins
from armsim.linear import plant_ss, sampled_plant
from armsim.metrics import detect_limit_cycle
from armsim.params import ArmParams, MotorParams, SensorParams, SimConfig
from armsim.plant import Plant
from armsim.references import StepReference
from controllers import registry
from controllers.pid import PID

FLEX = ArmParams().with_flexible_joint()  # 15 Hz at 0.5 kg


def _loop(controller, name, arm=None, dt=1e-3, delay=0.0, angle=0.0):
    arm = arm or ArmParams()
    law, _ = feedback_law(controller, name, arm, angle)
    return ct.series(sampled_plant(plant_ss(arm, MotorParams(), angle), dt, delay), law)


def _shipped(name: str, dt: float = 1e-3):
    c = registry.choice(name)
    return registry.make_controller(c.controller, dt, 24.0, 1, c.options), c.controller


@pytest.mark.parametrize("dt", [1e-3, 5e-3])
def test_margins_reproduce_python_control_discrete(dt):
    """The study's PID on the rigid arm, sampled at dt: every figure python-control's own
    polynomial method gives (where it is accurate, and warns of nothing) to 1e-6."""
    loop = _loop(PID(dt, 24.0), "pid", dt=dt)
    m = margins(loop)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no fallback to its interpolated method
        gm, pm, sm, wpc, wgc, wms = ct.stability_margins(ct.tf(loop), method="poly")
    two_pi = 2 * math.pi
    ours = [m.gain_margin, m.phase_margin_deg, 1 / m.sensitivity_peak,
            m.phase_crossover_hz * two_pi, m.gain_crossover_hz * two_pi,
            m.sensitivity_peak_hz * two_pi]
    np.testing.assert_allclose(ours, [gm, pm, sm, wpc, wgc, wms], rtol=1e-6)
    assert m.closed_loop_stable
    assert m.delay_margin_s == pytest.approx(math.radians(pm) / wgc, rel=1e-6)


def test_margins_reproduce_python_control_continuous():
    s = ct.tf("s")
    law = ct.tf2ss(25 + 17 / s + 11 * s / (0.005 * s + 1))
    loop = ct.series(plant_ss(ArmParams(), MotorParams()), law)
    m = margins(loop, w=np.logspace(-3, 4, 20000))
    gm, pm, sm, wpc, wgc, wms = ct.stability_margins(ct.tf(loop))
    two_pi = 2 * math.pi
    np.testing.assert_allclose(
        [m.gain_margin, m.phase_margin_deg, 1 / m.sensitivity_peak,
         m.phase_crossover_hz * two_pi, m.gain_crossover_hz * two_pi,
         m.sensitivity_peak_hz * two_pi], [gm, pm, sm, wpc, wgc, wms], rtol=1e-6)


@pytest.mark.parametrize("delay", [0.0, 1e-3, 2.5e-3, 4e-3])
def test_sampled_delay_is_exact(delay):
    """The sampled plant's step response equals the continuous plant's, read delay s late,
    at every sample (a whole and a fractional number of periods)."""
    h, n = 1e-3, 300
    plant = plant_ss(ArmParams(), MotorParams())
    yd = ct.forced_response(sampled_plant(plant, h, delay), np.arange(n) * h,
                            np.ones(n)).outputs
    fine = 1e-5
    t = np.arange(0, n * h + fine, fine)
    yc = ct.forced_response(plant, t, np.ones_like(t)).outputs
    want = np.interp(np.arange(n) * h - delay, t, yc, left=0.0)
    np.testing.assert_allclose(yd, want, atol=1e-6 * np.max(np.abs(want)))


def test_delay_margin_is_where_the_loop_goes_unstable():
    """Adding a measurement delay just under the delay margin keeps the loop stable, just
    over it destabilises it (pid2dof-ff-tuned on the rigid arm, DM about 7.3 ms)."""
    ctrl, name = _shipped("pid2dof-ff-tuned")
    dm = margins(_loop(ctrl, name)).delay_margin_s
    assert 5e-3 < dm < 10e-3
    assert margins(_loop(ctrl, name, delay=0.9 * dm)).closed_loop_stable
    assert not margins(_loop(ctrl, name, delay=1.1 * dm)).closed_loop_stable


def _ring(controller, arm, seconds=4.0):
    plant = Plant(arm, MotorParams(), SensorParams(), SimConfig(duration_s=seconds))
    tr = plant.run(controller, StepReference(0.0, 0.3, 0.5))
    y = tr.columns["angle_rad"][:, 0]
    return detect_limit_cycle(y[2000:] - 0.3, plant.config.physics_dt_s)


def test_negative_margin_limit_cycles_at_the_predicted_frequency():
    """pid2dof-ff-tuned on the 15 Hz flexible joint: analyze says unstable (negative gain
    and phase margins); the nonlinear plant limit-cycles within 10 % of the frequency analyze
    predicts (the phase crossover where |L| > 1)."""
    ctrl, name = _shipped("pid2dof-ff-tuned")
    a = analyse(ctrl, name, FLEX, MotorParams(), SensorParams(), 1e-3)
    m = a.margins
    assert not m.closed_loop_stable and m.gain_margin < 1 and m.phase_margin_deg < 0
    assert math.isinf(m.sensitivity_peak)
    hit, f_hz, amp = _ring(ctrl, FLEX)
    assert hit and amp > 1e-3
    assert f_hz == pytest.approx(m.worst_margin_hz, rel=0.10)


def test_positive_margin_does_not_ring():
    """A PID with margin on the same joint (kp 50, ki 30, kd 0.5: GM about 8 dB, PM about
    66 deg): stable in analyze, no limit cycle in the plant."""
    ctrl = PID(1e-3, 24.0, kp=50.0, ki=30.0, kd=0.5)
    m = analyse(ctrl, "pid", FLEX, MotorParams(), SensorParams(), 1e-3).margins
    assert m.closed_loop_stable and m.gain_margin_db > 6 and m.phase_margin_deg > 45
    hit, _, amp = _ring(ctrl, FLEX)
    assert not hit and not amp > 1e-4


def test_ctff_adaptive_payload_law_adds_integral_away_from_hanging():
    """At 0 rad the payload law's regressor is 0 (ctff-adaptive = its PI); at 0.6 rad it adds
    integral action and the phase margin falls."""
    ctrl, name = _shipped("ctff-adaptive-robust")
    pm0 = margins(_loop(ctrl, name)).phase_margin_deg
    pi_only = registry.make_controller("ctff", 1e-3, 24.0, 1, {"kp": float(ctrl.kp),
                                                               "ki": float(ctrl.ki)})
    assert pm0 == pytest.approx(margins(_loop(pi_only, "ctff")).phase_margin_deg, rel=1e-9)
    assert margins(_loop(ctrl, name, angle=0.6)).phase_margin_deg < pm0 - 1.0


def test_cli_writes_margins(tmp_path, capsys):
    out = tmp_path / "m"
    assert run_cli(["--controller", "pid2dof-ff-tuned", "--out", str(out)], "analyze.py") == 0
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "margins.json",
                                                     "margins.md", "margins.png"]
    got = json.loads((out / "margins.json").read_text())
    ctrl, name = _shipped("pid2dof-ff-tuned")
    m = margins(_loop(ctrl, name))
    assert got["phase_margin_deg"] == pytest.approx(m.phase_margin_deg, rel=1e-12)
    assert got["closed_loop_stable"] is True
    assert "| phase margin |" in (out / "margins.md").read_text()


@pytest.mark.parametrize("argv, says", [
    (["--controller", "ann-mrc"], "supported: pid, pid2dof, ctff, ctff-adaptive, ann"),
    (["--controller", "rl"], "supported: pid, pid2dof, ctff, ctff-adaptive, ann"),
    (["--controller", "voltage"], "supported: pid, pid2dof, ctff, ctff-adaptive, ann"),
    (["--controller", "pid", "--angle", "3"], "--angle"),
    (["--controller", "pid", "--payload", "-1"], "--payload"),
    (["--controller", "nope"], "unknown controller"),
])
def test_cli_bad_input_exit_2_one_line(argv, says, tmp_path, capsys):
    assert run_cli([*argv, "--out", str(tmp_path / "x")], "analyze.py") == 2
    err = capsys.readouterr().err
    assert says in err and err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "x").exists()


def test_cli_delay_and_payload_flags(tmp_path):
    """--delay and --payload reach the analysed loop: the margins are those of the sampled
    plant with that delay at that payload."""
    out = tmp_path / "d"
    argv = ["--controller", "pid2dof-ff-tuned", "--delay", "0.004", "--payload", "1.5",
            "--out", str(out)]
    assert run_cli(argv, "analyze.py") == 0
    got = json.loads((out / "margins.json").read_text())
    ctrl, name = _shipped("pid2dof-ff-tuned")
    want = margins(_loop(ctrl, name, arm=ArmParams(payload_kg=1.5), delay=0.004))
    assert got["delay_s"] == 0.004 and got["payload_kg"] == 1.5
    assert got["phase_margin_deg"] == pytest.approx(want.phase_margin_deg, rel=1e-12)
    assert got["phase_margin_deg"] < margins(_loop(ctrl, name)).phase_margin_deg - 10


@pytest.mark.parametrize("name", ["pid", "pid2dof-ff-tuned", "ctff-tuned", "ctff-adaptive-robust",
                                  "ctff-adaptive-ringsafe", "ann", "ann-adaptive"])
def test_the_linear_law_is_the_controllers_small_signal_response(name):
    """Each law's C(z) against the controller's own code: held at 0.5 rad (reference and
    reading at rest there), a reading perturbed by a small random sequence changes the
    voltage by -C(z) applied to it (the adaptive laws' noise schedule sees the perturbation:
    a gain 1 - 5e-6 at 1e-8 rad, far inside the tolerance; their PI alone misses by 1-2 %)."""
    h, angle, n = 1e-3, 0.5, 400
    ctrl, law_name = _shipped(name)
    law, _ = feedback_law(ctrl, law_name, ArmParams(), angle)
    delta = np.zeros(n)
    delta[100:] = 1e-8 * np.random.default_rng(0).standard_normal(n - 100)

    def volts(perturbation):
        ctrl.reset()
        return np.array([float(ctrl.compute(k * h, angle, angle + perturbation[k]))
                         for k in range(n)])

    du = volts(delta) - volts(np.zeros(n))
    want = -ct.forced_response(law, np.arange(n) * h, delta).outputs
    np.testing.assert_allclose(du, want, rtol=0, atol=1e-4 * np.max(np.abs(want)))


def test_a_ring_scheduled_law_says_what_its_linearisation_leaves_out():
    """A law with a ring schedule is linearised with the schedule at 1, and says so; one
    without says nothing of it."""
    notes = {}
    for name in ("ctff-adaptive-ringsafe", "ctff-adaptive-robust"):
        ctrl, law_name = _shipped(name)
        notes[name] = feedback_law(ctrl, law_name, ArmParams(), 0.5)[1]
    assert "ring schedule at 1" in notes["ctff-adaptive-ringsafe"]
    assert "ring" not in notes["ctff-adaptive-robust"]
