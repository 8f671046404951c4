"""Plants as a first-class choice (armsim/experiments/plants.py): re40 is today's suite and
artifacts, xl330 the fitted servo twin at its bus period, and a user's own fitted.json with a
plug-in controller goes through `armsim prepare` and the scoreboard."""

import json
import math
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PLUGIN = '''
import numpy as np

from controllers import Controller


class Hold(Controller):
    """u = kp (r - y): a proportional law, arrays in and out."""

    name = "my-p"

    def __init__(self, dt_s, voltage_limit_v, kp=20.0, n_arms=1):
        super().__init__(dt_s, voltage_limit_v)
        self.kp = kp

    def reset(self):
        pass

    def compute(self, t_s, reference_rad, measured_rad):
        u = self.kp * (np.asarray(reference_rad) - np.asarray(measured_rad))
        return np.clip(u, -self.voltage_limit_v, self.voltage_limit_v)
'''


def test_re40_is_todays_board():
    from armsim.config import ExperimentConfig
    from armsim.experiments import scoreboard
    from armsim.experiments.plants import plant

    p = plant(None)
    assert p.name == "re40" and p.variants is scoreboard.VARIANTS
    assert p.payloads_kg == scoreboard.PAYLOADS_KG and p.hold == scoreboard.HoldCase()
    assert p.controllers == scoreboard.DEFAULT_CONTROLLERS
    assert p.config == ExperimentConfig() and p.artifacts is None
    assert p.resolve("ann") == ("ann", {}) and p.resolve("pid-tuned") == ("pid-tuned", {})
    assert p.model_options("ctff") == {}


def test_xl330_follows_the_servo_and_its_unseen_variants_lie_outside_its_training():
    from armsim.config import ExperimentConfig
    from armsim.experiments.plants import XL330_FITTED, plant
    from armsim.randomization import CaseDistribution

    p = plant("xl330")
    fitted = ExperimentConfig.from_file(XL330_FITTED)
    assert p.config.sim.control_dt_s == pytest.approx(0.005)
    assert p.config.sensor.counts_per_rev == 4096 and p.config.sensor.offset_rad == 0.0
    assert p.config.motor == fitted.motor and p.config.arm == fitted.arm
    names = [v.name for v in p.variants]
    unseen = [v.name for v in p.variants if v.unseen]
    assert names[0] == "nominal"
    assert unseen == ["bam-m1", "supply-70%", "delay-5ms", "delay-10ms"]
    d = CaseDistribution()  # the trainers' factors: the seen variants lie inside them
    for v in p.variants:
        if not v.unseen:
            for _, factor in v.scale:
                assert d.friction_factor[0] <= factor <= d.friction_factor[1]
    bam = next(v for v in p.variants if v.name == "bam-m1")
    arm, motor, _ = bam.params(p.config.arm, p.config.motor, p.config.sensor)
    assert motor.gear_efficiency == 1.0 != p.config.motor.gear_efficiency
    assert arm.static_friction_nm == 0.0 and motor.gear_static_loss == 0.0
    assert max(p.payloads_kg) == pytest.approx(fitted.arm.payload_kg)
    assert p.model_options("ctff-adaptive") == {"model": "results/xl330/fitted.json"}


def test_a_controller_without_an_artifact_for_the_plant_names_the_command(tmp_path,
                                                                          armsim_run):
    fitted = tmp_path / "fitted.json"
    shutil.copy(ROOT / "results" / "xl330" / "fitted.json", fitted)
    rc, _, err = armsim_run("scoreboard.py", "--plant", fitted, "--controllers", "pid-tuned",
                            "--out", tmp_path / "b")
    assert rc == 2 and "armsim prepare --plant" in err and "tune_pid.py" in err
    assert len(err.strip().splitlines()) == 1
    rc, _, err = armsim_run("scoreboard.py", "--plant", fitted, "--controllers", "ann-mrc",
                            "--out", tmp_path / "b")
    assert rc == 2 and "ann-mrc has no artifact" in err
    rc, _, err = armsim_run("scoreboard.py", "--plant", "re41", "--out", tmp_path / "b")
    assert rc == 2 and "not a plant" in err
    assert not (tmp_path / "b").exists()


def test_your_fitted_twin_and_a_plugin_go_through_prepare_and_the_board(tmp_path, armsim_run,
                                                                        monkeypatch):
    data = json.loads((ROOT / "results" / "xl330" / "fitted.json").read_text())
    data["arm"]["payload_kg"] = 0.3  # a twin of one's own
    data["sim"]["control_dt_s"] = 0.002
    fitted = tmp_path / "my-servo.json"
    fitted.write_text(json.dumps(data))
    (tmp_path / "my_law.py").write_text(PLUGIN)
    monkeypatch.chdir(tmp_path)
    rc, out, err = armsim_run("prepare.py", "--plant", fitted, "--quick", "--only",
                              "pid-tuned", "ctff-tuned")
    assert rc == 0, err
    assert "tune_pid.py --controller pid" in out and "--plant" in out
    made = tmp_path / "my-servo-prepared"
    assert (made / "gains" / "pid-tuned.json").is_file()
    assert set(json.loads((made / "timings.json").read_text())) == {"pid-tuned", "ctff-tuned"}
    gains = json.loads((made / "gains" / "ctff-tuned.json").read_text())
    assert gains["options"]["model"] == str(fitted)  # the law's model is the plant
    rc, out, _ = armsim_run("prepare.py", "--plant", fitted, "--quick", "--only", "pid-tuned")
    assert rc == 0 and "skipped" in out  # resume: made once
    rc, out, err = armsim_run("scoreboard.py", "--plant", fitted, "--controllers", "pid-tuned",
                              "ctff-tuned", "my_law.py:Hold", "--seeds", "900",
                              "--payloads", "0.15", "--variants", "nominal", "delay-2ms",
                              "--duration", "4", "--no-hold", "--no-figures", "--out",
                              tmp_path / "board")
    assert rc == 0, err
    board = json.loads((tmp_path / "board" / "scoreboard.json").read_text())
    assert list(board["summary"]) == ["pid-tuned", "ctff-tuned", "my-p"]
    assert board["suite"]["payloads_kg"] == [0.15]
    for lab in board["summary"]:
        mse = board["summary"][lab]["nominal"]["ReferenceModelMSE"]["mean"]
        assert math.isfinite(mse) and mse < 0.05
    assert "--plant" in board["command"]


def _tokens(command: str) -> list[str]:
    """A command's arguments without where it writes and how loudly."""
    import shlex

    argv, out, skip = shlex.split(command), [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--out":
            skip = True
        elif a not in ("--quiet", "--overwrite"):
            out.append(a)
    return out


def test_the_shipped_xl330_artifacts_are_what_prepare_prints():
    """Every artifact of the xl330 board is shipped, and each records the command that
    `armsim prepare --plant xl330` prints for it (ann-mrc keeps its command in its run's
    training.json instead)."""
    from armsim.experiments.plants import plant

    p = plant("xl330")
    timings = json.loads((p.artifacts / "timings.json").read_text())
    for step in p.steps:
        data = json.loads(p.artifact(step).read_text())
        assert timings[step.name]["command"] == p.command(step)
        if "command" in data:
            assert _tokens(data["command"]) == _tokens(p.command(step)), step.name
