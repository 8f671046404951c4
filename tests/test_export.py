"""The C export (controllers.codegen, armsim.experiments.export): every exportable controller
compiled with cc -std=c99 -Wall -Wextra -Werror -O2, its harness replaying a recorded
closed-loop run (random steps, payload changes, sensor noise, 20 000 calls) against the
Python controller's outputs; the compiled code in the loop, batched, through the registry;
a perturbed constant caught; the not-exportable controllers refused.

The system's C compiler is a dependency of these tests: without ``cc`` they fail, naming it
(``.ci/run`` installs it), never skip."""

import dataclasses
import os
import pickle
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from armsim.errors import UserError
from armsim.experiments import export
from controllers import registry

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "scripts" / "export_controller.py"
CASES = {"pid": {}, "pid2dof": {"gains": "pid2dof-ff-tuned"}, "ctff": {"gains": "ctff-tuned"},
         "ctff-adaptive": {"gains": "ctff-adaptive-tuned"}, "ann": {}, "ann-adaptive": {},
         "ann-mrc": {}}
# the harness's bars (export.tolerance_v), restated: float32 ctff-adaptive's is wider (export.py
# FLOAT32_TOLERANCE_V says why)
# one worker builds the module's exports once (``exported``), not each worker its own copy
pytestmark = pytest.mark.xdist_group("export")
BARS = {"float64": 1e-9, "float32": 1e-3}
WIDER_FLOAT32 = {"ctff-adaptive": 5e-3}
PRECISIONS = ("float64", "float32")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Per controller: the source, its recorded vectors (the default 20 s run), and per
    precision the generated code with its harness compiled."""
    export.compiler()  # no cc: every test here fails with the one-line reason
    out, jobs = {}, []
    for name, kw in CASES.items():
        src = export.source(name, **kw)
        vectors = export.record(src)
        folder = tmp_path_factory.mktemp(name)
        vpath = folder / "vectors.txt"
        export.write_vectors(vpath, vectors, name)
        for precision in PRECISIONS:
            code = export.generate(src, precision)
            build = folder / precision
            build.mkdir()
            export._write_sources(code, build)
            jobs.append((name, precision, code, build))
        out[name] = (src, vectors, vpath, {})
    with ThreadPoolExecutor(2) as pool:  # two compilers at once
        exes = list(pool.map(lambda j: export.build_harness(j[2], j[3]), jobs))
    for (name, precision, code, build), exe in zip(jobs, exes, strict=True):
        out[name][3][precision] = (code, build, exe)
    return out


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("name", list(CASES))
def test_the_c_code_matches_python_on_every_sample(exported, name, precision):
    src, vectors, vpath, codes = exported[name]
    code, _, exe = codes[precision]
    assert len(vectors) >= 20_000
    assert np.ptp(vectors.measured_rad) > 0.5  # the run moves
    bar = WIDER_FLOAT32.get(name, BARS[precision]) if precision == "float32" else \
        BARS[precision]
    assert export.tolerance_v(name, precision) == bar
    result = export.run_harness(exe, vpath, bar)
    assert result.passed, result.output
    assert result.max_error_v <= bar
    assert f"{len(vectors)} samples" in result.output


def test_a_gains_file_names_the_controller_to_export(tmp_path):
    """``--controller ctff-adaptive-tuned`` exports ctff-adaptive with that file's gains; the
    other shipped ctff gains files pass their harness (export raises ExportError if not)."""
    src = export.source("ctff-adaptive-tuned")
    assert src.name == "ctff-adaptive"
    assert src.options == registry.choice("ctff-adaptive-tuned").options
    assert any("ctff-adaptive-tuned.json" in line for line in src.provenance)
    for gains in ("ctff-tuned", "ctff-adaptive-robust"):
        (tmp_path / gains).mkdir()
        report = export.export(export.source(gains), tmp_path / gains, "float32",
                               log=lambda _: None)
        row = report.rows[0]
        assert row["max error vs Python (V)"] <= row["tolerance (V)"] <= 5e-3


def test_the_recorded_run_has_noise_payload_changes_and_random_steps(exported):
    src, vectors, _, _ = exported["ann"]
    cfg = vectors.config
    assert cfg["sensor"]["noise_std_rad"] == 1e-3
    assert len(cfg["payload_events"]) == 3
    assert cfg["reference"]["kind"] == "random_steps"
    assert len(np.unique(vectors.reference_rad)) >= 5


def test_a_perturbed_constant_is_caught(exported):
    src, vectors, vpath, codes = exported["pid2dof"]
    code, build, _ = codes["float64"]
    ki = repr(float(src.build().ki))
    assert code.source.count(f"KI = {ki};") == 1
    bad = dataclasses.replace(code, source=code.source.replace(
        f"KI = {ki};", f"KI = {float(ki) * (1 + 1e-6)!r};"))
    folder = build.parent / "perturbed"
    folder.mkdir()
    export._write_sources(bad, folder)
    result = export.run_harness(export.build_harness(bad, folder), vpath, 1e-9)
    assert not result.passed and result.max_error_v > 1e-9, result.output


def test_the_harness_refuses_bad_input(exported, tmp_path):
    _, _, _, codes = exported["pid"]
    exe = codes["float64"][2]
    p = subprocess.run([str(exe), str(tmp_path / "missing.txt"), "1e-9"], capture_output=True,
                       text=True, timeout=30)
    assert p.returncode == 2
    (tmp_path / "bad.txt").write_text("# header\n0.1 0.2\n")
    p = subprocess.run([str(exe), str(tmp_path / "bad.txt"), "x"], capture_output=True,
                       text=True, timeout=30)
    assert p.returncode == 2 and "TOLERANCE_V" in p.stderr


def test_every_constant_is_the_objects_printed_exactly(exported):
    src, _, _, codes = exported["ann"]
    ctrl = src.build()
    text = codes["float64"][0].source
    wh = re.search(r"WH\[7\]\[32\] = (.*?);", text, re.S).group(1)
    values = np.array([float(v) for v in re.findall(r"[-+0-9.e]+", wh)])
    assert np.array_equal(values, ctrl.net._wh.ravel())  # the folded weights, bit for bit
    assert f"KP = {ctrl._kp!r};" in text and f"P_MAX = {ctrl._p_hi!r};" in text
    header = codes["float64"][0].header
    assert "weights sha256 " + ctrl.info["checkpoint_meta"]["weights_sha256"] in header
    f32 = codes["float32"][0]
    assert "typedef float ann_real;" in f32.header and f"KP = {ctrl._kp!r}f;" in f32.source
    pid2dof = exported["pid2dof"][3]["float64"][0]
    assert "pid2dof-ff-tuned" in pid2dof.header and "sha256" in pid2dof.header


@pytest.mark.parametrize("name", list(CASES))
def test_the_microcontroller_files_need_nothing_but_math_h(exported, name):
    code = exported[name][3]["float32"][0]
    includes = re.findall(r"#include\s+(\S+)", code.source + code.header)
    assert includes == [f'"{code.name}.h"', "<math.h>"]
    assert not re.search(r"\b(malloc|calloc|free|printf|double)\b", code.source + code.header)
    # no mutable file-scope data: every file-scope definition is a constant or a function
    assert all(line.startswith("static const ") or "(" in line
               for line in code.source.splitlines() if line.startswith("static "))
    assert not re.search(r"^[a-z_]+ [a-z_0-9]+(\[\d+\])* *[=;]", code.source, re.M)
    assert f"void {code.name}_reset({code.name}_state *s);" in code.header
    assert f"{code.name}_real {code.name}_step({code.name}_state *s, {code.name}_real " \
           f"reference_rad, {code.name}_real measured_rad);" in code.header


def test_ann_mrc_samples_every_20_ms_and_holds(exported):
    src, vectors, _, codes = exported["ann-mrc"]
    c = export.CController(codes["float64"][0], 1, src.build())
    u = c.replay(vectors.reference_rad[:200], vectors.measured_rad[:200])
    assert np.allclose(u, vectors.voltage_v[:200], rtol=0, atol=1e-12)
    held = [len(np.unique(u[k:k + 20])) for k in range(0, 200, 20)]
    assert held == [1] * 10 and len(np.unique(u)) == 10  # a new voltage every 20 calls


def test_compiled_in_the_loop_follows_python(exported):
    """c:ann (float64) in the closed loop gives Python's trajectory; batched, each arm the
    single one's."""
    from armsim.params import ArmParams, SensorParams, SimConfig
    from armsim.plant import Plant
    from armsim.references import RandomStepsReference

    sim = SimConfig(duration_s=2.0, seed=3)
    ref = RandomStepsReference(seed=3, min_hold_s=0.5, max_hold_s=1.0)
    plant = Plant(ArmParams(payload_kg=0.8), sensor=SensorParams(noise_std_rad=1e-3),
                  config=sim)
    py = plant.run(registry.make_controller("ann", 1e-3, 24.0), ref)
    c = registry.make_controller("c:ann", 1e-3, 24.0, options={"precision": "float64"})
    assert c.name == "c:ann" and c.reference_model is not None
    cc = plant.run(c, ref)
    assert np.max(np.abs(cc.voltage_v - py.voltage_v)) < 1e-9
    assert np.max(np.abs(cc.angle_rad - py.angle_rad)) < 1e-12
    arms = [ArmParams(payload_kg=p) for p in (0.0, 0.8, 1.5)]
    batched = Plant(arms, sensor=SensorParams(noise_std_rad=1e-3), config=sim, n_arms=3,
                    seeds=[3, 3, 3])
    cb = registry.make_controller("c:ann", 1e-3, 24.0, n_arms=3,
                                  options={"precision": "float64"})
    tb = batched.run(cb, ref)
    assert np.array_equal(tb.arm(1).voltage_v, cc.voltage_v)  # the same C, arm by arm
    again = pickle.loads(pickle.dumps(cb))  # a worker process rebuilds it
    assert np.array_equal(batched.run(again, ref).arm(2).voltage_v, tb.arm(2).voltage_v)


def test_the_registry_names_compiled_controllers():
    assert {"kp", "ki", "kd", "precision"} <= set(registry.options_of("c:pid"))
    assert registry.is_vectorized("c:pid2dof")
    assert registry.spec("c:ann").checkpoint_format == registry.spec("ann").checkpoint_format
    with pytest.raises(UserError, match="controller rl is not exportable; exportable: pid, "
                                        "pid2dof, ctff, ctff-adaptive, ann, ann-adaptive, "
                                        "ann-mrc"):
        registry.spec("c:rl")
    with pytest.raises(UserError, match="precision must be one of float32, float64"):
        registry.make_controller("c:pid", 1e-3, 24.0, options={"precision": "float16"})


def plugin_file(folder: Path) -> Path:
    path = folder / "mine.py"
    path.write_text("from controllers.pid import PID\n\n\nclass Mine(PID):\n"
                    "    name = 'mine'\n")
    return path


def test_plugins_and_other_controllers_are_not_exportable(tmp_path, armsim_run):
    message = ("is not exportable; exportable: pid, pid2dof, ctff, ctff-adaptive, ann, "
               "ann-adaptive, ann-mrc")
    for name in ("rl", "voltage"):
        with pytest.raises(UserError, match=f"controller {name} {message}"):
            export.source(name)
    plugin = plugin_file(tmp_path)
    code, _, err = armsim_run("export_controller.py", "--controller", f"{plugin}:Mine",
                              "--out", tmp_path / "out")
    assert code == 2 and f"controller {plugin}:Mine {message}" in err
    assert not (tmp_path / "out").exists()
    from controllers.codegen import generate  # the subclass itself, built: refused as well

    with pytest.raises(UserError, match=f"controller mine {message}"):
        generate(registry.make_controller(f"{plugin}:Mine", 1e-3, 24.0))


@pytest.mark.slow
def test_the_script_refuses_a_plugin_with_exit_2(tmp_path):
    plugin = plugin_file(tmp_path)
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    p = subprocess.run([sys.executable, str(SCRIPT), "--controller", f"{plugin}:Mine",
                        "--out", str(tmp_path / "out")], capture_output=True, text=True,
                       cwd=tmp_path, env=env, timeout=120)
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip() == (f"export_controller.py: error: controller {plugin}:Mine is not "
                                f"exportable; exportable: pid, pid2dof, ctff, ctff-adaptive, "
                                f"ann, ann-adaptive, ann-mrc, neural-fly, ann-structural, "
                                f"ann-adaptive-structural")
    assert not (tmp_path / "out").exists()


def test_a_missing_compiler_is_one_clear_error(monkeypatch):
    monkeypatch.setattr(export.shutil, "which", lambda name: None)
    with pytest.raises(UserError, match="no C compiler: `cc` is not on PATH; install one "
                                        r"\(Debian/Ubuntu: apt-get install gcc\)"):
        export.compiler()


@pytest.mark.slow
def test_the_export_command_writes_and_checks_the_files(tmp_path):
    out = tmp_path / "pid2dof"
    p = subprocess.run([sys.executable, str(SCRIPT), "--gains", "pid2dof-ff-tuned",
                        "--float64", "--duration", "3", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    names = {f.name for f in out.iterdir()}
    assert {"pid2dof.h", "pid2dof.c", "pid2dof_test.c", "pid2dof_batch.c",
            "pid2dof_vectors.txt", "report.md", "report.json", "manifest.json"} <= names
    import json

    row = json.loads((out / "report.json").read_text())[0]
    assert row["precision"] == "float64" and row["max error vs Python (V)"] <= 1e-9
    assert row["samples"] == 3000 and row["state (B)"] > 0 and row["text (B)"] > 0
    # the harness as the user builds it from the files written
    cc = ["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-O2"]
    subprocess.run([*cc, "-o", "t", "pid2dof_test.c", "pid2dof.c", "-lm"], cwd=out, check=True)
    p = subprocess.run(["./t", "pid2dof_vectors.txt", "1e-9"], cwd=out, capture_output=True,
                       text=True)
    assert p.returncode == 0 and "3000 samples" in p.stdout


@pytest.mark.parametrize(("name", "extra"), [
    ("ctff-adaptive-tuned", {}), ("ctff-adaptive-robust", {}), ("ctff-tuned", {}),
    ("ann-adaptive", {}), ("ann-adaptive", {"adapt": False}),
    ("ctff-adaptive", {"payload_kg": 1.0, "gamma_f": 5.0, "friction_speed_rad_s": 1e-3}),
    ("ctff-adaptive-structural", {}), ("ctff-adaptive-ringsafe", {}),  # the ring schedule
    ("ctff-adaptive", {"ring0_rad": 2e-4, "ring_rate_per_s": 300.0, "ring_release_s": 2.0,
                       "ring_floor": 0.1, "ring_noise_factor": 3.0})])  # its ratchet law
def test_the_new_laws_in_the_loop_follow_python_exactly_in_float64(name, extra):
    """c:NAME (float64) in the closed loop, noise included, gives the Python controller's
    trajectory: the same law, not a look-alike (ann-adaptive with adapt=False: ann's law)."""
    from armsim.params import ArmParams, SensorParams, SimConfig
    from armsim.plant import Plant
    from armsim.references import RandomStepsReference

    sim = SimConfig(duration_s=3.0, seed=5)
    ref = RandomStepsReference(seed=5, min_hold_s=0.5, max_hold_s=1.0)
    plant = Plant(ArmParams(payload_kg=1.2), sensor=SensorParams(noise_std_rad=1e-3),
                  config=sim)
    choice = registry.choice(name)
    options = {**choice.options, **extra}
    py = plant.run(registry.make_controller(choice.controller, 1e-3, 24.0, options=options),
                   ref)
    c = registry.make_controller(f"c:{choice.controller}", 1e-3, 24.0,
                                 options={**options, "precision": "float64"})
    cc = plant.run(c, ref)
    assert np.ptp(py.angle_rad) > 0.3
    assert np.max(np.abs(cc.voltage_v - py.voltage_v)) < 1e-9
    assert np.max(np.abs(cc.angle_rad - py.angle_rad)) < 1e-12


def test_c_ctff_adaptive_tuned_and_c_ann_adaptive_score_within_1_percent(tmp_path):
    """The issue's bar on a small board: c:ctff-adaptive-tuned and c:ann-adaptive (float32,
    the default) within 1 % of their Python rows (mean ReferenceModelMSE) on a few seen
    variants, short runs. The full board's numbers are in docs/deploy.md."""
    import csv

    from armsim.experiments import cli

    names = ["ctff-adaptive-tuned", "ann-adaptive"]
    out = tmp_path / "board"
    assert cli.run(["--controllers", *[m for n in names for m in (n, f"c:{n}")], "--seeds",
                    "900", "--payloads", "0.5", "1.5", "--duration", "4", "--variants",
                    "nominal", "noise-1e-3", "friction-x2+resistance+30%", "--no-hold",
                    "--no-figures", "--out", str(out)], "scoreboard.py") == 0
    rows = [r for r in csv.DictReader((out / "scoreboard.csv").open())
            if r["metric"] == "ReferenceModelMSE"]
    mse = {(r["controller"], r["variant"]): float(r["mean"]) for r in rows}
    variants = {"nominal", "noise-1e-3", "friction-x2+resistance+30%"}
    assert variants <= {v for _, v in mse}
    for name in names:
        for v in variants:
            python, c = mse[(name, v)], mse[(f"c:{name}", v)]
            assert python > 0 and abs(c - python) <= 0.01 * python, (name, v, python, c)


@pytest.mark.parametrize("form", sorted(registry.LAW_OF))
def test_a_registered_form_exports_as_its_law_on_its_own_checkpoint(form):
    """``ann-structural`` and ``ann-adaptive-structural`` export by their names: the C of
    their law built on their own checkpoint, the same text as naming the law and the
    checkpoint, and not the text of the law's default checkpoint."""
    from controllers.codegen import generate

    law, artifact = registry.LAW_OF[form], registry.default_artifact(form)
    by_name = generate(export.source(form).build())
    by_law = generate(export.source(law, checkpoint=artifact).build())
    default = generate(export.source(law).build())
    assert by_name.files == by_law.files
    assert by_name.files != default.files
    assert form in registry.exportable() and f"c:{form}" in registry.spec(f"c:{form}").name
