"""Names that stick: a plug-in's ``name`` (or ``--label``) in tables, manifests and folder
names; folder names a shell or compare_runs cannot take for a flag; errors that name the
class; tuner outputs that cannot pass for a shipped gains file."""

import json
from pathlib import Path

import pytest

from armsim.errors import UserError
from armsim.experiments.commands.run import folder_word
from armsim.experiments.commands.tune import default_name
from controllers import registry

PLUGIN = '''
import math
from controllers.base import Controller


class MyPDG(Controller):
    name = "my-pdg"

    def reset(self):
        pass

    def compute(self, t_s, reference_rad, measured_rad):
        return 30.0 * (reference_rad - measured_rad)


class Impostor(MyPDG):
    name = "pid"


class Nameless(Controller):
    def reset(self):
        pass

    def compute(self, t_s, reference_rad, measured_rad):
        return math.nan if t_s > 0.2 else 0.0
'''


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    (tmp_path / "mine.py").write_text(PLUGIN)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_a_plug_in_s_name_is_its_label(plugin):
    assert registry.choice("mine.py:MyPDG").label == "my-pdg"
    assert registry.choice("mine.py:Impostor").label == "mine.py:Impostor"  # name = "pid"
    assert registry.choice("mine.py:Nameless").label == "mine.py:Nameless"
    assert registry.choice("pid").label == "pid"


def test_the_run_folder_and_the_manifest_carry_the_plug_in_s_name(plugin, armsim_run):
    rc, out, err = armsim_run("run_arm.py", "--controller", f"{plugin}/mine.py:MyPDG",
                              "--duration", "0.6", "--no-video")
    assert rc == 0, err
    (folder,) = (plugin / "runs").iterdir()
    assert folder.name.startswith("my-pdg-")
    assert json.loads((folder / "manifest.json").read_text())["label"] == "my-pdg"
    assert "my-pdg" in out


def test_label_names_the_run(plugin, armsim_run):
    rc, _, err = armsim_run("run_arm.py", "--controller", "pid", "--label", "baseline",
                            "--duration", "0.6", "--no-video", "--out", plugin / "o")
    assert rc == 0, err
    assert json.loads((plugin / "o" / "manifest.json").read_text())["label"] == "baseline"


@pytest.mark.parametrize("label", ["/tmp/x/mine.py:MyPDG", "-x", "..hidden", "a b/c:D", ""])
def test_a_folder_name_never_begins_with_a_dash(label):
    word = folder_word(label)
    assert word and word[0] not in "-." and set(word) <= set(
        "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-")


def test_a_non_finite_voltage_names_the_class(plugin, armsim_run):
    rc, _, err = armsim_run("run_arm.py", "--controller", "mine.py:Nameless", "--duration",
                            "0.6", "--no-video", "--out", plugin / "o")
    assert rc != 0
    assert "controller Nameless returned a non-finite voltage" in err
    assert "controller controller" not in err


def test_a_tuner_output_never_takes_a_shipped_name_by_default():
    assert default_name(Path("runs/my-pid.json")) == "my-pid"
    for shipped in ("pid-tuned", "pid2dof-ff-tuned", "ann"):
        with pytest.raises(UserError, match="--name"):
            default_name(Path(f"/tmp/{shipped}.json"))


def test_a_non_finite_voltage_given_to_step_names_step():
    from armsim.config import SimConfig
    from armsim.errors import DivergenceError
    from armsim.plant import Plant

    plant = Plant(config=SimConfig(duration_s=0.1))
    plant.reset()
    plant.step(1.0)
    with pytest.raises(DivergenceError, match=r"^step\(\) was given a non-finite voltage"):
        plant.step(float("nan"))
