"""The neural-feedforward controller ``ann`` (controllers.ann): its numpy network against
the torch twin it is trained as, batched runs against single runs, the selection gate on
candidates that limit-cycle or kick, training determinism on a tiny budget, the randomised
cases and their loss, and run_arm end to end."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from armsim.evaluate import model_outputs
from armsim.experiments import cli
from armsim.metrics import tracking_metrics
from armsim.params import ArmParams, SensorParams, SimConfig
from armsim.plant import Plant
from armsim.randomization import CaseDistribution, draw
from armsim.reference_model import ReferenceModel
from armsim.references import RandomStepsReference
from armsim.training.cases import tracking_loss
from controllers import registry
from controllers.ann import DEFAULT_CHECKPOINT, from_checkpoint
from controllers.ann.checkpoint import read_checkpoint
from controllers.ann.network import ARRAYS, InverseDynamicsNet, features, shapes
from controllers.pid2dof import PID2DOF

TINY = ["--ident-cases", "4", "--tuning-cases", "1", "--case-duration", "6", "--gate-hold",
        "2", "--popsize", "2", "--generations", "1", "--epochs", "30", "--lbfgs", "10",
        "--train-samples", "3000", "--gate-seeds", "--no-check", "--quiet"]


def _random_arrays(hidden: int = 5, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    a = {k: rng.normal(size=s) for k, s in shapes(hidden).items()}
    a["sd"] = np.abs(a["sd"]) + 0.5
    a["vscale"] = np.array(2.5)
    return a


def _states(n: int = 200, seed: int = 1):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-1, 1, n), rng.normal(0, 1, n), rng.normal(0, 5, n),
            rng.uniform(0.5, 2.5, n), rng.uniform(0.8, 1.5, n), rng.uniform(0, 1.5, n))


def test_numpy_network_equals_its_torch_twin():
    torch = pytest.importorskip("torch")
    from armsim.training.ann import torch_forward

    for arrays in (_random_arrays(), read_checkpoint(DEFAULT_CHECKPOINT)[1].arrays):
        net = InverseDynamicsNet(arrays)
        th, w, acc, fs, rs, p = _states()
        z = features(th, w, acc, fs, rs)
        x = torch.as_tensor((z - arrays["mu"]) / arrays["sd"])
        params = [torch.as_tensor(np.asarray(arrays[k], float)) for k in ARRAYS[3:]]
        want = torch_forward(params, x, torch.as_tensor(p)).numpy() * float(arrays["vscale"])
        assert np.max(np.abs(net.voltage(z, p) - want)) < 1e-9
        f0, f1 = net.parts(z)
        g0, g1 = net.parts_unfolded(z)
        assert np.max(np.abs(f0 - g0)) < 1e-9 and np.max(np.abs(f1 - g1)) < 1e-9


def test_network_refuses_bad_arrays():
    a = _random_arrays()
    with pytest.raises(ValueError, match="lack"):
        InverseDynamicsNet({k: v for k, v in a.items() if k != "w1"})
    with pytest.raises(ValueError, match="shape"):
        InverseDynamicsNet({**a, "w0": a["w0"][:, :3]})
    with pytest.raises(ValueError, match="NaN"):
        InverseDynamicsNet({**a, "a1": np.full_like(a["a1"], np.nan)})


def test_batched_arms_equal_single_runs():
    """Arm k of a batch (arrays) is the one-arm run (floats) of its settings, to 1e-9."""
    arms = [ArmParams(payload_kg=p, coulomb_friction_nm=f) for p, f in
            ((0.0, 0.18), (1.2, 0.36), (1.5, 0.18))]
    sensors = [SensorParams(), SensorParams(noise_std_rad=1e-3), SensorParams()]
    cfg = SimConfig(duration_s=3.0)
    ref = RandomStepsReference(seed=7, min_hold_s=0.5, max_hold_s=1.0)
    events = [(1.2, np.array([0.5, 0.0, 1.5]))]
    batch = Plant(arms, sensor=sensors, config=cfg, seeds=[3, 4, 5])
    tr = batch.run(from_checkpoint(1e-3, 24.0, n_arms=3), ref, payload_events=events)
    for k in range(3):
        one = Plant(arms[k], sensor=sensors[k], config=cfg, seeds=[3 + k])
        single = one.run(from_checkpoint(1e-3, 24.0), ref,
                         payload_events=[(1.2, float(events[0][1][k]))])
        assert np.max(np.abs(single.angle_rad - tr.arm(k).angle_rad)) < 1e-9
        assert np.max(np.abs(single.voltage_v - tr.arm(k).voltage_v)) < 1e-9


def test_control_period_must_be_the_tuned_one():
    from controllers.ann import CheckpointError

    with pytest.raises(CheckpointError, match="tuned at a control period of 0.001 s"):
        from_checkpoint(2e-3, 24.0)


class _Wobble:
    """A 2-DOF PID plus a 4 Hz, 3 V sine: a sustained oscillation in every hold."""

    def __init__(self, n: int) -> None:
        self.pid = PID2DOF(1e-3, 24.0, kp=200.0, ki=400.0, kd=0.0, kff_vel=1.4, n_arms=n)

    def reset(self) -> None:
        self.pid.reset()

    def compute(self, t, r, y):
        return self.pid.compute(t, r, y) + 3.0 * np.sin(2 * np.pi * 4.0 * t)


class _Kicker(_Wobble):
    """The same PID, pushing 12 V the wrong way for 40 ms after every reference step."""

    def reset(self) -> None:
        super().reset()
        self.r_prev, self.until, self.sign = None, -1.0, 0.0

    def compute(self, t, r, y):
        u = self.pid.compute(t, r, y)
        if self.r_prev is not None and np.any(r != self.r_prev):
            self.until, self.sign = t + 0.04, -np.sign(r - self.r_prev)
        self.r_prev = np.copy(r)
        return u + (12.0 * self.sign if t < self.until else 0.0)


def _smooth(n: int):
    """A controller the gate never selected and that neither cycles nor kicks: the 2-DOF PID
    with the model's feedforward (0 cycles and sub-mrad kicks on the scoreboard)."""
    return PID2DOF(1e-3, 24.0, kp=200.0, ki=400.0, kd=0.0, kff_vel=1.4, kff_acc=0.012,
                   n_arms=n)


def test_gate_rejects_a_limit_cycle_and_a_kick_and_passes_a_smooth_controller():
    from armsim.training.population import gate

    wobble = gate(_Wobble, hold_s=3.0)
    assert not wobble["pass"] and wobble["limit_cycles"] > 0
    kick = gate(_Kicker, hold_s=3.0)
    assert not kick["pass"] and kick["worst_kick_rad"] > 1e-3
    ok = gate(_smooth, hold_s=3.0)
    assert ok["pass"] and ok["limit_cycles"] == 0 and ok["worst_kick_rad"] <= 1e-3


def test_random_step_gate_rejects_a_limit_cycle_and_refuses_test_seeds(tmp_path):
    from armsim.training.population import (
        GATE_FRICTION,
        GATE_PAYLOADS_KG,
        GATE_RESISTANCE,
        random_gate,
    )

    n = len(GATE_FRICTION) * len(GATE_RESISTANCE) * len(GATE_PAYLOADS_KG)
    wobble = random_gate(_Wobble, seeds=(2003,))
    assert not wobble["pass"] and wobble["limit_cycles"] > 0 and len(wobble["cases"]) == n
    ok = random_gate(_smooth, seeds=(2003,))
    assert ok["pass"] and ok["limit_cycles"] == 0
    code = cli.run(["--gate-seeds", "2000", "901", "--out", str(tmp_path / "x.json")],
                   "train_ann.py")
    assert code == 2 and not (tmp_path / "x.json").exists()


@pytest.mark.slow
def test_training_is_deterministic_on_a_tiny_budget(tmp_path, monkeypatch):
    blobs = []
    for name in ("a", "b"):
        d = tmp_path / name
        d.mkdir()
        monkeypatch.chdir(d)
        assert cli.run([*TINY, "--out", "ck.json"], "train_ann.py") == 0
        blobs.append(((d / "ck.json").read_bytes(), (d / "ck.npz").read_bytes()))
        run = next((d / "runs").iterdir())  # the run folder: progress.log, training.json
        assert {p.name for p in run.iterdir()} == {"progress.log", "training.json"}
    assert blobs[0] == blobs[1]
    meta = json.loads(blobs[0][0])
    assert meta["command"].startswith("python scripts/train_ann.py --ident-cases 4")
    assert "--quiet" not in meta["command"] and meta["gate"][-1]["pass"]


def test_random_cases_are_seeded_and_scaled():
    dist = CaseDistribution(n_cases=6, duration_s=6.0, seed=3)
    a, b = draw(dist), draw(dist)
    assert np.array_equal(a.references, b.references) and a.labels == b.labels
    assert not np.array_equal(a.references, draw(replace(dist, seed=4)).references)
    for arm, motor, f, r in zip(a.arms, a.motors, a.column("friction_factor"),
                                a.column("resistance_factor"), strict=True):
        assert arm.coulomb_friction_nm == pytest.approx(0.18 * f)
        assert motor.resistance_ohm == pytest.approx(0.299 * r)
        assert 0.5 <= f <= 2.5 and 0.8 <= r <= 1.5
    assert all(0 <= s <= 5e-3 for s in a.column("noise_std_rad"))
    for sw in (lab["switches"] for lab in a.labels):  # in range, away from the ends
        assert all(0 <= p <= 1.5 for _, p in sw)
        assert all(2.0 <= t <= 4.0 for t, _ in sw[1:])


def test_loss_parts_are_the_scoreboards_metrics():
    dist = CaseDistribution(n_cases=3, duration_s=6.0, seed=5, hold_s=(1.0, 2.0))
    cases = draw(dist)
    plant = cases.plant(islands=True)
    tr = cases.run(plant, PID2DOF(1e-3, 24.0, kp=150.0, ki=300.0, kd=0.0, n_arms=3))
    dt = cases.config.physics_dt_s
    y_model = model_outputs(cases, ReferenceModel())
    parts = tracking_loss(cases, tr, y_model)
    for k in range(3):
        a = tr.arm(k)
        ym = ReferenceModel().simulate(a.reference_rad, dt, y0=0.0)
        assert np.array_equal(ym, y_model[:, k])  # one recursion: the batch is the single run
        m = tracking_metrics(a.time_s, a.reference_rad, a.angle_rad, a.voltage_v,
                             a.current_a, ym)
        for key in ("ReferenceModelMSE", "HoldOffset", "PeakCurrent"):
            assert parts[key][k] == pytest.approx(m[key], rel=1e-12)
    assert np.all(np.isfinite(parts["loss"]))


def test_registered_names_and_checkpoint_routing(tmp_path):
    from controllers.ann.checkpoint import FORMAT
    from controllers.ann_mrc import DEFAULT_CHECKPOINT as STUDY
    from controllers.ann_mrc.checkpoint import FORMAT as STUDY_FORMAT

    assert registry.spec("ann").entry_point == "controllers.ann:from_checkpoint"
    assert registry.spec("ann-mrc").entry_point == "controllers.ann_mrc:from_checkpoint"
    assert registry.spec("ann").checkpoint_format == FORMAT
    assert registry.spec("ann-mrc").checkpoint_format == STUDY_FORMAT
    assert registry.reads_checkpoint("ann", DEFAULT_CHECKPOINT)
    assert not registry.reads_checkpoint("ann-mrc", DEFAULT_CHECKPOINT)
    assert registry.reads_checkpoint("ann-mrc", STUDY)
    assert not registry.reads_checkpoint("ann", STUDY)
    bogus = tmp_path / "x.json"
    bogus.write_text("{")
    assert registry.reads_checkpoint("ann", bogus) and registry.reads_checkpoint("ann-mrc", bogus)
    assert not registry.reads_checkpoint("pid", DEFAULT_CHECKPOINT)


def test_run_arm_runs_the_new_controller_end_to_end(tmp_path):
    out = tmp_path / "run"
    assert cli.run(["--controller", "ann", "--payload", "0.5", "--duration", "3",
                    "--no-video", "--out", str(out)], "run_arm.py") == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["ReferenceModelMSE"] < 1e-6 and metrics["WrongWayKick"] < 1e-3
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["controller"]["name"] == "ann"
    assert manifest["controller"]["checkpoint"].endswith("ann/checkpoints/default.json")
