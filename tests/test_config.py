"""The typed experiment config: JSON round trip, errors that name the field, cross-field
rules checked when a config is made."""

import json

import pytest

from armsim.config import ConfigError, ExperimentConfig
from armsim.faults import SupplySag
from armsim.references import CsvReference, RandomStepsReference


def test_round_trip_of_every_field(tmp_path):
    csv = tmp_path / "r.csv"
    csv.write_text("time_s,reference_rad\n0,0\n1,0.3\n")
    d = {"controller": "pid", "options": {"kp": 30.0, "ki": 2.0},
         "arm": {"payload_kg": 1.2}, "motor": {"supply_voltage_v": 12.0},
         "sensor": {"noise_std_rad": 1e-3}, "sim": {"duration_s": 3.0, "seed": 4},
         "reference": {"kind": "csv", "path": str(csv)},
         "payload_events": [[1.0, 0.5]],
         "faults": [{"kind": "supply_sag", "start_s": 0.5, "duration_s": 0.2,
                     "voltage_v": 6.0}],
         "reference_model": {"natural_frequency_rad_s": 4.0, "damping_ratio": 0.9},
         "model_xml": None}
    cfg = ExperimentConfig.from_dict(d)
    assert isinstance(cfg.reference, CsvReference) and cfg.reference.values_rad[-1] == 0.3
    assert cfg.faults == (SupplySag(0.5, 0.2, 6.0),)
    assert cfg.arm.payload_kg == 1.2 and cfg.motor.gear_ratio == 43.0  # others: defaults
    back = ExperimentConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert back == cfg
    assert [e.kind for e in cfg.all_faults.events] == ["supply_sag", "payload_change"]


@pytest.mark.parametrize("d, needle", [
    ({"sim": {"seed": True}}, "'sim.seed' must be an integer, got True"),
    ({"sensor": {"counts_per_rev": True}}, "'sensor.counts_per_rev' must be an integer"),
    ({"reference": {"kind": "random_steps", "seed": -1}}, "seed must be an integer >= 0"),
    ({"reference": {"kind": "random_steps", "seed": 1.5}}, "'reference.seed' must be an"),
    ({"arm": {"payload_kg": 10**400}}, "'arm.payload_kg' must be a finite number"),
    ({"arm": {"payload_kg": "x" * 10**6}}, "(1000002 characters)"),
    ({"sim": {"duration_s": 0.3}}, "the reference step at 0.5 s is not inside the run"),
    ({"sim": {"duration_s": 1.0}, "payload_events": [[2.0, 1.0]]}, "payload change at 2 s"),
    ({"faults": [{"kind": "supply_sag", "start_s": 0, "duration_s": 1, "voltage_v": 30}]},
     "above the supply"),
])
def test_errors_name_the_field(d, needle):
    with pytest.raises(ConfigError) as e:
        ExperimentConfig.from_dict(d)
    message = str(e.value)
    assert needle in message and "\n" not in message and len(message) < 400


def test_a_config_file_s_controller_options_are_checked_where_it_is_loaded(tmp_path):
    from armsim.experiments.experiment import load_config

    f = tmp_path / "c.json"
    f.write_text('{"controller": "voltage", "options": {"kp": 3}}')
    ExperimentConfig.from_file(f)  # the plant layer knows no controllers
    with pytest.raises(ConfigError, match="c.json: controller voltage has no option 'kp'"):
        load_config(f)


def test_duplicate_keys_and_deep_nesting_are_refused(tmp_path):
    dup = tmp_path / "dup.json"
    dup.write_text('{"arm": {"payload_kg": 1.0, "payload_kg": 2.0}}')
    with pytest.raises(ConfigError, match="'payload_kg' appears twice"):
        ExperimentConfig.from_file(dup)
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(ConfigError, match="nested too deeply"):
        ExperimentConfig.from_file(deep)


def test_with_changes_are_checked_again():
    cfg = ExperimentConfig(reference=RandomStepsReference(seed=3))
    assert cfg.with_(sim={"duration_s": 2.0}).sim.duration_s == 2.0
    with pytest.raises(ConfigError, match="payload change"):
        cfg.with_(payload_events=((9.0, 1.0),))
