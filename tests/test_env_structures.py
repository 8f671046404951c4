"""The env's opt-in ``structures`` option: arm k of the vector env on structure k mod n (a
flexible joint, gear free play, a measurement delay), the default env unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from armsim.envs.task import ArmPositionConfig, EnvConfigError
from armsim.envs.vector import ArmPositionVectorEnv
from armsim.params import ArmParams, SensorParams

FLEX_HZ = 7.0


def _flex(hz: float = FLEX_HZ) -> dict:
    a = ArmParams().with_flexible_joint(hz, payload_kg=ArmParams().payload_kg)
    return {"name": f"flex-{hz:g}Hz", "joint_stiffness_nm_per_rad": a.joint_stiffness_nm_per_rad,
            "joint_damping_nm_s_per_rad": a.joint_damping_nm_s_per_rad}


def _run(config: ArmPositionConfig, n: int, steps: int, seed: int = 1):
    """(angles, rewards, observations) of ``steps`` control steps: a 0.1 s push at half the
    supply, then 0 V."""
    env = ArmPositionVectorEnv(n, config=config)
    obs = [env.reset(seed=seed)[0]]
    ys, rs = [], []
    for j in range(steps):
        o, r, _, _, info = env.step(np.full(n, 0.5 if j < 5 else 0.0))
        ys.append(info["angle_rad"].copy())
        rs.append(r.copy())
        obs.append(o.copy())
    return np.array(ys), np.array(rs), np.array(obs)


def _peak_hz(y: np.ndarray, dt: float) -> float:
    """The strongest frequency of ``y`` after a cubic trend is taken out (above 1 Hz)."""
    t = np.arange(y.size)
    y = y - np.polyval(np.polyfit(t, y, 3), t)
    f = np.fft.rfftfreq(y.size, dt)
    p = np.abs(np.fft.rfft(y * np.hanning(y.size)))
    keep = f > 1.0
    return float(f[keep][np.argmax(p[keep])])


def test_a_flexible_joint_arm_rings_at_its_frequency_and_a_rigid_one_does_not():
    cfg = ArmPositionConfig(structures=[{"name": "rigid"}, _flex()], payload_kg=0.5,
                            duration_s=4.0)
    ys, _, _ = _run(cfg, 2, 200)
    ring = ys[10:] - ys[10:].mean(axis=0)
    assert _peak_hz(ring[:, 1], cfg.control_dt_s) == pytest.approx(FLEX_HZ, rel=0.15)
    # the rigid arm settles without a mode there: its residual is far smaller
    assert np.std(np.diff(ring[:60, 0])) < 0.2 * np.std(np.diff(ring[:60, 1]))


def test_the_structures_cycle_over_the_arms_and_reach_the_plant():
    sts = [{"name": "rigid"}, _flex(), {"name": "bl", "backlash_rad": 2e-4},
           {"name": "d", "delay_s": 3e-3}]
    env = ArmPositionVectorEnv(6, config=ArmPositionConfig(structures=sts))
    arms, sensors = env.plant.arms, env.plant.encoder.sensors
    assert [a.flexible for a in arms] == [False, True, False, False, False, True]
    assert [a.backlash_rad for a in arms] == [0, 0, 2e-4, 0, 0, 0]
    assert [s.delay_s for s in sensors] == [0, 0, 0, 3e-3, 0, 0]
    cfg = env.config
    assert cfg.arm_structure(3, SensorParams())[1].delay_s == 3e-3
    assert cfg.describe()["structures"][1]["name"] == "flex-7Hz"


def test_the_default_env_keeps_its_bits():
    """No structures: as before (no ``structures`` in describe(), so the shipped policy's
    training record is unchanged); all-rigid structures: the same bits as none."""
    base = ArmPositionConfig(rate_weight=0.2)
    assert "structures" not in base.describe() and base.structures == ()
    a = _run(base, 3, 60)
    b = _run(ArmPositionConfig(rate_weight=0.2, structures=[{"name": "rigid"}]), 3, 60)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)
    c = _run(ArmPositionConfig(rate_weight=0.2, structures=[{"name": "r"}, _flex()]), 3, 60)
    # a rigid arm beside a flexible one: the same to the plant's 1e-9 (one solve for the batch)
    assert np.allclose(a[0][:, 0], c[0][:, 0], rtol=0, atol=1e-9)
    assert np.max(np.abs(a[0][:, 1] - c[0][:, 1])) > 1e-4


@pytest.mark.parametrize("bad", [[{"stiffness": 3.0}], [3.0], "rigid",
                                 [{"backlash_rad": -1.0}]])
def test_a_bad_structure_is_one_line(bad):
    with pytest.raises(EnvConfigError, match="structures") as exc:
        ArmPositionConfig(structures=bad)
    assert "\n" not in str(exc.value)
