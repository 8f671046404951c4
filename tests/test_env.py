"""The Gymnasium environment ArmPosition-v0 (single and native vector), the RL controller that
runs its policies, and the training command (the ``rl`` extra; skipped without it)."""

import json
import math

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import armsim  # noqa: E402,F401 - registers armsim/ArmPosition-v0
from armsim.envs import ENV_ID  # noqa: E402
from armsim.envs.arm_position import ArmPositionEnv  # noqa: E402
from armsim.envs.task import (  # noqa: E402
    ArmPositionConfig,
    EnvConfigError,
    ObservationSpec,
    Observer,
)
from armsim.envs.vector import ArmPositionVectorEnv  # noqa: E402
from armsim.faults import SensorNoise  # noqa: E402
from armsim.params import ArmParams, SimConfig  # noqa: E402
from armsim.plant import Plant  # noqa: E402
from armsim.reference_model import ReferenceModel  # noqa: E402
from armsim.references import RandomStepsReference  # noqa: E402
from controllers.rl import DEFAULT_POLICY, CheckpointError, from_policy, load_controller  # noqa: E402
from controllers.rl.policy import MLPPolicy, RLController, save_policy  # noqa: E402

SHORT = {"duration_s": 0.6, "noise_std_rad": 2e-4}  # 30 steps


def actions(n_steps, shape, seed=0):
    return np.random.default_rng(seed).uniform(-0.6, 0.6, (n_steps, *shape)).astype(np.float32)


def rollout(env, seed, acts):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rewards = []
    for a in acts:
        obs, r, term, trunc, _ = env.step(a)
        out.append(obs)
        rewards.append(r)
        assert not term
    return np.array(out), np.array(rewards), trunc


@pytest.mark.filterwarnings("ignore:.*infinity")  # ±inf bounds, as Gymnasium's MuJoCo envs
def test_check_env_passes():
    from gymnasium.utils.env_checker import check_env

    env = gym.make(ENV_ID, duration_s=1.0, payload_kg=0.5, noise_std_rad=1e-4)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space.shape == (8,) and env.action_space.shape == (1,)
    assert gym.make(ENV_ID, privileged=True).observation_space.shape == (10,)


def test_same_seed_same_episode_other_seed_other_episode():
    env = ArmPositionEnv(**SHORT)
    acts = actions(30, (1,))
    o1, r1, trunc = rollout(env, 7, acts)
    o2, r2, _ = rollout(ArmPositionEnv(**SHORT), 7, acts)
    assert trunc
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)
    o3, _, _ = rollout(env, 8, acts)
    assert not np.allclose(o1, o3)


def test_episode_is_truncated_after_duration_and_refuses_more_steps():
    env = ArmPositionEnv(duration_s=0.1)
    env.reset(seed=0)
    flags = [env.step(np.zeros(1, np.float32))[3] for _ in range(5)]
    assert flags == [False] * 4 + [True]
    with pytest.raises(RuntimeError, match="episode is over"):
        env.step(np.zeros(1, np.float32))


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_native_vector_env_equals_sync_vector_env_across_autoreset(mode):
    """Arm i of the batched model = ArmPositionEnv seeded seed + i, to 1e-9, through the
    autoreset of both, with encoder noise and payloads drawn per episode."""
    from gymnasium.vector import AutoresetMode, SyncVectorEnv

    n, opts = 5, {**SHORT, "duration_s": 0.2, "faults": [SensorNoise(0.04, 0.06, 0.01)]}
    native = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                          autoreset_mode=mode, **opts)
    sync = SyncVectorEnv([lambda: ArmPositionEnv(**opts)] * n,
                         autoreset_mode=AutoresetMode(mode))
    o1, i1 = native.reset(seed=11)
    o2, i2 = sync.reset(seed=11)
    np.testing.assert_allclose(o1, o2, rtol=0, atol=1e-9)
    np.testing.assert_allclose(i1["payload_kg"], i2["payload_kg"], rtol=0, atol=0)
    for a in actions(25, (n, 1), seed=3):  # 10 steps per episode: two autoresets
        s1, s2 = native.step(a), sync.step(a)
        for x, y in zip(s1[:4], s2[:4], strict=True):
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-9)
        assert set(s1[4]) == set(s2[4])
        if "final_obs" in s2[4]:
            np.testing.assert_allclose(np.stack(s1[4]["final_obs"]),
                                       np.stack(s2[4]["final_obs"]), rtol=0, atol=1e-9)


def test_next_step_autoreset_starts_a_new_episode():
    env = ArmPositionVectorEnv(3, duration_s=0.06)
    obs, info = env.reset(seed=0)
    for _ in range(3):
        _, _, _, trunc, _ = env.step(np.full((3, 1), 0.2, np.float32))
    assert trunc.all()
    obs2, reward, term, trunc, info2 = env.step(np.full((3, 1), 0.2, np.float32))
    assert not (term.any() or trunc.any()) and np.all(reward == 0)
    assert np.all(obs2[:, 6] == 0)  # no previous action: a fresh episode
    assert not np.allclose(info["payload_kg"], info2["payload_kg"])  # drawn again


def test_one_arm_vector_env_and_a_payload_range_or_fixed_payload():
    one = ArmPositionVectorEnv(1, **SHORT)
    single = ArmPositionEnv(**SHORT)
    a = actions(30, (1,))
    np.testing.assert_allclose(rollout(single, 4, a)[0],
                               rollout(one, 4, a[:, None])[0][:, 0], rtol=0, atol=1e-9)
    fixed = ArmPositionEnv(payload_kg=0.7)
    assert [fixed.reset(seed=s)[1]["payload_kg"] for s in (0, 1)] == [0.7, 0.7]
    drawn = ArmPositionEnv(payload_kg=(0.2, 0.3))
    p = [drawn.reset(seed=s)[1]["payload_kg"] for s in range(5)]
    assert all(0.2 <= x <= 0.3 for x in p) and len(set(p)) == 5
    assert drawn.reset(options={"payload_kg": 1.1})[1]["payload_kg"] == 1.1


@pytest.mark.parametrize("options, match", [
    ({"payload_kg": -1.0}, "payload_kg must be a number in"),
    ({"payload_kg": (1.0, 0.5)}, "LO <= HI"),
    ({"reference": "sine"}, "reference must be one of random_steps, step"),
    ({"control_dt_s": 0.0015}, "whole multiple of physics_dt_s"),
    ({"duration_s": 0.05}, "whole number"),
    ({"noise_std_rad": math.nan}, "noise_std_rad"),
    ({"faults": [{"kind": "supply_sag", "start_s": 20.0, "duration_s": 1.0,
                  "voltage_v": 5.0}]}, "faults: supply_sag at 20 s starts after"),
    ({"speed": 3}, "unknown option.*speed.*allowed: payload_kg"),
    ({"arm": {"link_length_m": -1}}, "arm: link_length_m"),
])
def test_bad_options_give_one_line_errors(options, match):
    with pytest.raises(EnvConfigError, match=match) as exc:
        gym.make(ENV_ID, **options)
    assert "\n" not in str(exc.value) and str(exc.value).startswith("ArmPosition-v0: ")


def test_bad_reset_options_and_vector_arguments_give_one_line_errors():
    env = ArmPositionEnv()
    for options, match in (({"payload": 1}, "unknown reset option"),
                           ({"payload_kg": 200.0}, "payload_kg must be a number in")):
        with pytest.raises(EnvConfigError, match=match) as exc:
            env.reset(options=options)
        assert "\n" not in str(exc.value)
    for kwargs, match in (({"num_envs": 0}, "num_envs"), ({"autoreset_mode": "later"},
                                                           "autoreset_mode"),
                          ({"render_mode": "rgb_array"}, "does not render")):
        with pytest.raises(EnvConfigError, match=match):
            ArmPositionVectorEnv(**{"num_envs": 2, **kwargs})
    with pytest.raises(EnvConfigError, match="reset_mask"):
        ArmPositionVectorEnv(2).reset(options={"reset_mask": np.array([True, False])})


def test_observer_model_is_the_projects_reference_model():
    spec = ObservationSpec(sample_time_s=0.02)
    obs_model = Observer(spec)
    r = RandomStepsReference(seed=1, min_hold_s=0.2, max_hold_s=0.5).sample(
        np.arange(200) * 0.02)
    obs_model.reset(float(r[0]))
    ym = [obs_model.model_rad]
    for rk in r[:-1]:
        obs_model.observe(float(rk), 0.0)
        ym.append(obs_model.model_rad)
    np.testing.assert_allclose(ym, ReferenceModel().simulate(r, 0.02), rtol=0, atol=1e-12)


def test_render_gives_an_rgb_frame():
    env = ArmPositionEnv(render_mode="rgb_array", duration_s=0.2)
    env.reset(seed=0)
    env.step(np.array([0.5], np.float32))
    frame = env.render()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8 and frame.std() > 1


# -- the policy as a controller -----------------------------------------------------------
def random_policy(spec: ObservationSpec, seed=0, hidden=(16, 16)) -> MLPPolicy:
    rng = np.random.default_rng(seed)
    sizes = [spec.size, *hidden, 1]
    ws = tuple(rng.normal(0, 0.5, (b, a)) for a, b in zip(sizes[:-1], sizes[1:], strict=True))
    bs = tuple(rng.normal(0, 0.1, b) for b in sizes[1:])
    return MLPPolicy(np.zeros(spec.size), np.full(spec.size, 0.01), ws, bs)


def test_controller_in_the_plant_loop_reproduces_the_env_episode(tmp_path):
    """The same policy, driven by the env (20 ms steps) and as a controller called every
    1 ms by Plant.run: the same voltages and angles (the observation is built once)."""
    cfg = ArmPositionConfig(payload_kg=0.6, reference=RandomStepsReference(
        seed=3, min_hold_s=0.3, max_hold_s=0.6), duration_s=1.5)
    policy = random_policy(cfg.observation_spec)
    env = ArmPositionEnv(config=cfg)
    obs, _ = env.reset(seed=0)
    angles, volts = [], []
    for _ in range(cfg.n_controls):
        a = policy(obs)
        obs, _, _, _, info = env.step(a)  # float64: the controller's own numbers
        angles.append(info["angle_rad"])
        volts.append(info["voltage_v"])
    path = save_policy(tmp_path / "p.json", policy, cfg.observation_spec, 24.0, {})
    ctrl = from_policy(1e-3, 24.0, str(path))
    commands = []

    class Recorder:
        def reset(self):
            ctrl.reset()

        def compute(self, t, r, y):
            commands.append(ctrl.compute(t, r, y))
            return commands[-1]

    plant = Plant(ArmParams(payload_kg=0.6), config=SimConfig(duration_s=1.5))
    tr = plant.run(Recorder(), cfg.reference)
    k = np.arange(1, cfg.n_controls + 1) * 20
    np.testing.assert_allclose(tr.angle_rad[k[:-1]], angles[:-1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.array(commands)[k - 20], volts, rtol=0, atol=1e-12)
    assert np.ptp(volts) > 1.0


def test_controller_is_vectorised_holds_between_samples_and_checks_its_period(tmp_path):
    spec = ObservationSpec()
    path = save_policy(tmp_path / "p.json", random_policy(spec), spec, 24.0, {})
    one = load_controller(path)
    many = load_controller(path, n_arms=3)
    r, y = np.array([0.1, 0.2, -0.3]), np.array([0.0, 0.05, 0.0])
    for t in (0.0, 0.001, 0.019, 0.02):
        v = many.compute(t, r, y)
        assert v.shape == (3,)
    for k in range(3):
        c = load_controller(path)
        assert [c.compute(t, r[k], y[k]) for t in (0.0, 0.001, 0.019, 0.02)][-1] == \
            pytest.approx(v[k], abs=1e-12)
    held = [one.compute(t, 0.3, 0.0) for t in (0.0, 0.001, 0.01)]
    assert held[0] == held[1] == held[2]
    with pytest.raises(CheckpointError, match="does not divide"):
        from_policy(0.003, 24.0, str(path))
    priv = ObservationSpec(privileged=True)
    with pytest.raises(CheckpointError, match="privileged"):
        RLController(random_policy(priv), priv, 24.0)


def test_a_damaged_policy_file_is_one_line(tmp_path):
    spec = ObservationSpec()
    path = save_policy(tmp_path / "p.json", random_policy(spec), spec, 24.0, {})
    npz = path.with_suffix(".npz")
    npz.write_bytes(npz.read_bytes()[:-10])
    with pytest.raises(CheckpointError, match="SHA-256") as exc:
        load_controller(path)
    assert "\n" not in str(exc.value)
    with pytest.raises(CheckpointError, match="not found"):
        load_controller(tmp_path / "missing.json")


def test_numpy_policy_equals_stable_baselines3_predict():
    pytest.importorskip("stable_baselines3")
    import torch

    from armsim.training.rl import RLTrainConfig, build_agent, export_sb3

    torch.set_num_threads(1)
    cfg = RLTrainConfig(total_timesteps=256, n_envs=4, n_steps=32, batch_size=64, n_epochs=1,
                        env={"duration_s": 0.4})
    model, env = build_agent(cfg)
    model.learn(256)  # moves the weights and the observation statistics off their start
    policy = export_sb3(model, env)
    obs = np.random.default_rng(0).normal(0, [0.5, 0.5, 0.5, 1, 0.05, 1, 0.3, 0.02],
                                          (200, 8))
    sb3, _ = model.predict(env.normalize_obs(obs), deterministic=True)
    np.testing.assert_allclose(policy(obs), sb3[:, 0], rtol=0, atol=1e-6)
    assert np.ptp(sb3) > 0.01


def test_shipped_policy_runs_in_run_arm(tmp_path):
    from armsim.experiments import cli

    assert DEFAULT_POLICY.is_file()
    meta = json.loads(DEFAULT_POLICY.read_text())
    assert meta["command"].startswith("python scripts/train_rl.py")
    out = tmp_path / "run"
    assert cli.run(["--controller", "rl", "--payload", "0.5", "--duration", "2",
                    "--no-video", "--out", str(out)], "run_arm.py") == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["ReferenceModelMSE"] < 0.01
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["controller"]["name"] == "rl"


def test_train_rl_command_writes_a_policy_that_runs_and_the_same_seed_gives_the_same(tmp_path):
    pytest.importorskip("stable_baselines3")
    from armsim.experiments import cli

    def main(argv):
        return cli.run(argv, "train_rl.py")

    out = tmp_path / "pol.json"
    args = ["--timesteps", "1000", "--envs", "4", "--n-steps", "32", "--batch-size", "64",
            "--epochs", "2", "--duration", "0.4", "--hidden", "8", "--no-eval", "--quiet"]
    assert main([*args, "--out", str(out), "--run-dir", str(tmp_path / "run")]) == 0
    again = tmp_path / "again.json"
    assert main([*args, "--out", str(again), "--run-dir", str(tmp_path / "run2")]) == 0
    meta = json.loads(out.read_text())
    assert meta["weights_sha256"] == json.loads(again.read_text())["weights_sha256"]
    assert meta["algorithm"].startswith("PPO") and meta["total_timesteps"] >= 1000
    ctrl = from_policy(1e-3, 24.0, str(out))
    assert math.isfinite(ctrl.compute(0.0, 0.2, 0.0))
    assert (tmp_path / "run" / "training.json").is_file()
    assert main(["--timesteps", "1000", "--out", str(out)]) == 2  # it already exists


def test_bench_rows_time_both_vector_envs():
    from armsim.experiments.bench import bench_envs

    native, sync = bench_envs(4, 5, 1)
    assert native > 0 and sync > 0


def test_armsim_and_the_rl_controller_work_without_gymnasium_or_torch():
    import subprocess
    import sys
    from pathlib import Path

    code = ("import sys; sys.modules['gymnasium'] = None\n"  # as if not installed
            "import armsim\n"
            "from controllers.rl import load_controller\n"
            "c = load_controller(); v = c.compute(0.0, 0.3, 0.0)\n"
            "from armsim.envs import register\n"
            "assert not register() and abs(v) <= 24.0\n"
            "assert 'torch' not in sys.modules and 'stable_baselines3' not in sys.modules\n")
    root = Path(__file__).resolve().parent.parent
    p = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr


def test_the_docs_example_runs():
    from pathlib import Path

    text = (Path(__file__).resolve().parent.parent / "docs" / "gymnasium.md").read_text()
    code = text.split("```python\n", 1)[1].split("```", 1)[0]
    assert 8 <= len(code.strip().splitlines()) <= 12
    scope: dict = {}
    exec(compile(code, "gymnasium.md", "exec"), scope)  # noqa: S102 - the docs' own example
    assert scope["truncated"] and scope["envs"].num_envs == 64
