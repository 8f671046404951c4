"""``neural-fly`` (controllers.neural_fly): the measured-state filter against its closed form,
the composite law's invariants (P symmetric positive definite, the projection, adaptation off
keeps the prior), the measured residual small on the exact plant and large on a wrong one, one
arm against a batch, bad checkpoints, and training determinism on a tiny budget."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace

import numpy as np
import pytest

from armsim.experiments import cli
from armsim.params import ArmParams, SensorParams, SimConfig
from armsim.plant import Plant
from armsim.reference_model import ReferenceModel
from armsim.references import RandomStepsReference
from armsim.training import neural_fly as nf
from controllers import registry
from controllers.neural_fly import DEFAULT_CHECKPOINT, CheckpointError, from_checkpoint
from controllers.neural_fly.checkpoint import FORMAT, read_checkpoint, save_checkpoint
from controllers.neural_fly.policy import N_INPUTS, Features, NeuralFlyController, StateFilter

H = 1e-3
TINY = ["--steps", "3", "--conditions", "2", "--no-check", "--quiet"]


def _inputs(n: int, seed: int = 3):
    """A reference and noisy readings that wander about the model's output (no plant)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * H
    r = RandomStepsReference(seed=seed, min_hold_s=0.3, max_hold_s=0.6).sample(t)
    y = ReferenceModel().simulate(r, H, y0=0.0) + 0.01 * np.sin(7 * t) + rng.normal(0, 1e-3, n)
    return r, y


def _shipped(n_arms: int = 1, **law) -> NeuralFlyController:
    meta, features, a0, _ = read_checkpoint(DEFAULT_CHECKPOINT)
    return NeuralFlyController(features, a0, {**meta["law"], **law}, meta["feedback"], H, 24.0,
                               n_arms)


def test_state_filter_follows_a_ramp_with_the_critically_damped_lag():
    """Through w^2 / (s + w)^2 a ramp c t comes out c (t - 2 / w) once settled, with speed c
    and no acceleration; each step returns the state a sample on with the input held over it,
    which puts the output half a sample ahead, + c h / 2 (the exact discretisation: to
    rounding)."""
    f = StateFilter(4.0, H, 1)
    w, c = 2 * math.pi * 4.0, 0.3
    for k in range(3000):
        x, v, a = f.step(np.array([c * k * H]))
    t = 2999 * H
    assert x[0] == pytest.approx(c * (t - 2 / w + H / 2), abs=1e-9)
    # the held staircase ripples the speed at the samples by about c (w h)^2 / 12
    assert v[0] == pytest.approx(c, abs=c * (w * H) ** 2 / 6)
    assert abs(a[0]) < 1e-9  # the step's mean: no ripple


def test_gain_matrix_stays_positive_definite_and_the_projection_holds():
    ctrl = _shipped(radius=0.05)
    r, y = _inputs(4000)
    low, dist = np.inf, 0.0
    for k in range(r.size):
        u = ctrl.compute(k * H, r[k], y[k])
        assert abs(u) <= 24.0
        p = ctrl.gain_matrix[0]
        assert np.array_equal(p, p.T)
        low = min(low, np.linalg.eigvalsh(p).min())
        dist = max(dist, np.linalg.norm(ctrl.weights - ctrl.theta0))
    assert low > 0
    assert 0.02 < dist <= 0.05 * (1 + 1e-12)  # it moved, and no further than the radius


def test_adaptation_off_keeps_the_prior():
    ctrl = from_checkpoint(H, 24.0, adapt=False)
    r, y = _inputs(1500)
    for k in range(r.size):
        ctrl.compute(k * H, r[k], y[k])
    assert np.array_equal(ctrl.weights, ctrl.theta0)


def test_ctff_adds_the_added_feedforward_and_reports_what_it_applied():
    """The row neural-fly writes its learned residual into: ctff-adaptive's voltage moves by
    exactly that (no plant in the loop, no saturation), and its feedforward row says so."""
    from controllers import ctff

    r, y = _inputs(800)
    plain, added = ctff.AdaptiveComputedTorque(H, 24.0), ctff.AdaptiveComputedTorque(H, 24.0)
    for k in range(r.size):
        added.state[ctff.FF_ADDED] = 0.125
        u0, u1 = plain.compute(k * H, r[k], y[k]), added.compute(k * H, r[k], y[k])
        assert abs(u1) < 24.0 and u1 - u0 == pytest.approx(0.125, abs=1e-12)
        assert added.state[ctff.FF_VOLTS, 0] - plain.state[ctff.FF_VOLTS, 0] == \
            pytest.approx(0.125, abs=1e-12)
    assert 0.0 < plain.state[ctff.NOISE_FACTOR, 0] < 1.0  # the noise schedule's factor


def test_batched_arms_equal_single_runs():
    r, y = _inputs(1200)
    r2, y2 = _inputs(1200, seed=5)
    both = _shipped(2)
    one, two = _shipped(), _shipped()
    for k in range(r.size):
        ub = both.compute(k * H, np.array([r[k], r2[k]]), np.array([y[k], y2[k]]))
        assert ub[0] == pytest.approx(one.compute(k * H, r[k], y[k]), rel=1e-12, abs=1e-12)
        assert ub[1] == pytest.approx(two.compute(k * H, r2[k], y2[k]), rel=1e-12, abs=1e-12)
    assert np.allclose(both.weights[:, 1], two.weights, rtol=1e-10, atol=1e-12)


def test_a_batch_row_of_the_features_is_that_row_alone_bit_for_bit():
    """The features of arm k in a board-sized batch are those of arm k alone, to the bit: no
    row's sums depend on the batch (a BLAS matrix product blocks a 516-row batch its own way
    and, threaded, by the machine's cores, which changed the board's last bits)."""
    feats = read_checkpoint(DEFAULT_CHECKPOINT)[1]
    rng = np.random.default_rng(0)
    z, known = rng.normal(size=(516, N_INPUTS)), rng.normal(size=(516, 2))
    batch = feats(z, known)
    for k in (0, 3, 257, 515):
        assert np.array_equal(batch[k], feats(z[k:k + 1], known[k:k + 1])[0])


def _residual_rms(arm: ArmParams) -> float:
    """The speed-gated RMS of the measured residual over 6 s of random steps, learned part
    off (what training records)."""
    config = SimConfig(duration_s=6.0)
    plant = Plant(arm, sensor=SensorParams(), config=config)
    ctrl = nf._probe(nf.PlantDescription(), nf.PlantDescription().feedback(), nf.DEFAULT_LAW,
                     1, H, 24.0)
    ctrl.record = []
    plant.run(ctrl, RandomStepsReference(seed=4321, min_hold_s=1.0, max_hold_s=2.0))
    rec = np.concatenate(ctrl.record[500:])
    return float(np.sqrt(np.sum(rec[:, 4] * rec[:, 3] ** 2) / np.sum(rec[:, 4])))


@pytest.mark.slow
def test_measured_residual_is_small_on_the_model_and_large_off_it():
    """On the datasheet plant at the model's payload the residual is the filter's own error
    (under 15 mV); with 1.5 kg more and friction x2 it is what the model misses (10x that)."""
    exact = _residual_rms(ArmParams())
    wrong = _residual_rms(replace(ArmParams(), payload_kg=2.0, coulomb_friction_nm=0.36))
    assert exact < 0.015
    assert wrong > 10 * exact


@dataclass(frozen=True)
class _TinySelection(nf.NeuralFlyTrainConfig):
    """The training's config with a selection of two candidates (of the default's nine)."""

    tracking_gains: tuple[float, ...] = (1.0,)
    r0s: tuple[float, ...] = (0.005, 0.02)


@pytest.mark.slow
def test_training_is_deterministic_on_a_tiny_budget(tmp_path, monkeypatch):
    """Two tiny trainings (3 DAIML steps, 2 conditions, the law chosen of two candidates)
    write the same weights and law."""
    monkeypatch.setattr(nf, "NeuralFlyTrainConfig", _TinySelection)
    blobs = []
    for name in ("a", "b"):
        d = tmp_path / name
        d.mkdir()
        monkeypatch.chdir(d)
        assert cli.run([*TINY, "--out", "ck.json"], "train_neural_fly.py") == 0
        blobs.append(((d / "ck.json").read_bytes(), (d / "ck.npz").read_bytes()))
    assert blobs[0][1] == blobs[1][1]
    metas = [json.loads(b[0]) for b in blobs]
    for m in metas:
        m.pop("created_utc", None)
    assert metas[0]["weights_sha256"] == metas[1]["weights_sha256"]
    assert metas[0]["law"] == metas[1]["law"] and metas[0]["law"]["r0_v2_s"] in (0.005, 0.02)
    assert metas[0]["command"].startswith("python scripts/train_neural_fly.py --steps 3")
    ctrl = from_checkpoint(H, 24.0, str(tmp_path / "a" / "ck.json"))
    assert abs(ctrl.compute(0.0, 0.1, 0.0)) <= 24.0


def _rewrite(path, **changes):
    meta = json.loads(path.read_text())
    meta.update(changes)
    path.write_text(json.dumps(meta))


def _copy(tmp_path, name: str):
    meta, features, a0, _ = read_checkpoint(DEFAULT_CHECKPOINT)
    (tmp_path / name).mkdir()
    return save_checkpoint(tmp_path / name / "ck.json", features, a0, meta["law"],
                           meta["feedback"], ArmParams(), nf.PlantDescription().motor, H, {})


def test_bad_checkpoints_are_refused_in_one_line(tmp_path):
    good = _copy(tmp_path, "good")
    with pytest.raises(CheckpointError, match="control period of 0.001 s"):
        from_checkpoint(2e-3, 24.0, str(good))
    meta = json.loads(good.read_text())
    cases = {
        "format": ({"format": "armsim-ann-ff-controller"}, "format"),
        "law": ({"law": {**meta["law"], "r0_v2_s": -1.0}}, "r0_v2_s must be a number"),
        "missing": ({"law": {k: v for k, v in meta["law"].items() if k != "p0"}}, "needs p0"),
        "features": ({"features": {"layers": 9}}, "features"),
        "model": ({"model": {"arm": {"link_length_m": -1.0}, "motor": {}}}, "bad model"),
    }
    for name, (change, message) in cases.items():
        p = _copy(tmp_path, name)
        _rewrite(p, **change)
        with pytest.raises(CheckpointError, match=message):
            read_checkpoint(p)
    with pytest.raises(ValueError, match="a0 must be"):
        NeuralFlyController(Features([(np.zeros((N_INPUTS, 2)), np.zeros(2))]), np.zeros(3),
                            meta["law"], meta["feedback"], H, 24.0)
    with pytest.raises(registry.RegistryError, match="adapt"):
        registry.make_controller("neural-fly", H, 24.0, 1, {"adapt": "no"})


def test_training_refuses_another_plant_in_one_line(tmp_path, capsys):
    """It trains for the datasheet arm only; --plant xl330 is refused before anything runs."""
    code = cli.run([*TINY, "--plant", "xl330", "--out", str(tmp_path / "ck.json")],
                   "train_neural_fly.py")
    err = capsys.readouterr().err.strip()
    assert code == 2 and "re40 only" in err and len(err.splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_registered_and_routed():
    assert registry.spec("neural-fly").checkpoint_format == FORMAT
    assert registry.reads_checkpoint("neural-fly", DEFAULT_CHECKPOINT)
    assert not registry.reads_checkpoint("ann-adaptive", DEFAULT_CHECKPOINT)
    c = registry.make_controller("neural-fly", H, 24.0)
    d = c.describe()
    assert d["adapt"] is True and d["basis_size"] == c.theta0.size
    assert d["gamma_i_kg_per_v2_s"] == 0.0  # the model's own estimates are off


def test_analyze_linearises_it_as_its_pi():
    """At a hold both speed gates are shut and a is frozen: the loop is ctff's PI with the
    same gains (the model's own rates are off), so the margins are that PI's."""
    import control as ct

    from armsim.experiments.margins import feedback_law
    from controllers.ctff import ComputedTorque

    c = registry.make_controller("neural-fly", H, 24.0)
    mine, what = feedback_law(c, "neural-fly", ArmParams(), 0.3)
    pi, _ = feedback_law(ComputedTorque(H, 24.0, kp=float(c.kp), ki=float(c.ki)), "ctff",
                         ArmParams(), 0.3)
    assert "frozen" in what
    w = np.array([0.1, 10.0, 300.0])
    assert np.allclose(ct.frequency_response(mine, w).frdata,
                       ct.frequency_response(pi, w).frdata, rtol=1e-12)


@pytest.mark.slow
def test_coefficients_stay_bounded_through_payload_switches_and_noise():
    """A shorter version of the 10-minute safety run (armsim eval adaptation --controller
    neural-fly): 40 s, a new payload every 5 s, 5e-3 rad of noise. The coefficients stay well
    inside the projection's ball and the arm keeps following."""
    from armsim.experiments.adaptation import SwitchingRun, weights_run

    result = weights_run(from_checkpoint(H, 24.0), SwitchingRun(duration_s=40.0))
    s, d = result["summary"], result["distance"]
    assert s["switches"] == 7 and s["projection_active_fraction"] == 0.0
    assert s["max_distance"] < 0.25 * s["radius_v"]
    assert np.all(np.isfinite(d)) and d.max() == s["max_distance"]
    assert s["model_error_rms_rad"] < 3e-3
