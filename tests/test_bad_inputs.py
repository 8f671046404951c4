"""Bad inputs to every script: exit code 2, exactly one line on stderr that names the flag,
file or setting, and no traceback. The scripts run in-process (``cli.run(argv, prog)``), so
the whole table takes a few seconds; every error fires before any simulation or training."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from armsim.experiments import cli
from armsim.model import MODEL_DIR
from controllers.ann import DEFAULT_CHECKPOINT as NEW_CHECKPOINT
from controllers.ann_mrc import DEFAULT_CHECKPOINT

ROOT = Path(__file__).resolve().parent.parent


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
    make_reliability_files(d, f, text)
    return f


def make_reliability_files(d: Path, f: dict, text) -> None:
    """The files of the reliability cases (issue: no input silently corrupts a result)."""
    import numpy as np

    def raw(name: str, body: bytes) -> None:
        f[name.split(".")[0]] = d / name
        (d / name).write_bytes(body)

    # results folders: an armsim run's, one held by a live run, a link, damaged sweeps
    run = d / "armsim_run"
    run.mkdir()
    (run / ".armsim-run.json").write_text(json.dumps({"script": "run_arm.py", "pid": 1}))
    (run / "manifest.json").write_text(json.dumps({"created_utc": "x", "git_commit": "x",
                                                   "versions": {}}))
    (run / "trajectory.csv").write_text("keep me")
    f["armsim_run"] = run
    (d / "link_target").mkdir()
    (d / "link_dir").symlink_to(d / "link_target")
    f["link_dir"], f["link_target"] = d / "link_dir", d / "link_target"
    for name, body in (("sweep_damaged", '{"hidden_sizes": [5, 10'), ("sweep_list", "[1, 2]")):
        sw = d / name
        sw.mkdir()
        (sw / ".armsim-run.json").write_text(json.dumps({"script": "sweep_network_size.py"}))
        (sw / "sweep_config.json").write_text(body)
        f[name] = sw
    # MJCF variants of arm_models/ (scene.xml includes arm.xml)
    arm_xml = (MODEL_DIR / "arm.xml").read_text()
    scene_xml = (MODEL_DIR / "scene.xml").read_text()

    def mjcf(name: str, arm: str = arm_xml, scene: str = scene_xml) -> None:
        folder = d / name
        folder.mkdir()
        (folder / "arm.xml").write_text(arm)
        (folder / "scene.xml").write_text(scene)
        f[name] = folder / "scene.xml"

    def arm_with(old: str, new: str) -> str:
        assert old in arm_xml, old
        return arm_xml.replace(old, new)

    motor = '<motor name="motor" joint="shoulder" gear="1"/>'
    spinner = ('<body name="spinner" pos="1 0 0.5"><joint name="elbow" axis="0 1 0"/>'
               '<inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/></body>\n'
               '    <body name="ghost"')
    mjcf("mj_gear", arm_with(motor, motor.replace('gear="1"', 'gear="100"')))
    mjcf("mj_slide", arm_with('type="hinge"', 'type="slide"'))
    mjcf("mj_payload_joint", arm_with('<body name="payload" pos="0 0 -0.3">',
                                      '<body name="payload" pos="0 0 -0.3"><joint name="swing"/>'))
    mjcf("mj_payload_world", arm_with('<body name="payload" pos="0 0 -0.3">',
                                      '<body name="tip" pos="0 0 -0.3">').replace(
        '    <body name="ghost"', '<body name="payload" pos="0 0 0.2"><inertial pos="0 0 0" '
        'mass="0.5" diaginertia="1e-4 1e-4 1e-4"/></body>\n    <body name="ghost"'))
    mjcf("mj_ghost", arm_with('mocap="true"', 'mocap="false"'))
    mjcf("mj_position", arm_with(motor, '<position name="motor" joint="shoulder" kp="10"/>'))
    mjcf("mj_ctrlrange", arm_with(motor, motor.replace("/>", ' ctrlrange="-1 1"/>')))
    mjcf("mj_two_actuators", arm_with(motor, motor + '\n    <motor name="helper" '
                                                     'joint="shoulder"/>'))
    mjcf("mj_other_joint", arm_with('    <body name="ghost"', spinner).replace(
        motor, '<motor name="motor" joint="elbow" gear="1"/>'))
    mjcf("mj_two_joints", arm_with('<joint class="gearmotor" name="shoulder"/>',
                                   '<joint class="gearmotor" name="shoulder"/>'
                                   '<joint name="twist" axis="1 0 0"/>'))
    mjcf("mj_offscreen", scene=scene_xml.replace('offwidth="1920" offheight="1080"',
                                                 'offwidth="320" offheight="240"'))
    text("cfg_offscreen.json", json.dumps({"model_xml": str(f["mj_offscreen"])}))
    laughs = "".join(f'<!ENTITY l{k} "{f"&l{k - 1};" * 10}">' for k in range(1, 10))
    text("mj_laughs.xml", f'<?xml version="1.0"?><!DOCTYPE m [<!ENTITY l0 "ha">{laughs}]>'
                          f'<mujoco model="&l9;"><worldbody/></mujoco>')
    text("mj_system.xml", '<mujoco><include file="/etc/passwd"/><worldbody/></mujoco>')
    # configs
    for name, body in {
        "cfg_counts_true": '{"sensor": {"counts_per_rev": true}}',
        "cfg_payload_true": '{"arm": {"payload_kg": true}}',
        "cfg_dup": '{"arm": {"payload_kg": 1.0, "payload_kg": 2.0}}',
        "cfg_step_late": '{"reference": {"kind": "step", "time_s": 5}}',
        "cfg_deep": "[" * 100_000 + "]" * 100_000,
        "cfg_bigint": '{"sim": {"seed": 1' + "0" * 5000 + "}}",
        "cfg_counts_huge": '{"sensor": {"counts_per_rev": 1' + "0" * 400 + "}}",
        "cfg_counts_inf": '{"sensor": {"counts_per_rev": 1e400}}',
        "cfg_payload_inf": '{"arm": {"payload_kg": 1e400}}',
        "cfg_rand_neg": '{"reference": {"kind": "random_steps", "seed": -1}}',
        "cfg_rand_frac": '{"reference": {"kind": "random_steps", "seed": 1.5}}',
        "cfg_torque": '{"motor": {"torque_constant_nm_per_a": 1e30}}',
        "cfg_huge_value": json.dumps({"arm": {"payload_kg": "x" * 5_000_000}}),
        "cfg_nan": '{"arm": {"payload_kg": NaN}}',
    }.items():
        text(f"{name}.json", body)
    raw("cfg_latin1.json", b'{"controller": "p\xe9d"}')
    text("cfg_ckpt_long.json", json.dumps({"controller": "ann-mrc",
                                           "options": {"checkpoint": "c" * 5000}}))
    text("cfg_model_nul.json", json.dumps({"model_xml": "scene\0.xml"}))
    text("cfg_csv_long.json", json.dumps({"reference": {"kind": "csv", "path": "r" * 5000}}))
    # reference CSVs
    text("csv_field.csv", "time_s,reference_rad\n0,0\n1," + '"' + "1" * 200_000 + '"\n')
    raw("csv_latin1.csv", b"time_s,reference_rad\n0,0\n1,0.1 \xe9\n")
    (d / "dir.csv").mkdir()
    os.mkfifo(d / "fifo.csv")  # reading it would wait forever
    f["csv_fifo"] = d / "fifo.csv"
    f["csv_dir"] = d / "dir.csv"
    # checkpoints: the shipped one with one thing changed
    meta = json.loads(DEFAULT_CHECKPOINT.read_text())
    shutil.copy(DEFAULT_CHECKPOINT.with_suffix(".npz"), d / "ck_base.npz")

    def ck(name: str, changes: dict | None = None, body: str | None = None,
           controller: dict | None = None) -> None:
        m = {**meta, "weights_file": "ck_base.npz", **(changes or {})}
        if controller:
            m["controller"] = {**meta["controller"], **controller}
        text(f"{name}.json", body if body is not None else json.dumps(m))

    ck("ck_ts_true", {"sample_time_s": True})
    ck("ck_ts_15", {"sample_time_s": 0.0015})
    ck("ck_hidden_float", controller={"hidden": 15.0})
    ck("ck_hidden_true", controller={"hidden": True})
    ck("ck_supply_text", controller={"supply_voltage_v": "24"})
    ck("ck_path", {"weights_file": "../" + DEFAULT_CHECKPOINT.with_suffix(".npz").name})
    ck("ck_dup", body=DEFAULT_CHECKPOINT.read_text().replace(
        '"format": ', '"seed": 3, "seed": 4, "format": ', 1))
    ck("ck_deep", body='{"format": ' + "[" * 100_000 + "]" * 100_000 + "}")
    with np.load(DEFAULT_CHECKPOINT.with_suffix(".npz")) as z:
        arrays = {k: np.array(z[k]) for k in z.files}
    arrays["controller.w1"][0, 0] = np.nan
    import hashlib
    import io as _io

    buf = _io.BytesIO()
    np.savez(buf, **arrays)
    (d / "ck_nan.npz").write_bytes(buf.getvalue())
    ck("ck_nan", {"weights_file": "ck_nan.npz",
                  "weights_sha256": hashlib.sha256(buf.getvalue()).hexdigest()})

    # the new controller's checkpoint (ann), the shipped one with one thing changed
    new_meta = json.loads(NEW_CHECKPOINT.read_text())
    shutil.copy(NEW_CHECKPOINT.with_suffix(".npz"), d / "nf_base.npz")

    def nf(name: str, changes: dict | None = None, scalars: dict | None = None,
           body: str | None = None) -> None:
        m = {**new_meta, "weights_file": "nf_base.npz", **(changes or {})}
        if scalars:
            m["scalars"] = {k: v for k, v in {**new_meta["scalars"], **scalars}.items()
                            if v is not None}
        text(f"{name}.json", body if body is not None else json.dumps(m))

    nf("nf_trunc", body=NEW_CHECKPOINT.read_text()[:300])
    nf("nf_version", {"format_version": 2})
    nf("nf_hidden", {"network": {**new_meta["network"], "hidden": 8}})
    nf("nf_inputs", {"network": {**new_meta["network"], "features": ["angle"]}})
    nf("nf_scalar_nan", body=json.dumps({**new_meta, "weights_file": "nf_base.npz"}).replace(
        '"kp": ', '"kp": NaN, "x": ', 1))
    nf("nf_scalar_range", scalars={"kp": -1.0})
    nf("nf_scalar_missing", scalars={"gamma_i": None})
    nf("nf_scalar_text", scalars={"ki": "400"})
    nf("nf_payload_order", scalars={"initial_payload_kg": 3.0})
    nf("nf_dt", {"control_dt_s": 0.0})
    nf("nf_model", {"reference_model": {"natural_frequency_rad_s": -3.0}})
    text("nf_no_scalars.json", json.dumps(
        {k: v for k, v in new_meta.items() if k != "scalars"} | {"weights_file": "nf_base.npz"}))
    (d / "nf_short.npz").write_bytes(NEW_CHECKPOINT.with_suffix(".npz").read_bytes()[:-40])
    nf("nf_short", {"weights_file": "nf_short.npz"})
    with np.load(NEW_CHECKPOINT.with_suffix(".npz")) as z:
        nf_arrays = {k: np.array(z[k]) for k in z.files}
    for name, change in (("nf_nan", {"w0": np.full_like(nf_arrays["w0"], np.nan)}),
                         ("nf_shape", {"w1": nf_arrays["w1"][:, :3]}),
                         ("nf_sd", {"sd": np.zeros_like(nf_arrays["sd"])}),
                         ("nf_lack", None)):
        arrays = {**nf_arrays, **(change or {})}
        if change is None:
            arrays.pop("a1")
        buf = _io.BytesIO()
        np.savez(buf, **arrays)
        (d / f"{name}.npz").write_bytes(buf.getvalue())
        nf(name, {"weights_file": f"{name}.npz",
                  "weights_sha256": hashlib.sha256(buf.getvalue()).hexdigest()})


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
    "run: gain for the ann": ("run_arm", ["--controller", "ann-mrc", "--kd", "3"],
                              "--kd applies to --controller pid/pid2dof only"),
    "run: checkpoint for the pid": ("run_arm", ["--checkpoint", "x.json"],
                                    "--checkpoint applies to --controller"),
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
    "ckpt: truncated json": ("run_arm", ["--controller", "ann-mrc", "--checkpoint", "{ck_trunc}"],
                             "ck_trunc.json: bad JSON"),
    "ckpt: truncated weights": ("run_arm", ["--controller", "ann-mrc", "--checkpoint", "{ck_npz}"],
                                "ck_npz.npz: weights do not match the SHA-256"),
    "ckpt: other architecture": ("run_arm", ["--controller", "ann-mrc", "--checkpoint",
                                             "{ck_arch}"],
                                 "ck_arch.json: 'controller.w1' has shape"),
    "ckpt: not a checkpoint": ("run_arm", ["--controller", "ann-mrc", "--checkpoint", "{ck_not}"],
                               "ck_not.json: not a checkpoint"),
    "ckpt: missing": ("run_arm", ["--controller", "ann-mrc", "--checkpoint", "gone.json"],
                      "gone.json: checkpoint not found"),
    # -- the new controller's checkpoints (run_arm.py --controller ann) ------------------
    "new ckpt: truncated json": ("run_arm", ["--controller", "ann", "--checkpoint",
                                             "{nf_trunc}"], "nf_trunc.json: bad JSON"),
    "new ckpt: the study's checkpoint": ("run_arm", ["--controller", "ann", "--checkpoint",
                                                     str(DEFAULT_CHECKPOINT)],
                                         "not a checkpoint (no \"format\": "
                                         "\"armsim-ann-ff-controller\")"),
    "new ckpt: other version": ("run_arm", ["--controller", "ann", "--checkpoint",
                                            "{nf_version}"],
                                "format_version 2 is not supported"),
    "new ckpt: weights truncated": ("run_arm", ["--controller", "ann", "--checkpoint",
                                                "{nf_short}"],
                                    "nf_short.npz: weights do not match the SHA-256"),
    "new ckpt: hidden mismatch": ("run_arm", ["--controller", "ann", "--checkpoint",
                                              "{nf_hidden}"],
                                  "network.hidden 8 does not match the weights"),
    "new ckpt: other inputs": ("run_arm", ["--controller", "ann", "--checkpoint", "{nf_inputs}"],
                               "network inputs"),
    "new ckpt: NaN weights": ("run_arm", ["--controller", "ann", "--checkpoint", "{nf_nan}"],
                              "network array w0 holds NaN or infinite values"),
    "new ckpt: weights of another shape": ("run_arm", ["--controller", "ann", "--checkpoint",
                                                       "{nf_shape}"],
                                           "network array w1 has shape"),
    "new ckpt: zero input std": ("run_arm", ["--controller", "ann", "--checkpoint", "{nf_sd}"],
                                 "input std and output scale must be > 0"),
    "new ckpt: an array missing": ("run_arm", ["--controller", "ann", "--checkpoint",
                                               "{nf_lack}"], "network arrays lack a1"),
    "new ckpt: NaN scalar": ("run_arm", ["--controller", "ann", "--checkpoint",
                                         "{nf_scalar_nan}"],
                             "scalar kp must be a number in [0, 10000], got nan"),
    "new ckpt: scalar out of range": ("run_arm", ["--controller", "ann", "--checkpoint",
                                                  "{nf_scalar_range}"],
                                      "scalar kp must be a number in [0, 10000], got -1.0"),
    "new ckpt: scalar missing": ("run_arm", ["--controller", "ann", "--checkpoint",
                                             "{nf_scalar_missing}"], "missing scalar gamma_i"),
    "new ckpt: scalar a string": ("run_arm", ["--controller", "ann", "--checkpoint",
                                              "{nf_scalar_text}"],
                                  "scalars must be an object of numbers"),
    "new ckpt: payload range": ("run_arm", ["--controller", "ann", "--checkpoint",
                                            "{nf_payload_order}"],
                                "payload_min_kg <= initial_payload_kg <= payload_max_kg"),
    "new ckpt: no scalars": ("run_arm", ["--controller", "ann", "--checkpoint",
                                         "{nf_no_scalars}"], "metadata lacks 'scalars'"),
    "new ckpt: control period 0": ("run_arm", ["--controller", "ann", "--checkpoint",
                                               "{nf_dt}"], "bad control_dt_s 0.0"),
    "new ckpt: bad reference model": ("run_arm", ["--controller", "ann", "--checkpoint",
                                                  "{nf_model}"], "bad reference_model"),
    "new ckpt: another control period": ("run_arm", ["--controller", "ann", "--control-dt",
                                                     "0.002"],
                                         "tuned at a control period of 0.001 s"),
    "new ckpt: missing": ("run_arm", ["--controller", "ann", "--checkpoint", "gone.json"],
                          "gone.json: checkpoint not found"),
    "train_neural: checkpoint exists": ("train_ann", ["--out", str(NEW_CHECKPOINT)],
                                        "already exists; pass --overwrite"),
    "train_neural: bad popsize": ("train_ann", ["--popsize", "1"], "--popsize: 1 is outside"),
    "tune: randomized with another metric": ("tune_pid", ["--cases", "randomized", "--metric",
                                                          "HoldOffset"],
                                             "on randomized cases the metric is TrackingLoss"),
    "tune: cases unknown": ("tune_pid", ["--cases", "random"], "--cases: invalid choice"),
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
                        "unknown controller 'lqr'; registered: pid"),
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
    "train: hidden zero": ("train_ann_mrc", ["--hidden", "0"], "--hidden: 0 is outside [1, 1000]"),
    "train: hidden fraction": ("train_ann_mrc", ["--hidden", "1.5"], "'1.5' is not an integer"),
    "train: epochs zero": ("train_ann_mrc", ["--epochs", "0"], "--epochs"),
    "train: epochs text": ("train_ann_mrc", ["--epochs", "x"], "--epochs: 'x' is not an integer"),
    "train: plant epochs negative": ("train_ann_mrc", ["--plant-epochs", "-1"], "--plant-epochs"),
    "train: one episode": ("train_ann_mrc", ["--episodes", "1"], "--episodes: 1 is outside [2"),
    "train: no sequences": ("train_ann_mrc", ["--sequences", "0"], "--sequences"),
    "train: batch zero": ("train_ann_mrc", ["--batch-size", "0"], "--batch-size"),
    "train: payload range reversed": ("train_ann_mrc", ["--payload-range", "1", "0"],
                                      "--payload-range 1 0: LO must not exceed HI"),
    "train: payload range too big": ("train_ann_mrc", ["--payload-range", "0", "200"],
                                     "--payload-range"),
    "train: seed negative": ("train_ann_mrc", ["--seed", "-1"], "--seed"),
    "train: threads zero": ("train_ann_mrc", ["--threads", "0"], "--threads"),
    "train: activation": ("train_ann_mrc", ["--activation", "relu"], "'relu'"),
    "train: checkpoint exists": ("train_ann_mrc", ["--out", "{ckpt_exists}"],
                                 "c.json already exists; pass --overwrite"),
    "train: folder holds files": ("train_ann_mrc", ["--out", "{full}"], "already holds files"),
    "train: run dir holds files": ("train_ann_mrc", ["--run-dir", "{full}"], "already holds files"),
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
    "tune: not a pid": ("tune_pid", ["--controller", "ann"], "controller ann has no option 'kp'"),
    "tune: feedforward of a pid": ("tune_pid", ["--kff-vel-range", "0", "1"],
                                   "controller pid has no option 'kff_vel'"),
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

LONG = "p" * 5000  # a path beyond every file system's limits
HUGE = "x" * 5_000_000  # a value that must not come back whole in a message

# The reliability issue's families (no input silently corrupts, loses or falsifies a result;
# no traceback from any input). Family 1 (media) and 2 (signals) need a disk or a process:
# tests/test_reliability.py and tests/test_signals.py.
RELIABILITY_CASES = {
    # -- 3: output folders: every flag checked before any file is touched -----------------
    "out: overwrite onto a symlink": ("run_arm", ["--out", "{link_dir}", "--overwrite"],
                                      "is a symbolic link; --overwrite never"),
    "out: overwrite onto a file": ("run_arm", ["--out", "{a_file}", "--overwrite"],
                                   "a_file is a file"),
    "out: overwrite a folder armsim did not write": (
        "run_arm", ["--out", "{full}", "--overwrite"], "holds files that no armsim run wrote"),
    "out: name too long": ("run_arm", ["--out", LONG], "--out: pppp"),
    "out: NUL in the name": ("run_arm", ["--out", "a\0b"], "cannot hold a NUL byte"),
    "sweep: ray address without ray, overwrite": (
        "sweep_network_size", ["--overwrite", "--ray-address", "auto", "--out", "{armsim_run}"],
        "--ray-address needs --executor ray"),
    "sweep: another script's folder": ("sweep_network_size", ["--out", "{armsim_run}"],
                                       "armsim_run already holds files"),
    "sweep: a folder armsim did not write": ("sweep_network_size", ["--out", "{full}"],
                                             "full already holds files"),
    "sweep: overwrite a folder armsim did not write": (
        "sweep_network_size", ["--out", "{full}", "--overwrite"], "no armsim run wrote"),
    "sweep: overwrite onto a symlink": ("sweep_network_size", ["--out", "{link_dir}",
                                                               "--overwrite"], "symbolic link"),
    "reproduce: another script's folder": ("reproduce_paper", ["--out", "{armsim_run}"],
                                           "armsim_run already holds files"),
    "bench: out holds files": ("bench", ["--out", "{full}"], "already holds files"),
    "bench: out is a file": ("bench", ["--out", "{a_file}"], "a_file is a file"),
    "load: overwrite onto a symlink": ("eval_load", ["--out", "{link_dir}", "--overwrite"],
                                       "symbolic link"),
    "faults: overwrite a folder armsim did not write": (
        "eval_faults", ["--out", "{full}", "--overwrite"], "no armsim run wrote"),
    "train: overwrite onto a symlink": ("train_ann_mrc", ["--out", "{link_dir}", "--overwrite"],
                                        "symbolic link"),
    # -- 4: a custom MJCF that would run other physics --------------------------------------
    "mjcf: gear 100": ("run_arm", ["--model", "{mj_gear}"],
                       "the actuator 'motor' must have gear=\"1\""),
    "mjcf: slide joint": ("run_arm", ["--model", "{mj_slide}"],
                          "the joint 'shoulder' must be a hinge, not a slide joint"),
    "mjcf: payload with a joint": ("run_arm", ["--model", "{mj_payload_joint}"],
                                   "the body 'payload' must be a child of 'link'"),
    "mjcf: payload not on the link": ("run_arm", ["--model", "{mj_payload_world}"],
                                      "the body 'payload' must be a child of 'link'"),
    "mjcf: ghost not mocap": ("run_arm", ["--model", "{mj_ghost}"],
                              "the body 'ghost' must be a mocap body"),
    "mjcf: position actuator": ("run_arm", ["--model", "{mj_position}"],
                                "must be a plain <motor>"),
    "mjcf: control range": ("run_arm", ["--model", "{mj_ctrlrange}"],
                            "must not limit its control or force"),
    "mjcf: a second actuator on the joint": ("run_arm", ["--model", "{mj_two_actuators}"],
                                             "'helper' drives it too"),
    "mjcf: motor on another joint": ("run_arm", ["--model", "{mj_other_joint}"],
                                     "the actuator 'motor' must drive the joint 'shoulder'"),
    "mjcf: two joints on the link": ("run_arm", ["--model", "{mj_two_joints}"],
                                     "the body 'link' must have one joint"),
    "mjcf: framebuffer smaller than the video": (
        "run_arm", ["--model", "{mj_offscreen}", "--with-video"],
        "a video of 640x480 does not fit its offscreen framebuffer of 320x240"),
    "mjcf: framebuffer, side by side": (
        "eval_step", ["--config", "{cfg_offscreen}", "--with-video", "--width", "1280"],
        "a video of 640x480 does not fit"),
    "mjcf: torque constant 1e30": ("run_arm", ["--config", "{cfg_torque}"],
                                   "peak joint torque"),
    "mjcf: billion laughs": ("run_arm", ["--model", "{mj_laughs}"], "mj_laughs.xml: "),
    "mjcf: include of a system file": ("run_arm", ["--model", "{mj_system}"],
                                       "mj_system.xml: does not parse"),
    "mjcf: name too long": ("run_arm", ["--model", LONG + ".xml"], "--model: pppp"),
    # -- 5: values accepted but wrong ---------------------------------------------------
    "cfg: counts per rev true": ("run_arm", ["--config", "{cfg_counts_true}"],
                                 "'sensor.counts_per_rev' must be an integer, got True"),
    "cfg: payload true": ("run_arm", ["--config", "{cfg_payload_true}"],
                          "'arm.payload_kg' must be a number, got True"),
    "cfg: duplicate keys": ("run_arm", ["--config", "{cfg_dup}"],
                            "the key 'payload_kg' appears twice in one object"),
    "cfg: NaN": ("run_arm", ["--config", "{cfg_nan}"], "'arm.payload_kg' must be a finite"),
    "cfg: configured step after the end": ("run_arm", ["--config", "{cfg_step_late}"],
                                           "the step at 5 s is not inside the run"),
    "run: option true as a gain": ("run_arm", ["--option", "kp=true"],
                                   "kp must be a finite number"),
    "ann: control period not dividing": ("run_arm", ["--controller", "ann-mrc", "--control-dt",
                                                     "0.03"],
                                         "the control period 0.03 s does not divide"),
    "ckpt: sample time true": ("run_arm", ["--controller", "ann-mrc", "--checkpoint",
                                           "{ck_ts_true}"], "bad sample_time_s True"),
    "ckpt: sample time 1.5 ms": ("run_arm", ["--controller", "ann-mrc", "--checkpoint",
                                             "{ck_ts_15}"],
                                 "sample_time_s 0.0015 s is not a whole multiple of the 0.001"),
    "ckpt: NaN weights": ("run_arm", ["--controller", "ann-mrc", "--checkpoint", "{ck_nan}"],
                          "'controller.w1' holds NaN or infinite values"),
    "ckpt: hidden a float": ("run_arm", ["--controller", "ann-mrc", "--checkpoint",
                                         "{ck_hidden_float}"],
                             "'controller.hidden' must be an integer in [0, 1e6], got 15.0"),
    "ckpt: hidden true": ("run_arm", ["--controller", "ann-mrc", "--checkpoint",
                                      "{ck_hidden_true}"],
                          "'controller.hidden' must be an integer"),
    "ckpt: supply a string": ("run_arm", ["--controller", "ann-mrc", "--checkpoint",
                                          "{ck_supply_text}"],
                              "'controller.supply_voltage_v' must be a number, got '24'"),
    "ckpt: weights outside its folder": ("run_arm", ["--controller", "ann-mrc", "--checkpoint",
                                                     "{ck_path}"],
                                         "weights_file must be a file name beside the JSON"),
    "ckpt: duplicate keys": ("run_arm", ["--controller", "ann-mrc", "--checkpoint", "{ck_dup}"],
                             "the key 'seed' appears twice"),
    "ckpt: nested deeply": ("run_arm", ["--controller", "ann-mrc", "--checkpoint", "{ck_deep}"],
                            "nested too deeply"),
    # -- 6: what used to end in a traceback ----------------------------------------------
    "cfg: nested 100000 deep": ("run_arm", ["--config", "{cfg_deep}"],
                                "cfg_deep.json: nested too deeply to be a config file"),
    "cfg: 5000-digit integer": ("run_arm", ["--config", "{cfg_bigint}"],
                                "Exceeds the limit (4300 digits)"),
    "cfg: 10^400 counts per rev": ("run_arm", ["--config", "{cfg_counts_huge}"],
                                   "'sensor.counts_per_rev' must be an integer below 2^63"),
    "cfg: 1e400 counts per rev": ("run_arm", ["--config", "{cfg_counts_inf}"],
                                  "'sensor.counts_per_rev' must be an integer, got inf"),
    "cfg: 1e400 payload": ("run_arm", ["--config", "{cfg_payload_inf}"],
                           "'arm.payload_kg' must be a finite number, got inf"),
    "cfg: random steps seed -1": ("run_arm", ["--config", "{cfg_rand_neg}"],
                                  "random steps seed must be an integer >= 0, got -1"),
    "cfg: random steps seed 1.5": ("run_arm", ["--config", "{cfg_rand_frac}"],
                                   "'reference.seed' must be an integer, got 1.5"),
    "cfg: not UTF-8": ("run_arm", ["--config", "{cfg_latin1}"], "cfg_latin1.json: cannot read"),
    "cfg: name too long": ("run_arm", ["--config", LONG + ".json"], "--config: pppp"),
    "cfg: a folder": ("run_arm", ["--config", "{full}"], "a folder, not a config file"),
    "cfg: a device": ("run_arm", ["--config", "/dev/zero"],
                      "/dev/zero: not a regular file; a config file must be one"),
    "cfg: checkpoint name too long": ("run_arm", ["--config", "{cfg_ckpt_long}"],
                                      "cannot read the checkpoint: File name too long"),
    "cfg: NUL in the model path": ("run_arm", ["--config", "{cfg_model_nul}"],
                                   "a path cannot hold a NUL byte"),
    "cfg: reference name too long": ("run_arm", ["--config", "{cfg_csv_long}"],
                                     "cannot read the reference file: File name too long"),
    "csv: a pipe": ("run_arm", ["--reference", "{csv_fifo}"],
                    "fifo.csv: not a regular file; a reference file must be one"),
    "ckpt: name too long": ("run_arm", ["--controller", "ann-mrc", "--checkpoint", LONG],
                            "--checkpoint: pppp"),
    "csv: name too long": ("run_arm", ["--reference", LONG + ".csv"],
                           "cannot read the reference file: File name too long"),
    "csv: field beyond the csv limit": ("run_arm", ["--reference", "{csv_field}"],
                                        "csv_field.csv: not a CSV table: field larger than"),
    "csv: not UTF-8": ("run_arm", ["--reference", "{csv_latin1}"],
                       "csv_latin1.csv: cannot read"),
    "csv: a folder": ("run_arm", ["--reference", "{csv_dir}"],
                      "dir.csv: a folder, not a reference file"),
    "sweep: damaged sweep_config.json": ("sweep_network_size", ["--out", "{sweep_damaged}"],
                                         "sweep_config.json: not valid JSON"),
    "sweep: sweep_config.json not an object": ("sweep_network_size", ["--out", "{sweep_list}"],
                                               "not a sweep configuration"),
    "sweep: out name too long": ("sweep_network_size", ["--out", LONG], "--out: pppp"),
    "train: out name too long": ("train_ann_mrc", ["--out", LONG + ".json"], "--out: pppp"),
    "env: MUJOCO_GL unknown": ("run_arm", [], "MUJOCO_GL='sdl' is not a rendering backend",
                               {"env": {"MUJOCO_GL": "sdl"}}),
    "env: a run larger than the memory": (
        "run_arm", ["--duration", "100"], "of memory, more than 50% of the 1 MB available; "
        "shorten the run", {"memory": 1_000_000}),
    "env: a batch larger than the memory": (
        "eval_load", ["--controllers", "pid"], "physics steps x 9 arm(s) needs about",
        {"memory": 20_000_000}),
    # -- 7: messages: values cut --------------------------------------------------------
    "msg: huge --reference": ("run_arm", ["--reference", HUGE],
                              "--reference 'xxxxxxxx"),
    "msg: huge --controller": ("run_arm", ["--controller", HUGE], "characters)"),
    "msg: huge --option": ("run_arm", ["--option", "kp=" + HUGE], "characters)"),
    "msg: huge --payload": ("run_arm", ["--payload", HUGE], "characters) is not a number"),
    "msg: huge config value": ("run_arm", ["--config", "{cfg_huge_value}"],
                               "must be a number, got 'xxxxxxxx"),
    "msg: huge --activation": ("train_ann_mrc", ["--activation", HUGE], "characters)"),
}
CASES.update(RELIABILITY_CASES)

# flags every case gets unless it sets them (short runs, nothing written into the repository)
DEFAULTS = {"run_arm": [("--duration", "1"), ("--no-video", None)],
            "eval_step": [("--no-video", None)], "eval_load": [("--no-video", None)],
            "train_ann_mrc": [("--quiet", None)], "eval_faults": [],
            "tune_pid": [("--quiet", None)],
            "scoreboard": [("--no-figures", None)], "sweep_network_size": [("--quiet", None)],
            "train_ann": [("--quiet", None)],
            "reproduce_paper": [("--no-video", None)], "bench": []}


def _argv(name: str, argv: list[str], files: dict, out: Path) -> list[str]:
    argv = [a.format(**files) if len(a) < 10_000 else a for a in argv]
    video = "--with-video" in argv  # the case needs the video: no --no-video
    argv = [a for a in argv if a != "--with-video"]
    for flag, value in DEFAULTS[name]:
        if flag not in argv and not (video and flag == "--no-video"):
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
    name, argv, needle, *extra = CASES[case]
    setup = extra[0] if extra else {}
    for key, value in setup.get("env", {}).items():
        monkeypatch.setenv(key, value)
    if "memory" in setup:
        import armsim.resources

        monkeypatch.setattr(armsim.resources, "available_memory_bytes",
                            lambda: setup["memory"])
    argv = _argv(name, argv, files, tmp_path / "out")
    code = cli.run(argv, f"{name}.py")
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"{name}.py: error: ")
    assert needle in lines[0], lines[0][:300]
    assert len(lines[0]) < 2200  # a huge value never comes back whole
    assert "root:" not in lines[0] and "hahaha" not in lines[0]  # no file leaked, no entities
    assert not (tmp_path / "out").exists()  # refused before any output
    assert not (tmp_path / "out.json").exists()
    assert (files["full"] / "old.txt").read_text() == "keep me"
    assert (files["armsim_run"] / "trajectory.csv").read_text() == "keep me"
    assert not list(files["link_target"].iterdir())
