"""The adaptive neural controller ``ann-adaptive`` (controllers.ann_adaptive): its compiled law
against the formula written out in numpy (the network term by term, the basis, the PI, the
payload and weight laws, the projection), adaptation off against ``ann`` to the bit, the
weights bounded over a switching run with noise, one arm against a batch, training
determinism on a tiny budget, and bad checkpoints."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from armsim.experiments import cli
from armsim.params import ArmParams, SensorParams, SimConfig
from armsim.plant import Plant
from armsim.reference_model import ReferenceModel
from armsim.references import RandomStepsReference
from controllers import registry
from controllers.ann import DEFAULT_CHECKPOINT as ANN_CHECKPOINT
from controllers.ann.checkpoint import read_checkpoint as read_ann
from controllers.ann.network import features
from controllers.ann_adaptive import DEFAULT_CHECKPOINT, CheckpointError, from_checkpoint
from controllers.ann_adaptive.checkpoint import FORMAT, read_checkpoint, save_checkpoint
from controllers.ann_adaptive.policy import ADAPTIVE_FIXED, basis_size
from controllers.prefilter import ModelPrefilter

H = 1e-3
TINY = ["--ident-cases", "2", "--tuning-cases", "1", "--case-duration", "6", "--gate-hold",
        "2", "--popsize", "2", "--generations", "1", "--gate-seeds", "--no-check", "--quiet"]
RATES = {"gamma_theta": 6.0, "integral_share": 0.4, "leak_per_s": 0.05, "noise_exponent": 1.5,
         "gamma_i_moving": 60.0, "gamma_e_adaptive": 40.0}


def _checkpoint(tmp_path, radius_v: float = 3.0, seed: int = 0, **rates):
    """A checkpoint of ann's shipped network and scalars with a random prior."""
    meta, net, _ = read_ann(ANN_CHECKPOINT)
    theta0 = np.random.default_rng(seed).normal(0.0, 0.05, basis_size(net.hidden))
    adaptive = {**RATES, **rates, **ADAPTIVE_FIXED, "radius_v": radius_v}
    return save_checkpoint(tmp_path / f"ck{seed}.json", net.arrays, theta0, meta["scalars"],
                           adaptive, H, ReferenceModel(), {"command": "test"})


class Formula:
    """The law of controllers/ann_adaptive/policy.py written out for one arm in numpy floats,
    with the network evaluated term by term from its stored (unfolded) arrays."""

    def __init__(self, path) -> None:
        meta, net, self.theta0, _ = read_checkpoint(path)
        self.a, self.s, self.ad = net.arrays, meta["scalars"], meta["adaptive"]
        self.pf = ModelPrefilter(ReferenceModel(), H)
        self.theta, self.integral, self.p_hat = self.theta0.copy(), 0.0, 0.75
        self.s2, self.y1, self.y2 = 0.0, None, None

    def hidden(self, z):
        x = (z - self.a["mu"]) / self.a["sd"]
        return np.concatenate([np.tanh(self.a[f"w{j}"] @ x + self.a[f"b{j}"]) for j in "01"])

    def step(self, r, y):
        x0, x1 = self.pf.advance(r, y)
        ym, vm = self.pf.output(x0, x1), self.pf.velocity(x0, x1)
        am = (self.pf.next_velocity() - vm) / H
        if self.y1 is None:
            self.y1 = self.y2 = y
        d2 = y - 2 * self.y1 + self.y2
        self.y2, self.y1 = self.y1, y
        self.s2 += (1 - math.exp(-H / self.s["noise_tau_s"])) * (d2 * d2 / 6 - self.s2)
        g = 1 / (1 + math.sqrt(self.s2) / self.s["sigma0_rad"])
        kp, ki = self.s["kp"] * g, self.s["ki"] * g ** self.s["ki_exponent"]
        z = features(ym, vm, am)[0]
        x = (z - self.a["mu"]) / self.a["sd"]
        f = [float(self.a["vscale"] * (np.tanh(self.a[f"w{j}"] @ x + self.a[f"b{j}"])
                                       @ self.a[f"a{j}"] + x @ self.a[f"l{j}"]
                                       + self.a[f"c{j}"])) for j in "01"]
        sv = math.tanh(vm / self.ad["sign_speed_rad_s"])
        h = np.append(self.hidden(z), 1.0)
        phi = np.concatenate([h * (1 + sv) / 2, h * (1 - sv) / 2])
        e = ym - y
        inc = ki * e * H
        u = f[0] + self.p_hat * f[1] + self.theta @ phi + kp * e + self.integral + inc
        if not (abs(u) > 24.0 and inc * u > 0):
            self.integral += inc
        self.p_hat = min(max(self.p_hat + H * f[1] * (
            self.ad["gamma_i_moving"] * abs(sv) * self.integral
            + self.ad["gamma_e_adaptive"] * kp * e), 0.0), self.ad["payload_max_adaptive_kg"])
        rate = self.ad["gamma_theta"] * g ** self.ad["noise_exponent"] / (1 + phi @ phi) \
            * math.tanh(abs(vm) / self.ad["adapt_speed_rad_s"])
        d = self.theta - self.theta0
        d = d + H * rate * (kp * e + self.ad["integral_share"] * abs(sv) * self.integral) * phi \
            - H * self.ad["leak_per_s"] * d
        norm = np.linalg.norm(d)
        if norm > self.ad["radius_v"]:
            d *= self.ad["radius_v"] / norm
        self.theta = self.theta0 + d
        return min(max(u, -24.0), 24.0)


def _inputs(n: int, seed: int = 3):
    """A reference and readings that wander about it (0.2 rad off for a while: the output
    saturates), with noise: what the law sees, no plant needed."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * H
    r = RandomStepsReference(seed=seed, min_hold_s=0.3, max_hold_s=0.6).sample(t)
    y = ReferenceModel().simulate(r, H, y0=0.0) + 0.01 * np.sin(7 * t) + rng.normal(0, 1e-3, n)
    y[n // 2:n // 2 + 50] += 0.2
    return r, y


@pytest.mark.parametrize("radius", [3.0, 0.02])
def test_compiled_law_is_the_formula(tmp_path, radius):
    """Voltages and weights of the compiled law equal the formula at every sample (the
    small radius keeps the projection active)."""
    path = _checkpoint(tmp_path, radius_v=radius)
    ctrl, ref = from_checkpoint(H, 24.0, str(path)), Formula(path)
    r, y = _inputs(3000)
    active = 0
    for k in range(r.size):
        u = ctrl.compute(k * H, float(r[k]), float(y[k]))
        assert u == pytest.approx(ref.step(float(r[k]), float(y[k])), abs=1e-9)
        assert np.max(np.abs(ctrl.weights - ref.theta)) < 1e-9
        active += np.linalg.norm(ctrl.weights - ctrl.theta0) > radius * (1 - 1e-9)
    assert ctrl.payload_estimate_kg == pytest.approx(ref.p_hat, abs=1e-9)
    assert (active > 100) == (radius < 1.0)  # the small ball is reached, the large one not
    assert np.linalg.norm(ctrl.weights - ctrl.theta0) <= radius * (1 + 1e-12)


def test_basis_is_the_hidden_layer_split_by_the_speed_sign():
    ctrl = from_checkpoint(H, 24.0)
    a = ctrl.net.arrays
    rng = np.random.default_rng(2)
    th, v, acc = rng.uniform(-1, 1, 50), rng.normal(0, 0.3, 50), rng.normal(0, 5, 50)
    v[:5] = 0.0
    phi = ctrl.basis(th, v, acc)
    x = (features(th, v, acc) - a["mu"]) / a["sd"]
    h = np.hstack([np.tanh(x @ a["w0"].T + a["b0"]), np.tanh(x @ a["w1"].T + a["b1"]),
                   np.ones((50, 1))])
    s = np.tanh(v / ctrl.adaptive["sign_speed_rad_s"])[:, None]
    assert np.max(np.abs(phi - np.hstack([h * (1 + s) / 2, h * (1 - s) / 2]))) < 1e-12
    assert np.allclose(phi[:5, :h.shape[1]], phi[:5, h.shape[1]:])  # at rest: halves alike


def _run(name: str, options: dict, n: int = 4, duration: float = 4.0):
    arms = [ArmParams(payload_kg=p) for p in (0.0, 0.7, 1.5, 2.0)[:n]]
    sensors = [SensorParams(noise_std_rad=s) for s in (0.0, 1e-3, 0.0, 5e-3)[:n]]
    plant = Plant(arms, sensor=sensors, config=SimConfig(duration_s=duration),
                  seeds=list(range(1, n + 1)))
    refs = [RandomStepsReference(seed=s, min_hold_s=0.5, max_hold_s=1.0) for s in range(n)]
    return plant.run(registry.make_controller(name, H, 24.0, n, options), refs,
                     payload_events=[(2.0, np.array([1.0, 0.0, 2.0, 0.3])[:n])])


def test_adaptation_off_is_ann_to_the_bit():
    """adapt=false: the shipped checkpoint runs ann's law on ann's network and scalars."""
    meta, net, _, _ = read_checkpoint(DEFAULT_CHECKPOINT)
    ann_meta, ann_net, _ = read_ann(ANN_CHECKPOINT)
    assert meta["scalars"] == ann_meta["scalars"]
    assert all(np.array_equal(net.arrays[k], ann_net.arrays[k]) for k in net.arrays)
    off, ann = _run("ann-adaptive", {"adapt": False}), _run("ann", {})
    for c in ("voltage_v", "angle_rad", "current_a"):
        assert np.array_equal(off.columns[c], ann.columns[c]), c
    on = _run("ann-adaptive", {})
    assert not np.array_equal(on.columns["voltage_v"], ann.columns["voltage_v"])


def test_batched_arms_equal_single_runs():
    """Arm k of a batch is the one-arm run of its settings, to 1e-9."""
    batch = _run("ann-adaptive", {}, n=3, duration=3.0)
    for k in range(3):
        arm = ArmParams(payload_kg=(0.0, 0.7, 1.5)[k])
        one = Plant(arm, sensor=SensorParams(noise_std_rad=(0.0, 1e-3, 0.0)[k]),
                    config=SimConfig(duration_s=3.0), seeds=[k + 1])
        single = one.run(from_checkpoint(H, 24.0), RandomStepsReference(
            seed=k, min_hold_s=0.5, max_hold_s=1.0), payload_events=[(2.0, (1.0, 0.0, 2.0)[k])])
        assert np.max(np.abs(single.voltage_v - batch.arm(k).voltage_v)) < 1e-9


def test_weights_stay_bounded_through_payload_switches_and_noise():
    """A shorter version of the 10-minute safety run (armsim eval adaptation): 60 s, a new
    payload every 5 s, 5e-3 rad of noise. The weights never reach the projection's ball (the
    leakage alone holds them) and the arm keeps following. (Whether their envelope levels off
    needs several leakage time constants, 1 / sigma = 39 s: the 10-minute run's per-minute
    maxima, docs/adaptive.md.)"""
    from armsim.experiments.adaptation import SwitchingRun, weights_run

    run = SwitchingRun(duration_s=60.0)
    result = weights_run(from_checkpoint(H, 24.0), run)
    s, d = result["summary"], result["distance"]
    assert s["switches"] == 11 and s["projection_active_fraction"] == 0.0
    assert s["max_distance"] < 0.5 * s["radius_v"]
    assert np.all(np.isfinite(d)) and d.max() == s["max_distance"]
    assert s["model_error_rms_rad"] < 2e-3


@pytest.mark.slow
def test_training_is_deterministic_on_a_tiny_budget(tmp_path, monkeypatch):
    blobs = []
    for name in ("a", "b"):
        d = tmp_path / name
        d.mkdir()
        monkeypatch.chdir(d)
        assert cli.run([*TINY, "--out", "ck.json"], "train_ann_adaptive.py") == 0
        blobs.append(((d / "ck.json").read_bytes(), (d / "ck.npz").read_bytes()))
        run = next((d / "runs").iterdir())
        assert {p.name for p in run.iterdir()} == {"progress.log", "training.json"}
    assert blobs[0] == blobs[1]
    meta = json.loads(blobs[0][0])
    assert meta["command"].startswith("python scripts/train_ann_adaptive.py --ident-cases 2")
    assert meta["gate"][-1]["pass"] and meta["format"] == FORMAT
    ctrl = from_checkpoint(H, 24.0, str(tmp_path / "a" / "ck.json"))
    assert abs(ctrl.compute(0.0, 0.1, 0.0)) <= 24.0


def test_training_refuses_test_seeds(tmp_path):
    code = cli.run(["--gate-seeds", "2000", "902", "--out", str(tmp_path / "x.json")],
                   "train_ann_adaptive.py")
    assert code == 2 and not (tmp_path / "x.json").exists()


def _rewrite(path, **changes):
    meta = json.loads(path.read_text())
    meta.update(changes)
    path.write_text(json.dumps(meta))


def test_bad_checkpoints_are_refused_in_one_line(tmp_path):
    good = _checkpoint(tmp_path)
    with pytest.raises(CheckpointError, match="tuned at a control period of 0.001 s"):
        from_checkpoint(2e-3, 24.0, str(good))
    cases = {
        "format": ({"format": "armsim-ann-ff-controller"}, "format"),
        "adaptive": ({"adaptive": {**RATES, "radius_v": 3.0}}, "sign_speed_rad_s"),
        "rate": ({"adaptive": {**RATES, **ADAPTIVE_FIXED, "gamma_theta": -1.0}},
                 "gamma_theta must be a number"),
        "basis": ({"basis": {"size": 3}}, "basis"),
    }
    for name, (change, message) in cases.items():
        (tmp_path / name).mkdir()
        p = _checkpoint(tmp_path / name)
        _rewrite(p, **change)
        with pytest.raises(CheckpointError, match=message):
            read_checkpoint(p)
    meta, net, _ = read_ann(ANN_CHECKPOINT)
    with pytest.raises(ValueError, match="theta0 must be"):
        save_checkpoint(tmp_path / "bad.json", net.arrays, np.zeros(5), meta["scalars"],
                        {**RATES, **ADAPTIVE_FIXED}, H, ReferenceModel(), {})
    with pytest.raises(CheckpointError):  # a file of ann's format is not ours
        read_checkpoint(ANN_CHECKPOINT)
    bad = registry.RegistryError
    with pytest.raises(bad, match="adapt"):
        registry.make_controller("ann-adaptive", H, 24.0, 1, {"adapt": "no"})


def test_registered_and_routed():
    assert registry.spec("ann-adaptive").checkpoint_format == FORMAT
    assert registry.reads_checkpoint("ann-adaptive", DEFAULT_CHECKPOINT)
    assert not registry.reads_checkpoint("ann", DEFAULT_CHECKPOINT)
    assert not registry.reads_checkpoint("ann-adaptive", ANN_CHECKPOINT)
    c = registry.make_controller("ann-adaptive", H, 24.0)
    assert c.describe()["adapt"] is True and c.describe()["basis_size"] == c.theta0.size
