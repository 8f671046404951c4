"""Each configurable quantity declared once: the dataclass's check, the command-line flag and
the docs table all read the same declaration, so they cannot drift apart."""

import math

import pytest

from armsim.envs.task import ArmPositionConfig, EnvConfigError
from armsim.errors import UserError
from armsim.experiments.cli import build_parser
from armsim.params import ArmParams, ParamError
from armsim.quantity import PAYLOAD_MASS, Quantity, declared, quantity_of, table
from armsim.training import ann, ann_adaptive, neural_fly
from armsim.training.ann_mrc import train as mrc
from armsim.training.ann_mrc.narx import PlantConfig
from armsim.training.rl import RLTrainConfig

# (command line, flag, the dataclass that declares it, its field)
ADAPTIVE = ann_adaptive.AnnAdaptiveTrainConfig
FLAGS = [(["train", "ann"], "--popsize", ann.AnnTrainConfig, "popsize"),
         (["train", "ann"], "--epochs", ann.AnnTrainConfig, "epochs"),
         (["train", "ann"], "--lbfgs", ann.AnnTrainConfig, "lbfgs_iterations"),
         (["train", "ann"], "--generations", ann.AnnTrainConfig, "generations"),
         (["train", "ann"], "--hidden", ann.AnnTrainConfig, "hidden"),
         (["train", "ann"], "--train-samples", ann.AnnTrainConfig, "train_samples"),
         (["train", "ann-adaptive"], "--popsize", ADAPTIVE, "popsize"),
         (["train", "ann-adaptive"], "--generations", ADAPTIVE, "generations"),
         (["train", "ann-adaptive"], "--gate-hold", ADAPTIVE, "gate_hold_s"),
         (["train", "rl"], "--duration", ArmPositionConfig, "duration_s"),
         (["train", "rl"], "--noise-std", ArmPositionConfig, "noise_std_rad"),
         (["train", "rl"], "--effort-weight", ArmPositionConfig, "effort_weight"),
         (["train", "rl"], "--epochs", RLTrainConfig, "n_epochs"),
         (["train", "rl"], "--envs", RLTrainConfig, "n_envs"),
         (["train", "ann-mrc"], "--epochs", mrc.AnnMrcTrainConfig, "epochs"),
         (["train", "ann-mrc"], "--sequences", mrc.AnnMrcTrainConfig, "n_sequences"),
         (["train", "ann-mrc"], "--plant-hidden", PlantConfig, "hidden"),
         (["train", "neural-fly"], "--seed", neural_fly.NeuralFlyTrainConfig, "seed"),
         (["train", "neural-fly"], "--steps", neural_fly.NeuralFlyTrainConfig, "steps")]


@pytest.mark.parametrize(("line", "flag", "cls", "name"), FLAGS,
                         ids=[f"{x[0][-1]} {x[1]}" for x in FLAGS])
def test_a_flag_and_its_config_take_the_same_bounds(line, flag, cls, name, capsys):
    q = quantity_of(cls, name)
    parser = build_parser(line)
    high, beyond = (int(q.high), int(q.high) + 1) if q.integer else (q.high, q.high * 1.5)
    with pytest.raises(SystemExit):
        parser.parse_args([flag, str(beyond)])
    assert "is outside" in capsys.readouterr().err
    dest = next(a.dest for a in parser._actions if flag in a.option_strings)
    assert getattr(parser.parse_args([flag, str(high)]), dest) == high
    with pytest.raises(UserError, match=f"{name} must be"):
        cls(**{name: beyond})


def test_the_payload_bound_is_one_number():
    assert PAYLOAD_MASS.high == 100.0
    for flags in (["run", "--payload", "100.5"], ["train", "rl", "--payload-range", "0", "101"]):
        with pytest.raises(SystemExit):
            build_parser().parse_args(flags)
    with pytest.raises(ParamError, match="payload_kg"):
        ArmParams(payload_kg=100.5)
    with pytest.raises(EnvConfigError, match=r"payload_kg must be a number in \[0, 100\]"):
        ArmPositionConfig(payload_kg=(0.0, 100.5))
    ArmPositionConfig(payload_kg=100.0)


def test_quantity_checks_and_table():
    q = Quantity("a count", integer=True, low=1, high=5)
    assert q.problem(3) is None
    assert q.problem(True) and q.problem(3.0) and q.problem(6) and q.problem(0)
    r = Quantity("a rate", "1/s", 0.0, math.inf, low_open=True)
    assert r.problem(0.0) == "must be a number in (0, inf], got 0.0"
    assert r.problem(math.nan) and r.problem("1") and r.problem(10**400) and not r.problem(2)
    text = table(ArmPositionConfig)
    assert len(text.splitlines()) == 2 + len(declared(ArmPositionConfig))
    assert "| `duration_s` | 10 | s | (0, 3600] |" in text
