"""The neural controller: identification data, plant model, training, checkpoints, run time.

The closed-loop tests use the shipped default checkpoint (no training); the training tests run
tiny configurations. Nothing is written outside tmp_path.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from armsim.params import ArmParams, ParamError, SimConfig
from armsim.plant import Plant
from armsim.reference_model import ReferenceModel
from armsim.references import RandomStepsReference, StepReference
from armsim.training.ann_mrc.data import (
    DatasetError,
    ExcitationConfig,
    collect_dataset,
    dataset_sha256,
    load_dataset,
    save_dataset,
)
from controllers.ann_mrc import (
    DEFAULT_CHECKPOINT,
    CheckpointError,
    NeuralModelReferenceController,
    load_controller,
)
from controllers.ann_mrc.checkpoint import read_checkpoint, save_checkpoint
from controllers.pid import PID

REPO = Path(__file__).resolve().parent.parent
TINY_DATA = ExcitationConfig(n_episodes=3, episode_s=2.0, seed=3)


def _train(argv) -> int:
    from armsim.experiments import cli

    return cli.run([str(a) for a in argv], "train_ann_mrc.py")


# -- identification data -------------------------------------------------------------------
def test_dataset_shapes_and_seeding(tmp_path):
    a = collect_dataset(TINY_DATA)
    b = collect_dataset(TINY_DATA)
    c = collect_dataset(ExcitationConfig(n_episodes=3, episode_s=2.0, seed=4))
    assert a["angle_rad"].shape == a["voltage_v"].shape == a["reference_rad"].shape == (3, 100)
    assert a["payload_kg"].shape == (3,)
    assert np.all((a["payload_kg"] >= 0) & (a["payload_kg"] <= 1))
    assert np.all(np.abs(a["voltage_v"]) <= 24.0)
    assert dataset_sha256(a) == dataset_sha256(b)
    assert dataset_sha256(a) != dataset_sha256(c)
    info = save_dataset(tmp_path / "d.npz", a, TINY_DATA)
    back = load_dataset(tmp_path / "d.npz")
    assert dataset_sha256(back) == dataset_sha256(a)
    manifest = json.loads((tmp_path / "d.json").read_text())
    lo, hi = manifest["dataset"]["angle_range_rad"]
    assert lo == pytest.approx(a["angle_rad"].min()) and hi == pytest.approx(a["angle_rad"].max())
    assert manifest["dataset"]["sha256"] == info["dataset"]["sha256"] == dataset_sha256(a)
    assert manifest["config"]["seed"] == 3


def test_dataset_voltage_is_the_held_command():
    """The recorded angle follows from the held voltage: replaying it open loop reproduces it."""
    from armsim.training.ann_mrc.data import SampledReference
    from controllers.voltage import OpenLoopVoltage

    cfg = ExcitationConfig(n_episodes=2, episode_s=2.0, seed=5, payload_range_kg=(0.5, 0.5))
    d = collect_dataset(cfg)
    ts = cfg.sample_time_s
    profile = [(k * ts, v) for k, v in enumerate(d["voltage_v"][0])]
    sim = Plant(config=SimConfig(duration_s=2.0, control_dt_s=ts))
    tr = sim.run(OpenLoopVoltage(ts, 24.0, profile=profile), SampledReference(np.zeros(100), ts))
    np.testing.assert_allclose(tr.angle_rad[::20], d["angle_rad"][0], atol=1e-9)


def test_bad_excitation_and_dataset(tmp_path):
    with pytest.raises(ParamError, match="payload_range_kg"):
        ExcitationConfig(payload_range_kg=(1.0, 0.0))
    with pytest.raises(ParamError, match="n_episodes"):
        ExcitationConfig(n_episodes=1)
    with pytest.raises(DatasetError, match="not found"):
        load_dataset(tmp_path / "none.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(DatasetError, match="junk.npz"):
        load_dataset(tmp_path / "junk.npz")


# -- plant model ---------------------------------------------------------------------------
def test_short_plant_training_lowers_the_loss():
    from armsim.training.ann_mrc.narx import PlantConfig, train_plant

    data = collect_dataset(ExcitationConfig(n_episodes=4, episode_s=4.0, seed=1))
    cfg = PlantConfig(hidden=8, epochs=6, rollout_epochs=2, rollout_steps=10)
    _, rep = train_plant(data, cfg, seed=0)
    h = rep["history"]
    assert h["train_loss"][5] < 0.7 * h["train_loss"][0]
    assert h["val_loss"][5] < h["val_loss"][0]
    assert h["phase"] == ["one-step"] * 6 + ["free-run"] * 2


@pytest.mark.slow
def test_shipped_plant_model_beats_holding_the_last_angle():
    """On fresh data (a seed the training never saw) the one-step and 2 s free-run errors are
    far below those of holding the last angle."""
    from armsim.training.ann_mrc.narx import PlantConfig, evaluate, plant_from_checkpoint

    meta, arrays, _ = read_checkpoint(DEFAULT_CHECKPOINT)
    plant = plant_from_checkpoint(meta, arrays)
    data = collect_dataset(ExcitationConfig(n_episodes=4, episode_s=10.0, seed=999))
    p = meta["plant"]
    cfg = PlantConfig(hidden=p["hidden"], angle_delays=p["angle_delays"],
                      voltage_delays=p["voltage_delays"])
    ev = evaluate(plant, data, np.arange(4), cfg)
    assert ev["one_step_rmse_rad"] < 0.3 * ev["one_step_hold_rmse_rad"]
    assert ev["free_run_rmse_rad"] < 0.2 * ev["free_run_hold_rmse_rad"]


# -- controller training -------------------------------------------------------------------
def _tiny_train_config(**kw):
    from armsim.training.ann_mrc.train import AnnMrcTrainConfig

    kw.setdefault("epochs", 8)
    return AnnMrcTrainConfig(n_sequences=8, batch_size=8, n_validation=4, sequence_s=1.0, hidden=5,
                       **kw)


def _tiny_plant():
    from armsim.training.ann_mrc.narx import plant_from_checkpoint

    meta, arrays, _ = read_checkpoint(DEFAULT_CHECKPOINT)
    return plant_from_checkpoint(meta, arrays)


def test_short_controller_training_lowers_the_loss_and_is_seeded():
    """The bar is the untrained network itself (epoch 0, on the validation sequences no step
    trains on): a training that does not learn (a stub, a flipped gradient) cannot pass it.
    The same seed gives the same history and weights."""
    from armsim.training.ann_mrc.train import train_controller

    plant = _tiny_plant()
    ctrl, rep = train_controller(plant, _tiny_train_config(seed=7))
    h = rep["history"]
    assert h["train_loss"][-1] < h["train_loss"][0]
    assert rep["best_val_loss"] < h["val_loss"][0]
    again, rep2 = train_controller(plant, _tiny_train_config(seed=7))
    assert rep2["history"] == h
    for k, v in ctrl.arrays().items():
        np.testing.assert_array_equal(v, again.arrays()[k])


def test_tanh_activation_trains():
    from armsim.training.ann_mrc.train import train_controller

    ctrl, rep = train_controller(_tiny_plant(), _tiny_train_config(activation="tanh"))
    assert ctrl.activation == "tanh"
    assert math.isfinite(rep["best_val_loss"])


def test_bad_train_config():
    from armsim.training.ann_mrc.train import AnnMrcTrainConfig

    with pytest.raises(ValueError, match="hidden"):
        AnnMrcTrainConfig(hidden=0)
    with pytest.raises(ValueError, match="activation"):
        AnnMrcTrainConfig(activation="relu")
    with pytest.raises(ValueError, match="payload range"):
        AnnMrcTrainConfig(payload_range_kg=(1.0, 0.5))


# -- run time ------------------------------------------------------------------------------
def test_numpy_inference_equals_torch():
    import torch

    from armsim.training.ann_mrc.net import ControllerNet

    meta, arrays, _ = read_checkpoint(DEFAULT_CHECKPOINT)
    net = ControllerNet.from_checkpoint(meta, arrays)
    ctrl = load_controller()
    rng = np.random.default_rng(0)
    ts = ctrl.sample_time_s
    r_hist, y_hist, u_prev = None, None, 0.0
    for k in range(200):
        r, y = rng.uniform(-1, 1), rng.uniform(-1, 1)
        u = ctrl.compute(k * ts, r, y)
        r_hist = [r, r] if r_hist is None else [r, r_hist[0]]
        y_hist = [y, y] if y_hist is None else [y, y_hist[0]]
        with torch.no_grad():
            ref = float(net(torch.tensor([r_hist + y_hist + [u_prev]], dtype=torch.float64))[0])
        assert u == pytest.approx(ref, abs=1e-6)
        u_prev = u


def test_controller_holds_between_samples():
    """Called every 1 ms or every sample time, the loop is the same."""
    ctrl = load_controller()
    ref = StepReference(0.0, 0.4, 0.3)
    fast = Plant(config=SimConfig(duration_s=2.0)).run(ctrl, ref)
    slow = Plant(config=SimConfig(duration_s=2.0, control_dt_s=ctrl.sample_time_s)).run(ctrl, ref)
    np.testing.assert_allclose(fast.data, slow.data, atol=1e-12)
    v = fast.voltage_v[:400]
    n = round(ctrl.sample_time_s / 1e-3)
    held = v.reshape(-1, n)
    # no current limit in a hold -> the applied voltage is the command, constant over the hold
    assert np.all(np.ptp(held[np.abs(fast.current_a[:400]).reshape(-1, n).max(1) < 9.9], 1)
                  < 1e-12)


def test_default_checkpoint_loads_and_describes():
    ctrl = load_controller()
    assert isinstance(ctrl, NeuralModelReferenceController)
    assert DEFAULT_CHECKPOINT.is_file() and DEFAULT_CHECKPOINT.with_suffix(".npz").is_file()
    assert ctrl.hidden == 15 and ctrl.activation == "sigmoid"
    assert ctrl.reference_model == ReferenceModel()
    d = ctrl.describe()
    assert d["checkpoint"] == str(DEFAULT_CHECKPOINT)
    assert d["checkpoint_meta"]["dataset_sha256"]
    assert d["sample_time_s"] == ctrl.dt_s == 0.02
    json.dumps(d)
    with pytest.raises(CheckpointError, match="sample time"):
        load_controller(dt_s=0.01)
    assert load_controller(voltage_limit_v=12.0).voltage_limit_v == 12.0


def test_default_controller_follows_a_step_in_mujoco():
    """The shipped checkpoint on a 0.5 rad step at 0, 0.5 and 1 kg: closer to the reference
    model (RMS) than the study's PID (P=25, I=17, D=11) on the same step, the study's claim;
    and within a fifth of the step at the end (the study's controller has no integrator, so
    it keeps a payload-dependent offset)."""
    from controllers.pid import PID

    ctrl = load_controller()
    for payload in (0.0, 0.5, 1.0):
        rms = {}
        for name, c in (("ann-mrc", ctrl), ("pid", PID(1e-3, 24.0))):
            sim = Plant(arm=ArmParams(payload_kg=payload), config=SimConfig(duration_s=6.0))
            tr = sim.run(c, StepReference(0.0, 0.5, 0.5))
            y_model = ctrl.reference_model.simulate(tr.reference_rad, 1e-3)
            rms[name] = np.sqrt(np.mean((tr.angle_rad - y_model) ** 2))
            assert abs(tr.angle_rad[-1] - 0.5) < 0.1, (name, payload)
        assert rms["ann-mrc"] < rms["pid"], (payload, rms)


def test_default_controller_beats_pid_against_the_reference_model():
    """The acceptance figure: RandomStepsReference(seed=12345), 20 s, 0.5 kg."""
    sim = Plant(arm=ArmParams(payload_kg=0.5), config=SimConfig(duration_s=20.0))
    ref = RandomStepsReference(seed=12345)
    mse = {}
    for name, ctrl in (("ann", load_controller()), ("pid", PID(1e-3, 24.0))):
        tr = sim.run(ctrl, ref)
        y_model = ReferenceModel().simulate(tr.reference_rad, 1e-3)
        mse[name] = float(np.mean((y_model - tr.angle_rad) ** 2))
    assert mse["ann"] < 0.5 * mse["pid"]


# -- checkpoints ---------------------------------------------------------------------------
def _copy_default(tmp_path: Path) -> Path:
    meta, arrays, _ = read_checkpoint(DEFAULT_CHECKPOINT)
    for k in ("format", "format_version", "weights_file", "weights_sha256"):
        meta.pop(k)
    return save_checkpoint(tmp_path / "ck", arrays, meta)


def test_checkpoint_round_trip(tmp_path):
    path = _copy_default(tmp_path)
    assert path == tmp_path / "ck.json" and (tmp_path / "ck.npz").is_file()
    a, b = load_controller(path), load_controller()
    np.testing.assert_array_equal(a.w1, b.w1)
    for p in (tmp_path / "ck", tmp_path / "ck.npz", str(path)):
        assert load_controller(p).describe()["checkpoint"] == str(path)
    folder = tmp_path / "run"
    folder.mkdir()
    meta, arrays, _ = read_checkpoint(path)
    assert save_checkpoint(folder, arrays, meta) == folder / "controller.json"
    assert load_controller(folder).describe()["checkpoint"] == str(folder / "controller.json")
    assert not list(tmp_path.glob(".*.tmp"))


def _write_meta(path: Path, edit) -> None:
    meta = json.loads(path.read_text())
    edit(meta)
    path.write_text(json.dumps(meta))


def _one_line(exc: pytest.ExceptionInfo, name: str) -> str:
    msg = str(exc.value)
    assert "\n" not in msg and name in msg
    return msg


def test_missing_checkpoint(tmp_path):
    with pytest.raises(CheckpointError) as e:
        load_controller(tmp_path / "nothing.json")
    assert "not found" in _one_line(e, "nothing.json")
    path = _copy_default(tmp_path)
    (tmp_path / "ck.npz").unlink()
    with pytest.raises(CheckpointError) as e:
        load_controller(path)
    assert "weights file not found" in _one_line(e, "ck.npz")


def test_truncated_checkpoint(tmp_path):
    path = _copy_default(tmp_path)
    text = path.read_text()
    path.write_text(text[: len(text) // 2])
    with pytest.raises(CheckpointError) as e:
        load_controller(path)
    assert "bad JSON" in _one_line(e, "ck.json")
    path = _copy_default(tmp_path)
    npz = tmp_path / "ck.npz"
    npz.write_bytes(npz.read_bytes()[:-100])
    with pytest.raises(CheckpointError) as e:
        load_controller(path)
    assert "truncated" in _one_line(e, "ck.npz")


def test_not_a_checkpoint(tmp_path):
    p = tmp_path / "other.json"
    p.write_text(json.dumps({"hello": 1}))
    with pytest.raises(CheckpointError) as e:
        load_controller(p)
    assert "not a checkpoint" in _one_line(e, "other.json")
    p.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    with pytest.raises(CheckpointError) as e:
        load_controller(p)
    _one_line(e, "other.json")


def test_mismatched_architecture(tmp_path):
    path = _copy_default(tmp_path)
    _write_meta(path, lambda m: m["controller"].update(hidden=10))
    with pytest.raises(CheckpointError) as e:
        load_controller(path)
    assert "shape" in _one_line(e, "ck.json")
    path = _copy_default(tmp_path)
    _write_meta(path, lambda m: m["controller"]["delays"].update(reference=3))
    with pytest.raises(CheckpointError) as e:
        load_controller(path)
    assert "shape" in _one_line(e, "ck.json")
    path = _copy_default(tmp_path)
    _write_meta(path, lambda m: m["controller"].update(activation="relu"))
    with pytest.raises(CheckpointError) as e:
        load_controller(path)
    assert "relu" in _one_line(e, "ck.json")
    meta, arrays, _ = read_checkpoint(DEFAULT_CHECKPOINT)
    for k in ("format", "format_version", "weights_file", "weights_sha256"):
        meta.pop(k)
    del arrays["controller.w2"]
    path = save_checkpoint(tmp_path / "ck2", arrays, meta)
    with pytest.raises(CheckpointError) as e:
        load_controller(path)
    assert "controller.w2" in _one_line(e, "ck2.json")


def test_non_finite_weights_are_refused_at_load(tmp_path):
    meta, arrays, _ = read_checkpoint(DEFAULT_CHECKPOINT)
    for k in ("format", "format_version", "weights_file", "weights_sha256"):
        meta.pop(k)
    arrays["controller.w1"] = arrays["controller.w1"].copy()
    arrays["controller.w1"][0, 0] = math.nan
    path = save_checkpoint(tmp_path / "nan", arrays, meta)
    with pytest.raises(CheckpointError) as e:
        load_controller(path)
    assert "NaN" in _one_line(e, "nan.json")


# -- command line --------------------------------------------------------------------------
@pytest.mark.parametrize("argv, word", [
    (["--hidden", "0"], "hidden"),
    (["--payload-range", "1", "0"], "payload"),
    (["--activation", "relu"], "relu"),
    (["--epochs", "x"], "epochs"),
    (["--threads", "0"], "threads"),
])
def test_cli_bad_input_exits_2_with_one_line(argv, word, capsys, tmp_path):
    assert _train([*argv, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and word in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_cli_tiny_end_to_end(tmp_path):
    out = tmp_path / "run"
    rc = _train(["--epochs", "2", "--plant-epochs", "2", "--plant-rollout-epochs", "1",
                   "--episodes", "2", "--sequences", "4", "--batch-size", "4", "--hidden", "4",
                   "--quiet", "--out", str(out), "--seed", "3"])
    assert rc == 0
    for name in ("controller.json", "controller.npz", "dataset.npz", "dataset.json",
                 "losses.json", "losses.png", "training.json"):
        assert (out / name).is_file(), name
    ctrl = load_controller(out)
    assert ctrl.hidden == 4
    losses = json.loads((out / "losses.json").read_text())
    assert len(losses["controller"]["history"]["train_loss"]) == 2
    meta = json.loads((out / "controller.json").read_text())
    assert meta["dataset_sha256"] == json.loads((out / "dataset.json").read_text())[
        "dataset"]["sha256"]
    assert meta["config"]["seed"] == 3 and meta["versions"]["torch"]
