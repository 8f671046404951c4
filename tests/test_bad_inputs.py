"""Bad inputs to every script: exit code 2, exactly one line on stderr that names the flag,
file or setting, and no traceback. The scripts run in-process (``run_main(main, argv)``), so
the whole table takes a few seconds; every error fires before any simulation or training."""

from __future__ import annotations

import importlib
import json
import shutil
from pathlib import Path

import pytest

from armsim.experiments.cli import run_main
from armsim.model import MODEL_DIR
from controllers.ann import DEFAULT_CHECKPOINT

ROOT = Path(__file__).resolve().parent.parent


def script(name: str):
    return importlib.import_module(f"armsim.experiments.commands.{name}")


def make_files(d: Path) -> dict[str, Path]:
    """Every bad file of the table, under d."""
    f = {}

    def text(name: str, body: str) -> None:
        f[name.split(".")[0]] = d / name
        (d / name).write_text(body)

    # reference CSVs
    text("csv_no_column.csv", "time_s,angle\n0,1\n")
    text("csv_not_number.csv", "time_s,reference_rad\n0,0\n1,abc\n")
    text("csv_nan.csv", "time_s,reference_rad\n0,0\n1,nan\n")
    text("csv_unsorted.csv", "time_s,reference_rad\n0,0\n2,0.1\n1,0.2\n")
    text("csv_duplicate.csv", "time_s,reference_rad\n0,0\n1,0.1\n1,0.2\n")
    text("csv_empty.csv", "")
    text("csv_range.csv", "time_s,reference_rad\n0,0\n1,4\n")
    # checkpoints
    for stem in ("ck_trunc", "ck_arch"):  # ck_arch.json is rewritten below
        for suffix in (".json", ".npz"):
            shutil.copy(DEFAULT_CHECKPOINT.with_suffix(suffix), d / f"{stem}{suffix}")
    body = (d / "ck_trunc.json").read_text()
    (d / "ck_trunc.json").write_text(body[: len(body) // 2])
    f["ck_trunc"] = d / "ck_trunc.json"
    meta = json.loads(DEFAULT_CHECKPOINT.read_text())
    text("ck_arch.json", json.dumps({**meta, "weights_file": "ck_arch.npz",
                                     "controller": {**meta["controller"], "hidden": 7}}))
    text("ck_not.json", json.dumps({"hello": 1}))
    text("ck_npz.json", json.dumps({**meta, "weights_file": "ck_npz.npz"}))
    (d / "ck_npz.npz").write_bytes(DEFAULT_CHECKPOINT.with_suffix(".npz").read_bytes()[:-50])
    # MJCF
    text("mj_garbage.xml", "<mujoco><worldbody><body></mujoco>")
    text("mj_nojoint.xml", "<mujoco><worldbody><body name='link'/></worldbody></mujoco>")
    mj = d / "mj"
    mj.mkdir()
    shutil.copy(MODEL_DIR / "scene.xml", mj / "scene.xml")
    arm = (MODEL_DIR / "arm.xml").read_text().replace('body name="payload"', 'body name="load"')
    (mj / "arm.xml").write_text(arm)
    f["mj_nopayload"] = mj / "scene.xml"
    # configs
    configs = {
        "cfg_unknown": {"motr": {}},
        "cfg_type": {"arm": 3},
        "cfg_field": {"motor": {"supply_volts": 12}},
        "cfg_range": {"motor": {"supply_voltage_v": -12}},
        "cfg_string": {"arm": {"payload_kg": "heavy"}},
        "cfg_pid_key": {"options": {"kq": 1}},
        "cfg_pid_value": {"options": {"kp": -5}},
        "cfg_pid_type": {"options": [1, 2]},
        "cfg_pid_bool": {"options": {"kp": True}},
        "cfg_ref_kind": {"reference": {"kind": "sine"}},
        "cfg_ref_field": {"reference": {"kind": "step", "amplitude": 1}},
        "cfg_ref_value": {"reference": {"kind": "step", "final_rad": "half"}},
        "cfg_events": {"payload_events": [[1.0]]},
        "cfg_events_late": {"payload_events": [[9.0, 1.0]], "sim": {"duration_s": 0.2}},
        "cfg_faults_kind": {"faults": [{"kind": "earthquake"}]},
        "cfg_faults_value": {"faults": [{"kind": "supply_sag", "start_s": 0.1,
                                         "duration_s": 0.1, "voltage_v": -3}]},
        "cfg_controller": {"controller": "lqr"},
        "cfg_volts": {"controller": "voltage", "options": {"volts": "six"}},
        "cfg_model": {"model_xml": 5},
        "cfg_seed": {"sim": {"seed": 1.5}},
        "cfg_array": [1, 2],
    }
    for name, body in configs.items():
        text(f"{name}.json", json.dumps(body))
        f[name] = d / f"{name}.json"
    text("gains_bad.json", json.dumps({"format": "armsim-gains/1", "controller": "pid",
                                       "options": {"kq": 1}}))
    f["gains_bad"] = d / "gains_bad.json"
    text("cfg_json.json", '{"arm": {"payload_kg": 1.0,}')
    f["cfg_json"] = d / "cfg_json.json"
    # output folders
    text("a_file", "x")
    full = d / "full"
    full.mkdir()
    (full / "old.txt").write_text("keep me")
    f["full"] = full
    (d / "ckpt_exists").mkdir()
    for suffix in (".json", ".npz"):
        shutil.copy(DEFAULT_CHECKPOINT.with_suffix(suffix), d / "ckpt_exists" / f"c{suffix}")
    f["ckpt_exists"] = d / "ckpt_exists" / "c.json"
    return f


# (script, argv, the text the one stderr line must contain); {name} is a file of make_files
CASES = {
    # -- run_arm.py: flags --------------------------------------------------------------
    "run: negative payload": ("run_arm", ["--payload", "-1"], "--payload: -1 is outside [0, 100]"),
    "run: nan payload": ("run_arm", ["--payload", "nan"], "--payload: 'nan' must be finite"),
    "run: payload too big": ("run_arm", ["--payload", "101"], "--payload"),
    "run: zero duration": ("run_arm", ["--duration", "0"], "--duration: 0 is outside (0"),
    "run: duration not a number": ("run_arm", ["--duration", "ten"], "'ten' is not a number"),
    "run: too short a duration": ("run_arm", ["--duration", "0.0005"], "steps"),
    "run: too many steps": ("run_arm", ["--duration", "3600", "--physics-dt", "1e-5"],
                            "allowed: 2 to 2e+07 steps"),
    "run: physics step too big": ("run_arm", ["--physics-dt", "0.5"], "--physics-dt"),
    "run: control not a multiple": ("run_arm", ["--control-dt", "0.0015"],
                                    "--control-dt 0.0015: control_dt_s (0.0015) must be a whole"),
    "run: seed negative": ("run_arm", ["--seed", "-1"], "--seed"),
    "run: seed not an integer": ("run_arm", ["--seed", "1.5"], "'1.5' is not an integer"),
    "run: fps zero": ("run_arm", ["--fps", "0"], "--fps"),
    "run: width too small": ("run_arm", ["--width", "8"], "--width: 8 is outside [16, 1920]"),
    "run: height too big": ("run_arm", ["--height", "5000"], "--height"),
    "run: negative gain": ("run_arm", ["--kp", "-1"], "--kp: -1 is outside [0, 10000]"),
    "run: voltage too high": ("run_arm", ["--controller", "voltage", "--voltage", "2000"],
                              "--voltage"),
    "run: noise too big": ("run_arm", ["--noise-std", "2"], "--noise-std"),
    "run: encoder counts negative": ("run_arm", ["--encoder-counts", "-5"], "--encoder-counts"),
    "run: initial angle beyond pi": ("run_arm", ["--initial-angle", "4"], "--initial-angle"),
    "run: ref range reversed": ("run_arm", ["--reference", "random", "--ref-range", "0.5",
                                            "0.2"], "--ref-range 0.5 0.2: LO must be below HI"),
    "run: ref hold reversed": ("run_arm", ["--reference", "random", "--ref-hold", "3", "1"],
                               "--ref-hold 3 1"),
    "run: step after the end": ("run_arm", ["--step-time", "5"], "--step-time 5 s is not inside"),
    "run: default step after a short run": ("run_arm", ["--duration", "0.3"],
                                            "the step at 0.5 s is not inside the run"),
    "run: unknown controller": ("run_arm", ["--controller", "lqr"], "--controller"),
    "run: gain for the ann": ("run_arm", ["--controller", "ann", "--kd", "3"],
                              "--kd applies to --controller pid/pid2dof only"),
    "run: checkpoint for the pid": ("run_arm", ["--checkpoint", "x.json"],
                                    "--checkpoint applies to --controller ann only"),
    "run: reference typo": ("run_arm", ["--reference", "stpe"], "--reference 'stpe'"),
    "run: payload change malformed": ("run_arm", ["--payload-change", "abc"], "T:KG"),
    "run: payload change after the end": ("run_arm", ["--payload-change", "3:1"],
                                          "--payload-change 3:1 is at 3 s, after the run ends"),
    "run: option malformed": ("run_arm", ["--option", "kp"], "--option 'kp': expected NAME="),
    "run: option unknown": ("run_arm", ["--option", "kq=3"],
                            "controller pid has no option 'kq'"),
    "run: option out of range": ("run_arm", ["--option", "kp=-3"],
                                 "kp must be a finite gain in [0, 10000], got -3"),
    "run: plug-in missing": ("run_arm", ["--controller", "nowhere.py:Ctrl"],
                             "controller file nowhere.py not found"),
    "run: plug-in not importable": ("run_arm", ["--controller", "no_such_pkg.mod:Ctrl"],
                                    "cannot import no_such_pkg.mod"),
    "run: payload change too heavy": ("run_arm", ["--payload-change", "0.05:500"],
                                      "--payload-change"),
    "run: gains missing": ("run_arm", ["--gains", "gone.json"],
                           "--gains: gone.json: gains file not found"),
    "run: gains not a gains file": ("run_arm", ["--gains", "{ck_not}"], "not a gains file"),
    "run: gains bad option": ("run_arm", ["--gains", "{gains_bad}"],
                              "controller pid has no option 'kq'"),
    "run: gains of another controller": ("run_arm", ["--gains", "pid-tuned", "--controller",
                                                     "ann"],
                                         "holds gains of pid, not of --controller ann"),
    # -- run_arm.py: faults -------------------------------------------------------------
    "run: sag above the supply": ("run_arm", ["--supply-sag", "0.01:0.05:30"],
                                  "--supply-sag: supply_sag voltage_v 30 V is above the supply"),
    "run: sag after the end": ("run_arm", ["--supply-sag", "1:0.5:3"],
                               "--supply-sag starts at 1 s, after the run ends"),
    "run: sag negative volts": ("run_arm", ["--supply-sag", "0:0.05:-3"], "voltage_v"),
    "run: impulse malformed": ("run_arm", ["--torque-impulse", "0.01:x:2"],
                               "--torque-impulse: expected T:DUR:NM"),
    "run: impulse too big": ("run_arm", ["--torque-impulse", "0.01:0.1:1e6"], "torque_nm"),
    "run: dropout zero length": ("run_arm", ["--encoder-dropout", "0.01:0"],
                                 "--encoder-dropout: encoder_dropout duration_s"),
    "run: dropout stuck beyond pi": ("run_arm", ["--encoder-dropout", "0.01:0.02:5"],
                                     "stuck_at_rad"),
    "run: noise burst too big": ("run_arm", ["--noise-burst", "0:0.05:5"],
                                 "--noise-burst: sensor_noise std_rad"),
    # -- run_arm.py: files from outside -------------------------------------------------
    "csv: missing column": ("run_arm", ["--reference", "{csv_no_column}"],
                            "csv_no_column.csv: missing column 'reference_rad'"),
    "csv: not a number": ("run_arm", ["--reference", "{csv_not_number}"],
                          "csv_not_number.csv: line 3: not a number"),
    "csv: nan": ("run_arm", ["--reference", "{csv_nan}"], "line 3: NaN or infinite"),
    "csv: unsorted": ("run_arm", ["--reference", "{csv_unsorted}"], "unsorted time 1.0"),
    "csv: duplicate": ("run_arm", ["--reference", "{csv_duplicate}"], "duplicate time 1.0"),
    "csv: empty": ("run_arm", ["--reference", "{csv_empty}"], "csv_empty.csv: empty file"),
    "csv: angle beyond pi": ("run_arm", ["--reference", "{csv_range}"], "outside [-pi, pi]"),
    "csv: missing file": ("run_arm", ["--reference", "nowhere.csv"],
                          "nowhere.csv: reference file not found"),
    "ckpt: truncated json": ("run_arm", ["--controller", "ann", "--checkpoint", "{ck_trunc}"],
                             "ck_trunc.json: bad JSON"),
    "ckpt: truncated weights": ("run_arm", ["--controller", "ann", "--checkpoint", "{ck_npz}"],
                                "ck_npz.npz: weights do not match the SHA-256"),
    "ckpt: other architecture": ("run_arm", ["--controller", "ann", "--checkpoint", "{ck_arch}"],
                                 "ck_arch.json: 'controller.w1' has shape"),
    "ckpt: not a checkpoint": ("run_arm", ["--controller", "ann", "--checkpoint", "{ck_not}"],
                               "ck_not.json: not a checkpoint"),
    "ckpt: missing": ("run_arm", ["--controller", "ann", "--checkpoint", "gone.json"],
                      "gone.json: checkpoint not found"),
    "mjcf: missing": ("run_arm", ["--model", "nowhere.xml"], "nowhere.xml: MJCF file not found"),
    "mjcf: does not parse": ("run_arm", ["--model", "{mj_garbage}"],
                             "mj_garbage.xml: does not parse"),
    "mjcf: no joint": ("run_arm", ["--model", "{mj_nojoint}"],
                       "mj_nojoint.xml: lacks the joint named 'shoulder'"),
    "mjcf: no payload": ("run_arm", ["--model", "{mj_nopayload}"],
                         "scene.xml: lacks the payload body named 'payload'"),
    # -- run_arm.py: config files -------------------------------------------------------
    "cfg: missing": ("run_arm", ["--config", "none.json"], "none.json: config file not found"),
    "cfg: bad json": ("run_arm", ["--config", "{cfg_json}"], "cfg_json.json: not valid JSON"),
    "cfg: not an object": ("run_arm", ["--config", "{cfg_array}"],
                           "the config must be an object of fields, got [1, 2]"),
    "cfg: unknown key": ("run_arm", ["--config", "{cfg_unknown}"], "unknown key(s) 'motr'"),
    "cfg: section not an object": ("run_arm", ["--config", "{cfg_type}"],
                                   "'arm' must be an object of fields, got 3"),
    "cfg: unknown field": ("run_arm", ["--config", "{cfg_field}"],
                           "'motor': unknown key(s) 'supply_volts'; allowed: resistance_ohm"),
    "cfg: out of range": ("run_arm", ["--config", "{cfg_range}"],
                          "'motor': supply_voltage_v must be in"),
    "cfg: wrong type": ("run_arm", ["--config", "{cfg_string}"],
                        "'arm.payload_kg' must be a number, got 'heavy'"),
    "cfg: pid key": ("run_arm", ["--config", "{cfg_pid_key}"],
                     "controller pid has no option 'kq'; its options: kp, ki, kd"),
    "cfg: pid value": ("run_arm", ["--config", "{cfg_pid_value}"],
                       "kp must be a finite gain in [0, 10000], got -5"),
    "cfg: pid not an object": ("run_arm", ["--config", "{cfg_pid_type}"],
                               "'options' must be an object, got [1, 2]"),
    "cfg: a boolean gain": ("run_arm", ["--config", "{cfg_pid_bool}"],
                            "option kp of controller pid must be a finite number, got True"),
    "cfg: reference kind": ("run_arm", ["--config", "{cfg_ref_kind}"],
                            "'reference': unknown kind 'sine'; allowed: step, random_steps, csv"),
    "cfg: reference field": ("run_arm", ["--config", "{cfg_ref_field}"],
                             "'reference': unknown key(s) 'amplitude'"),
    "cfg: reference value": ("run_arm", ["--config", "{cfg_ref_value}"],
                             "'reference.final_rad' must be a number, got 'half'"),
    "cfg: payload events": ("run_arm", ["--config", "{cfg_events}"],
                            "'payload_events[0]' must be a list of 2 values"),
    "cfg: payload event late": ("run_arm", ["--config", "{cfg_events_late}", "--duration",
                                            "0.2"], "payload change at 9 s is not inside"),
    "cfg: fault kind": ("run_arm", ["--config", "{cfg_faults_kind}"],
                        "'faults[0]': unknown kind 'earthquake'; allowed: sensor_noise"),
    "cfg: fault value": ("run_arm", ["--config", "{cfg_faults_value}"],
                         "'faults[0]': supply_sag voltage_v must be in"),
    "cfg: controller": ("run_arm", ["--config", "{cfg_controller}"],
                        "unknown controller 'lqr'; registered: pid, voltage, ann"),
    "cfg: volts": ("run_arm", ["--config", "{cfg_volts}"],
                   "option volts of controller voltage must be a finite number, got 'six'"),
    "cfg: model path": ("run_arm", ["--config", "{cfg_model}"],
                        "'model_xml' must be a string, got 5"),
    "cfg: seed": ("run_arm", ["--config", "{cfg_seed}"], "'sim.seed' must be an integer"),
    # -- run_arm.py: output -------------------------------------------------------------
    "out: a file": ("run_arm", ["--out", "{a_file}"], "a_file is a file"),
    "out: under a file": ("run_arm", ["--out", "{a_file}/sub"], "is not writable"),
    "out: holds files": ("run_arm", ["--out", "{full}"],
                         "already holds files; pass --overwrite"),
    # -- train_ann.py ---------------------------------------------------------------------
    "train: hidden zero": ("train_ann", ["--hidden", "0"], "--hidden: 0 is outside [1, 1000]"),
    "train: hidden fraction": ("train_ann", ["--hidden", "1.5"], "'1.5' is not an integer"),
    "train: epochs zero": ("train_ann", ["--epochs", "0"], "--epochs"),
    "train: epochs text": ("train_ann", ["--epochs", "x"], "--epochs: 'x' is not an integer"),
    "train: plant epochs negative": ("train_ann", ["--plant-epochs", "-1"], "--plant-epochs"),
    "train: one episode": ("train_ann", ["--episodes", "1"], "--episodes: 1 is outside [2"),
    "train: no sequences": ("train_ann", ["--sequences", "0"], "--sequences"),
    "train: batch zero": ("train_ann", ["--batch-size", "0"], "--batch-size"),
    "train: payload range reversed": ("train_ann", ["--payload-range", "1", "0"],
                                      "--payload-range 1 0: LO must not exceed HI"),
    "train: payload range too big": ("train_ann", ["--payload-range", "0", "200"],
                                     "--payload-range"),
    "train: seed negative": ("train_ann", ["--seed", "-1"], "--seed"),
    "train: threads zero": ("train_ann", ["--threads", "0"], "--threads"),
    "train: activation": ("train_ann", ["--activation", "relu"], "'relu'"),
    "train: checkpoint exists": ("train_ann", ["--out", "{ckpt_exists}"],
                                 "c.json already exists; pass --overwrite"),
    "train: folder holds files": ("train_ann", ["--out", "{full}"], "already holds files"),
    "train: run dir holds files": ("train_ann", ["--run-dir", "{full}"], "already holds files"),
    # -- eval_step.py / eval_load.py / eval_faults.py -----------------------------------------
    "step: payload": ("eval_step", ["--payload", "-1"], "--payload"),
    "step: duration": ("eval_step", ["--step-duration", "0"], "--step-duration"),
    "step: controllers": ("eval_step", ["--controllers", "lqr"], "--controllers"),
    "step: checkpoint": ("eval_step", ["--checkpoint", "{ck_not}"], "not a checkpoint"),
    "step: sag late": ("eval_step", ["--supply-sag", "9:1:5"],
                       "--supply-sag starts at 9 s, after the run ends (8 s"),
    "step: config": ("eval_step", ["--config", "{cfg_unknown}"], "unknown key(s) 'motr'"),
    "load: pick-up order": ("eval_load", ["--pick-up", "10", "1", "--drop-at", "9"],
                            "pick-up time"),
    "load: payload grid": ("eval_load", ["--payloads", "0", "-1"], "--payloads"),
    "load: impulse late": ("eval_load", ["--torque-impulse", "9:0.1:1"],
                           "--torque-impulse starts at 9 s"),
    "load: out holds files": ("eval_load", ["--out", "{full}"], "already holds files"),
    "faults: step after end": ("eval_faults", ["--step-time", "12"],
                               "--step-time 12 s must be inside the run"),
    "faults: band": ("eval_faults", ["--band", "0.9"], "--band: 0.9 is outside"),
    "faults: impulse malformed": ("eval_faults", ["--torque-impulse", "6"],
                                  "--torque-impulse: expected T:DUR:NM"),
    "faults: sag above supply": ("eval_faults", ["--supply-sag", "1:1:48"], "above the supply"),
    "faults: checkpoint": ("eval_faults", ["--checkpoint", "{ck_arch}"], "has shape"),
    "step: gains missing": ("eval_step", ["--gains", "gone.json"], "gains file not found"),
    "load: controllers gains bad": ("eval_load", ["--controllers", "{gains_bad}"],
                                    "has no option 'kq'"),
    # -- tune_pid.py ----------------------------------------------------------------------------
    "tune: range reversed": ("tune_pid", ["--kp-range", "5", "1"],
                             "--kp-range 5 1: LO must not exceed HI"),
    "tune: range negative": ("tune_pid", ["--kd-range", "-1", "1"], "--kd-range"),
    "tune: a test seed": ("tune_pid", ["--seeds", "100", "900"],
                          "seeds [900] are the scoreboard's test seeds"),
    "tune: not a training seed": ("tune_pid", ["--seeds", "5"], "are not training seeds"),
    "tune: unknown metric": ("tune_pid", ["--metric", "Speed"], "unknown metric 'Speed'"),
    "tune: not a pid": ("tune_pid", ["--controller", "ann"], "--controller: invalid choice"),
    "tune: feedforward of a pid": ("tune_pid", ["--kff-vel-range", "0", "1"],
                                   "--kff-vel-range applies to --controller pid2dof only"),
    "tune: popsize zero": ("tune_pid", ["--popsize", "0"], "--popsize"),
    "tune: too big a population": ("tune_pid", ["--popsize", "1000"], "more than 20000 arms"),
    "tune: nothing to tune": ("tune_pid", ["--kp-range", "1", "1", "--ki-range", "0", "0",
                                           "--kd-range", "0", "0"], "nothing to tune"),
    "tune: out not json": ("tune_pid", ["--out", "gains.txt"], "must end in .json"),
    "tune: out exists": ("tune_pid", ["--out", "{ck_not}"], "already exists; pass --overwrite"),
    "tune: duration": ("tune_pid", ["--duration", "0.5"], "--duration"),
    # -- scoreboard.py --------------------------------------------------------------------------
    "board: seed negative": ("scoreboard", ["--seeds", "-1"], "--seeds"),
    "board: seed twice": ("scoreboard", ["--seeds", "3", "3"], "--seeds: each seed once"),
    "board: payload": ("scoreboard", ["--payloads", "-1"], "--payloads"),
    "board: controller": ("scoreboard", ["--controllers", "lqr"], "--controllers"),
    "board: gains missing": ("scoreboard", ["--gains", "gone.json"],
                             "gone.json: gains file not found"),
    "board: not a gains file": ("scoreboard", ["--gains", "{cfg_unknown}"], "not a gains file"),
    "board: gains bad option": ("scoreboard", ["--gains", "{gains_bad}"], "has no option 'kq'"),
    "board: variant": ("scoreboard", ["--variants", "windy"], "unknown variant 'windy'"),
    "board: duration": ("scoreboard", ["--duration", "0"], "--duration"),
    "board: checkpoint": ("scoreboard", ["--checkpoint", "{ck_not}"], "not a checkpoint"),
    "board: out holds files": ("scoreboard", ["--out", "{full}"], "already holds files"),
}

# flags every case gets unless it sets them (short runs, nothing written into the repository)
DEFAULTS = {"run_arm": [("--duration", "1"), ("--no-video", None)],
            "eval_step": [("--no-video", None)], "eval_load": [("--no-video", None)],
            "train_ann": [("--quiet", None)], "eval_faults": [], "tune_pid": [("--quiet", None)],
            "scoreboard": [("--no-figures", None)]}


def _argv(name: str, argv: list[str], files: dict, out: Path) -> list[str]:
    argv = [a.format(**files) for a in argv]
    for flag, value in DEFAULTS[name]:
        if flag not in argv:
            argv += [flag] + ([value] if value else [])
    if "--out" not in argv:  # a gains file for tune_pid.py, a folder for the others
        argv += ["--out", str(out) + (".json" if name == "tune_pid" else "")]
    return argv


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return make_files(tmp_path_factory.mktemp("bad_inputs"))


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_exits_2_with_one_line(case, files, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # relative paths in the table resolve here
    name, argv, needle = CASES[case]
    argv = _argv(name, argv, files, tmp_path / "out")
    mod = script(name)
    with pytest.raises(SystemExit) as exc:
        run_main(mod.main, mod.PROG, argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"{mod.PROG}: error: ")
    assert needle in lines[0], lines[0]
    assert not (tmp_path / "out").exists()  # refused before any output
    assert not (tmp_path / "out.json").exists()
    assert (files["full"] / "old.txt").read_text() == "keep me"
