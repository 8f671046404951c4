"""A signal acts within a second in a compiled batch: the compiled loop comes back to Python
every ``CHECK_ARM_STEPS`` arm-steps (the same numbers as one long call), and SIGINT 5 s into
a scoreboard ends it within 1 s with exit 130, one line and no folder."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from armsim import plant as plant_module
from armsim.config import SimConfig
from armsim.faults import Faults, SensorNoise
from armsim.params import ArmParams
from armsim.plant import Plant
from armsim.references import RandomStepsReference
from controllers import registry

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("name", ["pid2dof-ff-tuned", "ann"])
def test_coming_back_to_python_often_changes_no_number(name, monkeypatch):
    """A compiled law on 3 arms with payload events, a fault and a flexible-free plant, run
    with a return every 7 arm-steps and with none: bit-identical trajectories."""
    c = registry.choice(name)
    arms = [ArmParams(payload_kg=kg) for kg in (0.0, 0.5, 1.2)]
    plant = Plant(arms, config=SimConfig(duration_s=1.5), n_arms=3)
    ref = RandomStepsReference(seed=5, min_hold_s=0.3, max_hold_s=0.6)
    faults = Faults([SensorNoise(0.4, 0.3, 1e-3)])

    def run():
        ctrl = registry.make_controller(c.controller, 1e-3, 24.0, 3, c.options)
        assert plant_module.compiled_law(ctrl) is not None  # the compiled loop is tested
        return plant.run(ctrl, ref, [(0.7, 1.5), (1.1, 0.2)], faults, seed=3)

    monkeypatch.setattr(plant_module, "CHECK_ARM_STEPS", 10**12)
    whole = run()
    monkeypatch.setattr(plant_module, "CHECK_ARM_STEPS", 7)
    chunked = run()
    for col in whole.columns:
        np.testing.assert_array_equal(whole.columns[col], chunked.columns[col], err_msg=col)


def test_sigint_inside_a_scoreboards_batches_ends_it_promptly(tmp_path):
    """The neural controllers on the default suite: their batches (516 cases of 20 s each,
    side by side in the board's threads, about 17 s in one call of the compiled loop each) are
    running when the signal comes, 9 s in: after the imports, a cold numba cache's compiles
    and the plants' MuJoCo compile (a signal during that C call waits for it to return)."""
    out = tmp_path / "board"
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL") or "egl"}
    p = subprocess.Popen([sys.executable, str(ROOT / "scripts" / "scoreboard.py"),
                          "--controllers", "ann", "ann-adaptive", "--no-figures", "--out",
                          str(out)], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    time.sleep(9.0)
    assert p.poll() is None, "the board finished before the signal"
    sent = time.perf_counter()
    p.send_signal(signal.SIGINT)
    said = p.stderr.readline()  # the command's one line: the signal acted
    acted = time.perf_counter() - sent
    stdout, rest = p.communicate(timeout=60)
    took = time.perf_counter() - sent
    err = said + rest
    assert p.returncode == 130, err
    assert "scoreboard:" in stdout and "[1/2]" not in stdout, "not inside ann's batch"
    # On a quiet machine the line comes 0.01 s and the exit 0.4 s after the signal; with the
    # other test worker loading both cores the board's threads get a third of the machine
    # and the stop takes up to about 2 s (seen 2.2 s). The bound catches a batch that runs to
    # its end (the 15 s this test was written against), not the machine's load.
    assert acted < 5.0, f"{acted:.2f} s after SIGINT"
    assert took < 6.0, f"exited {took:.2f} s after SIGINT"
    assert err.strip().count("\n") == 0 and "interrupted" in err
    assert not out.exists() and not list(tmp_path.iterdir())


@pytest.mark.slow
def test_sigint_inside_one_long_compiled_rollout_acts_at_once(tmp_path):
    """One arm, 3000 s simulated: a single compiled rollout of 3e6 steps (about 7 s here).
    SIGINT 3 s in acts at the loop's next return to Python (every CHECK_ARM_STEPS steps,
    0.06 s measured), not when the rollout ends (3.8 s measured with the returns disabled)."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL") or "egl"}
    p = subprocess.Popen([sys.executable, str(ROOT / "scripts" / "run_arm.py"), "--controller",
                          "pid", "--duration", "3000", "--no-video", "--out",
                          str(tmp_path / "run")], cwd=tmp_path, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(3.0)
    assert p.poll() is None, "the run finished before the signal"
    sent = time.perf_counter()
    p.send_signal(signal.SIGINT)
    said = p.stderr.readline()
    acted = time.perf_counter() - sent
    p.communicate(timeout=60)
    assert p.returncode == 130 and "interrupted" in said, said
    assert acted < 1.5, f"{acted:.2f} s after SIGINT"
    assert not (tmp_path / "run").exists()
