"""Servo records fitted in closed loop (``armsim.training.servo``): the BAM importer, the
replay through the rig's P law, a fit on a simulated record that recovers the plant it was
not told, and a wrong friction structure that the verdict calls out."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from armsim.config import ExperimentConfig
from armsim.experiments.identification import XL330_CONFIG, servo_of
from armsim.training import servo as sv

DATA = Path(__file__).resolve().parent.parent / "data" / "xl330"


def _record(truth: sv.Servo, kp: float = 8.0, duration_s: float = 3.0) -> sv.ServoRecord:
    """A record of ``truth`` following a smooth goal under the rig's P law, as an encoder
    would read it (the replay is the simulation)."""
    t = np.arange(0.0, duration_s, 0.005)
    goal = 0.9 * np.sin(2 * np.pi * 0.4 * t) * np.minimum(t, 1.0)
    blank = sv.ServoRecord(t, np.zeros_like(t), goal, np.zeros_like(t),
                           np.ones_like(t, dtype=bool), np.full_like(t, 7.4), kp, "", "sim")
    angle = sv.replay(blank, [truth])[:, 0]
    return replace(blank, angle_rad=angle)


@pytest.fixture(scope="module")
def start() -> sv.Servo:
    return servo_of(ExperimentConfig.from_file(XL330_CONFIG))


def test_bam_log_import(tmp_path):
    """int16(load) / 885 x input_volts; the firmware gain in V/rad; torque-off rows at 0 V."""
    entries = [{"timestamp": 0.1 + 0.005 * k, "position": 0.01 * k, "goal_position": 0.02 * k,
                "load": (65536 - 442) if k % 2 else 885, "input_volts": 7.0,
                "torque_enable": k < 150} for k in range(200)]
    path = tmp_path / "log.json"
    path.write_text(json.dumps({"kp": 400, "vin": 7.4, "trajectory": "t", "entries": entries}))
    rec = sv.import_bam_log(path)
    assert rec.time_s[0] == 0.0 and rec.voltage_v[0] == pytest.approx(7.0)
    assert rec.voltage_v[1] == pytest.approx(-442 / 885 * 7.0)
    assert np.all(rec.voltage_v[150:] == 0.0) and not rec.drive_enabled[150:].any()
    assert rec.kp_v_per_rad == pytest.approx(7.4 * 400 * 4096 / (2 * math.pi) / (256 * 885))
    rec.to_csv(tmp_path / "r.csv")
    back = sv.read_servo_record(tmp_path / "r.csv")
    np.testing.assert_allclose(back.goal_rad, rec.goal_rad, rtol=1e-9)
    assert back.kp_v_per_rad == pytest.approx(rec.kp_v_per_rad, rel=1e-12)


def test_a_replay_on_a_reused_plant_is_a_fresh_one(start):
    """The replay keeps one plant per record length and arm count across a fit's
    generations: a population replayed after another gives the bits of its own fresh plant,
    drive switched off in part of the record included."""
    rec = _record(start, duration_s=1.0)
    rec = replace(rec, drive_enabled=rec.time_s < 0.6)
    pops = [[sv.with_values(start, {"coulomb_friction_nm": f, "resistance_ohm": r})
             for f, r in ((0.01, 3.0), (0.05, 4.0))],
            [sv.with_values(start, {"gear_static_loss": g, "rotor_inertia_kg_m2": j})
             for g, j in ((0.3, 2e-8), (0.0, 5e-8))]]
    reused = [sv.replay(rec, pop) for pop in pops]
    for pop, got in zip(pops, reused, strict=True):
        sv._PLANTS.clear()
        assert np.array_equal(sv.replay(rec, pop), got)


def test_a_record_without_its_gain_is_refused(tmp_path):
    (tmp_path / "r.csv").write_text(",".join(sv.COLUMNS) + "\n" + "0,0,0,0,1,7\n" * 200)
    with pytest.raises(sv.ServoRecordError, match="kp_v_per_rad"):
        sv.read_servo_record(tmp_path / "r.csv")


def test_the_shipped_logs_replay_in_closed_loop():
    """The shipped XL330 logs read, and the rig's law on the datasheet start follows their
    goal: RMS error to the record well under the goal's own spread."""
    if not DATA.is_dir():
        pytest.skip("data/xl330 is absent (a clone without the shipped BAM logs)")
    rec = sv.read_servo_record(DATA / "sin_sin-kp400.csv")
    err = sv.score([rec], [servo_of(ExperimentConfig.from_file(XL330_CONFIG))])[0, 0]
    assert err < 0.5 * np.std(rec.goal_rad)


@pytest.mark.slow
def test_fit_recovers_a_plant_it_was_not_told(start):
    """From the datasheet start, a record of a servo with R +30 %, Coulomb x2.5 and a 20 mrad
    encoder offset: CMA-ES on those three recovers R within 3 %, the friction within 10 % and
    the offset within 1 mrad, at the noise floor."""
    truth = sv.with_values(start, {"resistance_ohm": 1.3 * start.motor.resistance_ohm,
                                   "coulomb_friction_nm": 0.05, "offset_rad": 0.02})
    rec = _record(truth)
    free = ("resistance_ohm", "coulomb_friction_nm", "offset_rad")
    fit = sv.fit_servo([rec], start, free, sv.SearchConfig(popsize=12, generations=40),
                       log=None)
    assert fit.fitted["resistance_ohm"] == pytest.approx(truth.motor.resistance_ohm, rel=0.03)
    assert fit.fitted["coulomb_friction_nm"] == pytest.approx(0.05, rel=0.10)
    assert fit.fitted["offset_rad"] == pytest.approx(0.02, abs=1e-3)
    assert fit.verdict == "at the noise floor"


@pytest.mark.slow
def test_a_wrong_friction_structure_is_called_out(start):
    """A record of strong Stribeck friction fitted with Coulomb + viscous only: the verdict
    says the fit is not at the noise floor and gives no standard errors."""
    truth = replace(start, arm=replace(start.arm, static_friction_nm=0.15,
                                       stribeck_speed_rad_s=0.05))
    rec = _record(truth)
    fit = sv.fit_servo([rec], start, ("coulomb_friction_nm", "viscous_damping_nm_s_per_rad"),
                       sv.SearchConfig(popsize=10, generations=15), log=None)
    assert fit.noise_ratio > sv.NOISE_RATIO_LIMIT
    assert fit.verdict.startswith("not at the noise floor")


def test_fit_servo_command_end_to_end(tmp_path, armsim_run, start):
    """import_record.py then fit_servo.py with a tiny budget: the results folder holds the
    twin (a config run_arm.py reads), a table with one row per record and a manifest."""
    truth = sv.with_values(start, {"coulomb_friction_nm": 0.04})
    rec = _record(truth, duration_s=1.5)
    rec.to_csv(tmp_path / "a.csv")
    replace(_record(truth, kp=4.0, duration_s=1.5), label="b").to_csv(tmp_path / "b.csv")
    code, out, err = armsim_run("fit_servo.py", tmp_path / "a.csv", "--validate",
                                tmp_path / "b.csv", "--friction", "coulomb", "--generations",
                                "2", "--popsize", "4", "--out", tmp_path / "fit", "--quiet")
    assert code == 0, err
    md = (tmp_path / "fit" / "fit.md").read_text()
    assert "| sim | training |" in md and "| b | validation |" in md
    fitted = ExperimentConfig.from_file(tmp_path / "fit" / "fitted.json")
    assert fitted.motor.gear_ratio == start.motor.gear_ratio
    manifest = json.loads((tmp_path / "fit" / "manifest.json").read_text())
    assert manifest["fit"]["friction"] == "coulomb" and len(manifest["records"]) == 2


def test_fit_servo_bad_input_is_one_line(tmp_path, armsim_run):
    (tmp_path / "r.csv").write_text("time_s,angle_rad\n0,0\n")
    code, _, err = armsim_run("fit_servo.py", tmp_path / "r.csv", "--out", tmp_path / "o")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "missing column(s) goal_rad" in err
    code, _, err = armsim_run("import_record.py", tmp_path / "r.csv", "--out", tmp_path / "x")
    assert code == 2 and "not a BAM log" in err and not (tmp_path / "x").exists()


def test_the_shipped_twin_scores_as_its_table_says():
    """results/xl330: replaying its fitted.json (and BAM's m1) on the shipped logs gives the
    per-log errors its fit.md states, to the printed digit."""
    shipped = Path(__file__).resolve().parent.parent / "results" / "xl330"
    if not DATA.is_dir():
        pytest.skip("data/xl330 is absent (a clone without the shipped BAM logs)")
    twins = [servo_of(ExperimentConfig.from_file(shipped / "fitted.json")),
             servo_of(ExperimentConfig.from_file(XL330_CONFIG.parent / "xl330_bam_m1.json"))]
    rows = [line.split("|") for line in (shipped / "fit.md").read_text().splitlines()
            if line.startswith("| ") and ("| training |" in line or "| validation |" in line)]
    records = [sv.read_servo_record(DATA / f"{r[1].strip()}.csv") for r in rows]
    err = sv.score(records, twins) * 1e3
    for r, e in zip(rows, err, strict=True):
        assert f"{e[0]:.1f}" == r[3].strip() and f"{e[1]:.1f}" == r[5].strip(), r[1]
