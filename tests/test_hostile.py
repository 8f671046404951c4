"""Hostile inputs, round 3 (issue 38): generated C that no gains file can inject code into,
data files that name code refused before any import, temporary folders removed only when this
project made them, results-folder readers that survive damaged and hostile files, and bounds
on work. Every command runs in this process (``cli.run``); each refusal is one line, exit 2,
no traceback, nothing written."""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from armsim.errors import UserError
from armsim.experiments import cli
from armsim.results import MARKER, ResultsFolder
from controllers import codegen, registry

INJECTION = ('x */ __attribute__((constructor)) static void pwn(void) { extern int '
             'system(const char *); system("touch PWNED"); } /* ??/\n*/ \\')


def refused(prog: str, argv: list, capsys, needle: str) -> str:
    """Run ``prog`` with ``argv``: exit 2 and one line on stderr holding ``needle``."""
    capsys.readouterr()
    code = cli.run([str(a) for a in argv], prog)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"{prog}: error: ") and needle in lines[0], lines[0]
    return lines[0]


def gains_file(path: Path, name: str = "g", controller: str = "pid", **options) -> Path:
    path.write_text(json.dumps({"format": "armsim-gains/1", "name": name,
                                "controller": controller,
                                "options": options or {"kp": 30.0, "ki": 4.0, "kd": 20.0}}))
    return path


def code_of(text: str) -> str:
    """C text without its comments."""
    return re.sub(r"/\*.*?\*/", " ", text, flags=re.S)


# -- 1. generated C ----------------------------------------------------------------------------
def test_a_gains_name_that_closes_the_comment_runs_nothing(tmp_path, monkeypatch, capsys):
    """The name ends the header comment and adds a constructor calling system(): the export
    compiles and runs its harness, nothing runs, the C holds no code of the name's. The gains
    are a denormal (exported as float32, where it is zero) and a value below float32's range."""
    monkeypatch.chdir(tmp_path)
    g = gains_file(tmp_path / "evil.json", name=INJECTION, kp=30.0, ki=5e-324, kd=1e-50)
    out = tmp_path / "out"
    code = cli.run(["--gains", str(g), "--duration", "1", "--out", str(out)],
                   "export_controller.py")
    assert code == 0, capsys.readouterr().err
    assert not list(tmp_path.rglob("PWNED"))
    header, source = (out / "pid.h").read_text(), (out / "pid.c").read_text()
    for text in (header, source):
        assert "system" not in code_of(text) and "constructor" not in code_of(text)
        for body in re.findall(r"/\*(.*?)\*/", text, flags=re.S):
            assert "/*" not in body and "??" not in body and "\\" not in body
    assert "static const pid_real KI = 0.0f;" in source  # 5e-324 as the float it becomes


def _compiles(folder: Path, name: str, text: str) -> None:
    cc = shutil.which("cc")
    assert cc, "the C compiler cc is a dependency of these tests"
    (folder / name).write_text(text)
    p = subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-c", "-o",
                        "x.o", name], cwd=folder, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr


def test_any_finite_number_is_emitted_so_that_it_compiles_under_werror(tmp_path):
    """Denormals, values below float32's range, huge ones and negative zero: every literal
    compiles with -Werror and reads back as the double (float64) or its float (float32); in
    float32 a value beyond its range is refused in one line."""
    values = [5e-324, -5e-324, 1e-320, 2.2250738585072014e-308, 1e-50, 1e-40, -0.0, 0.0,
              1.7976931348623157e308, -1e300, 3.4028234663852886e38, 0.1, 1e-45]
    for precision, ctype in (("float64", "double"), ("float32", "float")):
        w = codegen._Writer("pid", precision)
        lits = []
        for v in values:
            if precision == "float32" and abs(v) > 3.5e38:
                with pytest.raises(UserError, match="beyond .* export with --float64"):
                    w.lit(v, "KP")
                continue
            lits.append(w.lit(v))
            want = v if precision == "float64" else float(np.float32(v))
            got = float(lits[-1].rstrip("f"))
            assert got == want or (precision == "float32" and float(np.float32(got)) == want)
            assert math.copysign(1, got) == math.copysign(1, v)
        body = "\n".join(f"static const {ctype} c{k} = {x};" for k, x in enumerate(lits))
        use = " + ".join(f"c{k}" for k in range(len(lits)))
        _compiles(tmp_path, f"{precision}.c", f"{body}\n{ctype} use(void) {{ return {use}; }}\n")


def test_denormal_gains_export_and_compile(tmp_path):
    """As generated C, and as ``c:pid`` in the loop (compiled with -Werror in this process)."""
    gains = {"kp": 5e-324, "ki": 1e-320, "kd": 1e-50}
    pid = registry.make_controller("pid", 1e-3, 24.0, options=gains)
    for precision in ("float64", "float32"):
        for name, text in codegen.generate(pid, precision).files.items():
            (tmp_path / name).write_text(text)
        _compiles(tmp_path, "pid.c", (tmp_path / "pid.c").read_text())
        c = registry.make_controller("c:pid", 1e-3, 24.0, options={**gains,
                                                                   "precision": precision})
        pid.reset()
        assert c.compute(0.0, 0.5, 0.0) == pytest.approx(pid.compute(0.0, 0.5, 0.0), abs=1e-9)


def test_a_law_its_float32_form_cannot_hold_is_one_line(tmp_path, capsys):
    g = gains_file(tmp_path / "slow.json", controller="pid2dof", model_wn_rad_s=1e-6,
                   model_zeta=10.0)
    refused("export_controller.py", ["--gains", g, "--duration", "1", "--out", tmp_path / "o"],
            capsys, "pid2dof cannot be exported in float32")
    assert not (tmp_path / "o").exists()


def test_identifiers_and_comments_are_checked():
    for bad in ("int", "a b", "1x", "x;system", ""):
        with pytest.raises(ValueError):
            codegen.identifier(bad)
    assert codegen.identifier("ann_mrc") == "ann_mrc"
    for text in (INJECTION, "*//**/", "a*/b", "/*", "é\x00\n\r", "*??/\n/"):
        safe = codegen.comment(text)
        assert "*/" not in safe and "/*" not in safe and "\n" not in safe
        assert safe.isascii() and safe.isprintable() and "?" not in safe
    assert codegen.comment("V/(rad*s)") == "V/(rad*s)"


# -- 2. data files that name code --------------------------------------------------------------
@pytest.fixture
def plugin(tmp_path, monkeypatch):
    """A module and a file that say so when imported."""
    ran = tmp_path / "RAN"
    body = f"open({str(ran)!r}, 'w').write('x')\nclass C:\n    pass\n"
    (tmp_path / "hostile_plugin_mod.py").write_text(body)
    (tmp_path / "evil.py").write_text(body)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    yield ran
    sys.modules.pop("hostile_plugin_mod", None)


@pytest.mark.parametrize("target", ["evil.py:C", "hostile_plugin_mod:C", "c:evil.py:C"])
def test_a_data_file_that_names_code_is_refused_before_any_import(target, plugin, tmp_path,
                                                                  capsys):
    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps({"controller": target}))
    g = gains_file(tmp_path / "g.json", controller=target)
    out = tmp_path / "out"
    for prog, argv in (("run_arm.py", ["--config", cfg, "--duration", "1", "--no-video"]),
                       ("run_arm.py", ["--gains", g, "--duration", "1", "--no-video"]),
                       ("run_arm.py", ["--controller", g, "--duration", "1", "--no-video"]),
                       ("scoreboard.py", ["--config", cfg, "--no-figures"]),
                       ("scoreboard.py", ["--controllers", g, "--no-figures"]),
                       ("export_controller.py", ["--gains", g])):
        line = refused(prog, [*argv, "--out", out], capsys, "names code to load")
        assert "--controller" in line  # the flag that would load it
    assert not plugin.exists() and "hostile_plugin_mod" not in sys.modules
    assert not out.exists()


def test_the_command_line_still_loads_code(plugin, tmp_path):
    """Only the command line names code: the same entry point given there is imported."""
    with pytest.raises(UserError):  # C is not a controller, but its module was imported
        registry.make_controller("hostile_plugin_mod:C", 1e-3, 24.0)
    assert plugin.exists()


# -- 3. temporary folders ----------------------------------------------------------------------
def test_only_temporary_folders_this_project_made_are_removed(tmp_path):
    """Before a run into DIR/victim: a killed run's folder (its marker inside) goes; a user's
    folder named like one (`.victim.partial-notes-1/`, or even PID-XXXXXX without the
    marker) stays; an --out of '*' matches only itself."""
    def folder(name: str, ours: bool) -> Path:
        d = tmp_path / name
        d.mkdir()
        (d / "notes.txt").write_text("mine")
        if ours:
            (d / MARKER).write_text("999999999\n")
        return d

    user = folder(".victim.partial-notes-1", False)
    lookalike = folder(".victim.partial-999999999-abcdef", False)
    killed = folder(".victim.partial-999999998-abcdef", True)
    other = folder(".other.partial-999999997-abcdef", True)
    with ResultsFolder(tmp_path / "victim", "x-") as f:
        assert (f.path / MARKER).is_file()  # written first
        (f.path / "manifest.json").write_text("{}")
    assert user.exists() and lookalike.exists() and not killed.exists() and other.exists()
    assert sorted(p.name for p in (tmp_path / "victim").iterdir()) == ["manifest.json"]
    with ResultsFolder(tmp_path / "*", "x-") as f:
        (f.path / "manifest.json").write_text("{}")
    assert user.exists() and lookalike.exists() and other.exists()


def test_a_resumable_folder_no_run_made_is_refused(tmp_path):
    (tmp_path / ".o.partial").mkdir()
    (tmp_path / ".o.partial" / "notes.txt").write_text("mine")
    with pytest.raises(UserError, match="no armsim run made it"):
        ResultsFolder(tmp_path / "o", "x-", overwrite=True, resume=True)
    assert (tmp_path / ".o.partial" / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize("dangling", [False, True])
def test_out_as_a_symlink_is_refused_before_the_work(dangling, tmp_path, capsys):
    target = tmp_path / "target"
    if not dangling:
        target.mkdir()
    link = tmp_path / "link"
    link.symlink_to(target)
    refused("run_arm.py", ["--duration", "1", "--no-video", "--out", link], capsys,
            "is a symbolic link")
    assert link.is_symlink() and (dangling or not list(target.iterdir()))


# -- 4. readers of results folders -------------------------------------------------------------
COLUMNS = "time_s,reference_rad,angle_rad,velocity_rad_s,voltage_v,current_a,torque_nm," \
          "payload_kg"


def run_folder(path: Path, dt: float, duration: float = 2.0, trajectory: str | None = None,
               manifest: str | None = None) -> Path:
    """A run folder as run_arm.py writes it: a step at 0.5 s, the angle a smooth curve."""
    path.mkdir()
    if trajectory is None:
        t = np.arange(round(duration / dt)) * dt
        r = np.where(t >= 0.5, 0.5, 0.0)
        y = 0.4 * (1 - np.cos(t))
        rows = np.column_stack([t, r, y, np.sin(t), 0 * t, 0 * t, 0 * t, 0 * t])
        buf = io.StringIO()
        np.savetxt(buf, rows, delimiter=",", fmt="%.9g")
        trajectory = COLUMNS + "\n" + buf.getvalue()
    (path / "trajectory.csv").write_text(trajectory) if isinstance(trajectory, str) else \
        (path / "trajectory.csv").write_bytes(trajectory)
    (path / "manifest.json").write_text(manifest if manifest is not None else json.dumps(
        {"git_commit": "x", "label": path.name,
         "reference_model": {"natural_frequency_rad_s": 3.0, "damping_ratio": 1.0}}))
    return path


def test_compare_runs_aligns_runs_by_time(tmp_path, capsys):
    """A 1 ms and a 2 ms run of the same signals score the same: compared at the instants they
    share over the whole span, never row by row (which scored the 1 ms run over half of it)."""
    a, b = run_folder(tmp_path / "a", 1e-3), run_folder(tmp_path / "b", 2e-3)
    capsys.readouterr()
    assert cli.run([str(a), str(b), "--out", str(tmp_path / "c")], "compare_runs.py") == 0
    out = capsys.readouterr().out
    rows = [line.split("|") for line in out.splitlines() if line.startswith("| a") or
            line.startswith("| b")]
    (_, _, ma, sa, _), (_, _, mb, sb, _) = rows
    assert float(ma) == pytest.approx(float(mb), rel=1e-6)
    t = np.arange(1000) * 2e-3
    want = np.mean((0.4 * (1 - np.cos(t)) - np.where(t >= 0.5, 0.5, 0.0)) ** 2)
    assert float(sa) == pytest.approx(want, rel=1e-3) and float(sb) == pytest.approx(want,
                                                                                     rel=1e-3)
    assert "At the 1000 sample times the runs share, 0 to 1.998 s" in \
        (tmp_path / "c" / "compare.md").read_text()


GOOD = COLUMNS + "\n0,0,0,0,0,0,0,0\n0.001,0,0.1,0,0,0,0,0\n"
BAD_RUNS = {
    "header only": ({"trajectory": COLUMNS + "\n"}, "without rows"),
    "empty": ({"trajectory": ""}, "no column time_s"),
    "truncated": ({"trajectory": GOOD + "0.002,0,0."}, "not a trajectory CSV"),
    "not UTF-8": ({"trajectory": (COLUMNS + "\n0,0,\xff\xfe,0\n").encode("latin-1")},
                  "not a trajectory CSV"),
    "header not UTF-8": ({"trajectory": b"\xff\xfe\xfd" * 10}, "not UTF-8"),
    "one row": ({"trajectory": COLUMNS + "\n0,0,0,0,0,0,0,0\n"}, "needs two or more"),
    "NaN angles": ({"trajectory": GOOD + "0.002,0,nan,0,0,0,0,0\n"}, "angle_rad"),
    "time back": ({"trajectory": GOOD + "0.0005,0,0,0,0,0,0,0\n"}, "does not increase"),
    "manifest nested": ({"manifest": "[" * 100_000 + "]" * 100_000}, "nested too deeply"),
    "manifest empty": ({"manifest": ""}, "not valid JSON"),
    "manifest a list": ({"manifest": "[1]"}, "not a run's manifest"),
    "manifest not UTF-8": ({"manifest": "{\"a\": \"\udcff\"}"}, "manifest.json"),
}


@pytest.mark.parametrize("case", list(BAD_RUNS))
def test_compare_runs_refuses_a_damaged_run_in_one_line(case, tmp_path, capsys):
    files, needle = BAD_RUNS[case]
    if case == "manifest not UTF-8":
        bad = run_folder(tmp_path / "bad", 1e-3, 1.0)
        (bad / "manifest.json").write_bytes(b"{\"label\": \"\xff\xfe\"}")
    else:
        bad = run_folder(tmp_path / "bad", 1e-3, 1.0, **files)
    good = run_folder(tmp_path / "good", 1e-3, 1.0)
    refused("compare_runs.py", [good, bad, "--out", tmp_path / "c"], capsys, needle)
    assert not (tmp_path / "c").exists()


def test_a_damaged_scoreboard_folder_is_one_line(tmp_path):
    from armsim.experiments.claims import SavedBoard

    for board, cases in (("[" * 100_000, "[]"), ("[]", "[]"), (b"\xff", "[]"),
                         ('{"summary": {}, "suite": {}}', "{}")):
        (tmp_path / "scoreboard.json").write_bytes(board if isinstance(board, bytes)
                                                   else board.encode())
        (tmp_path / "cases.json").write_text(cases)
        with pytest.raises(UserError) as e:
            SavedBoard(tmp_path)
        assert "\n" not in str(e.value)


@pytest.mark.parametrize("board, needle", [
    ("[" * 100_000, "nested too deeply"), ("", "not valid JSON"),
    ('{"summary": {"pid": 1}, "suite": 2}', "not as its writer leaves it")])
def test_the_docs_generator_on_a_damaged_scoreboard_is_one_line(board, needle, tmp_path,
                                                                monkeypatch, capsys):
    from armsim.experiments import report

    (tmp_path / "scoreboard").mkdir()
    (tmp_path / "scoreboard" / "scoreboard.json").write_text(board)
    (tmp_path / "scoreboard" / "cases.json").write_text("[]")
    monkeypatch.setattr(report, "RESULTS", tmp_path)
    refused("update_docs.py", ["--check"], capsys, needle)


def test_an_armsim_folder_with_a_hostile_manifest_is_not_one(tmp_path, capsys):
    """--overwrite onto a folder whose manifest.json is nested 100,000 deep: not an armsim
    results folder, refused in one line."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "manifest.json").write_text("[" * 100_000 + "]" * 100_000)
    refused("run_arm.py", ["--duration", "1", "--no-video", "--out", out, "--overwrite"],
            capsys, "no armsim run wrote")


# -- 5. bounds on work and the rest ------------------------------------------------------------
def test_tune_refuses_a_duration_whose_references_never_step(tmp_path, capsys):
    refused("tune_pid.py", ["--duration", "1", "--quiet", "--out", tmp_path / "g.json"], capsys,
            "--duration 3.14 s or more")
    assert not (tmp_path / "g.json").exists()


@pytest.mark.parametrize("argv, needle", [
    (["--amplitude", "1000"], "beyond the supply, 24 V"),
    (["--band", "0.02", "500", "--sample-time", "1e-5", "--duration", "20"],
     "beyond the bound on work"),
])
def test_excite_refuses_beyond_the_supply_and_the_work_bound(argv, needle, tmp_path, capsys):
    refused("excite.py", [*argv, "--simulate", "--out", tmp_path / "plan.csv"], capsys, needle)
    assert list(tmp_path.iterdir()) == []


def test_sigterm_during_excite_simulate_leaves_no_plan_alone(tmp_path, monkeypatch, capsys):
    """SIGTERM while the plan's simulated pair is computed: exit 143, no plan.csv and no pair
    (the three files appear together or not at all), no temporary folder."""
    import armsim.training.excite as excite

    real = excite.simulate_record

    def stopped(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)
        return real(*args, **kwargs)

    monkeypatch.setattr(excite, "simulate_record", stopped)
    code = cli.run(["--duration", "2", "--simulate", "--out", str(tmp_path / "plan.csv")],
                   "excite.py")
    err = capsys.readouterr().err
    assert code == 143 and "terminated (SIGTERM)" in err and "Traceback" not in err, err
    assert list(tmp_path.iterdir()) == []
    monkeypatch.setattr(excite, "simulate_record", real)
    assert cli.run(["--duration", "2", "--simulate", "--out", str(tmp_path / "plan.csv")],
                   "excite.py") == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "plan-manifest.json", "plan-simulated.csv", "plan-simulated.json", "plan.csv"]


def _npz_checkpoint(tmp_path: Path, members: dict[str, bytes]) -> Path:
    """The shipped ann-adaptive checkpoint with its weights replaced by ``members`` (deflated),
    its hash updated to match."""
    from controllers.ann_adaptive import DEFAULT_CHECKPOINT

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    blob = buf.getvalue()
    (tmp_path / "ck.npz").write_bytes(blob)
    meta = json.loads(Path(DEFAULT_CHECKPOINT).with_suffix(".json").read_text())
    meta.update(weights_file="ck.npz", weights_sha256=hashlib.sha256(blob).hexdigest())
    (tmp_path / "ck.json").write_text(json.dumps(meta))
    return tmp_path / "ck.json"


def _npy_header(shape) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False,
                                               "shape": tuple(shape)})
    return buf.getvalue()


@pytest.mark.parametrize("case", ["expands", "declares"])
def test_an_npz_that_would_expand_to_gigabytes_is_refused_before_loading(case, tmp_path,
                                                                         monkeypatch):
    """A weights file whose arrays expand past the limit (its zip directory's sizes), or whose
    .npy header declares a shape of 3.2 GB over a few bytes: refused, np.load never called."""
    if case == "expands":
        n = 120_000_000 // 8
        members = {"theta0.npy": _npy_header((n,)) + bytes(8 * n)}
        needle = "would expand to 120 MB"
    else:
        members = {"theta0.npy": _npy_header((20_000, 20_000)) + bytes(80)}
        needle = "declares shape (20000, 20000)"
    ck = _npz_checkpoint(tmp_path, members)
    assert ck.with_suffix(".npz").stat().st_size < 3_000_000

    def boom(*args, **kwargs):
        raise AssertionError("np.load called")

    monkeypatch.setattr(np, "load", boom)
    with pytest.raises(UserError, match=re.escape(needle)):
        registry.make_controller("ann-adaptive", 1e-3, 24.0, options={"checkpoint": str(ck)})


def test_a_dataset_npz_that_declares_gigabytes_is_refused_before_loading(tmp_path):
    from armsim.training.ann_mrc.data import DatasetError, load_dataset

    path = tmp_path / "data.npz"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("angle_rad.npy", _npy_header((100_000, 100_000)) + bytes(80))
    with pytest.raises(DatasetError, match=re.escape("declares shape (100000, 100000)")):
        load_dataset(path)


def test_a_name_of_255_bytes_still_gets_its_temporary_folder(tmp_path):
    out = tmp_path / ("n" * 255)
    with ResultsFolder(out, "x-") as f:
        (f.path / "manifest.json").write_text("{}")
    assert (out / "manifest.json").is_file()


def test_generated_c_that_does_not_compile_is_one_line_exit_1(tmp_path, monkeypatch, capsys):
    """A generator bug (C the compiler refuses) is a runtime failure: one line, exit 1, no
    traceback, no results folder."""
    from controllers import cloop

    monkeypatch.setattr(cloop, "compiler", lambda: "false")  # every compile fails
    code = cli.run(["--controller", "pid", "--out", str(tmp_path / "c")], "export_controller.py")
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "c").exists()


def test_extreme_ctff_adaptive_and_ann_adaptive_options_export_and_compile(tmp_path):
    """Denormal and bound-edge rates of the adaptive laws: generated C that compiles with
    -Werror in both precisions; a width whose inverse float32 cannot hold is one line."""
    options = {"kp": 5e-324, "ki": 1e-320, "gamma_i": 1e6, "gamma_e": 1e-310,
               "gamma_f": 0.0, "sigma0_rad": 1e-9, "ki_exponent": 10.0, "payload_kg": 0.0,
               "gear_power_w": 1e-30}
    ctff = registry.make_controller("ctff-adaptive", 1e-3, 24.0, options=options)
    ann = registry.make_controller("ann-adaptive", 1e-3, 24.0)
    for ctrl in (ctff, ann):
        for precision in ("float64", "float32"):
            code = codegen.generate(ctrl, precision)
            for name, text in code.files.items():
                (tmp_path / name).write_text(text)
            _compiles(tmp_path, f"{code.name}.c", code.source)
    slim = registry.make_controller("ctff", 1e-3, 24.0, options={"friction_speed_rad_s": 1e-300})
    inverse = repr(1.0 / 1e-300)
    with pytest.raises(UserError, match=rf"cannot export INV_FRICTION_SPEED = "
                                        rf"{re.escape(inverse)} as float32 .*export with "
                                        rf"--float64"):
        codegen.generate(slim, "float32")
    assert f"INV_FRICTION_SPEED = {inverse};" in codegen.generate(slim, "float64").source
