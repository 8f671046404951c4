"""Identification (issue 25): the record format and its errors, the replay (the plant itself,
exactly), the fit on records made by the plant with parameters it was not told, what it says
when the record cannot separate them, the excitation's limits, the commands and their files.

Random plants are ``armsim.training.excite.random_plant(seed)`` (issue 25's ranges: R
x0.8-1.5, Kt x0.9-1.1, friction x0.5-3, efficiency 0.55-0.9, payload 0-2 kg), seeds taken in
order from 0; records have encoder quantisation (88064 counts per turn), 1e-3 rad encoder
noise and 0.01 A current noise. The fast tests fit one plant (seed 0) on an 8 s record with
current, and the inertia parameters on a 3 s record; the fits without current and the six
plants (8 s records) are marked slow.

Issues 38 and 39: every family of record a fit would fit silently wrong is refused in one
line, exit 2, no warning printed (in process, before any fit); the verdict: a fit at the
noise floor says so, one the plant cannot follow exits 1 marked failed without standard
errors, a parameter at its bound is named; records into the current limit and over the top
(slow) are fitted right or said to have failed, never a wrong value with a confident error.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from armsim.config import ExperimentConfig
from armsim.errors import UserError
from armsim.experiments import cli
from armsim.params import ArmParams, MotorParams, SensorParams, SimConfig
from armsim.plant import Plant
from armsim.training.excite import Excitation, ExcitationLoop, plan, random_plant, simulate_record
from armsim.training.identify import (
    COMBINATIONS,
    DEFAULT_FREE,
    MIN_SAMPLES,
    Record,
    RecordError,
    Replay,
    fit,
    read_record,
    report,
    simulate,
    value_of,
)
from controllers.voltage import OpenLoopVoltage

SENSOR = SensorParams(noise_std_rad=1e-3)  # with the default quantisation
CURRENT_NOISE_A = 0.01
FRICTION = ("coulomb_friction_nm", "viscous_damping_nm_s_per_rad")


def rel_err(name: str, fitted: float, true: float) -> float:
    """Relative error; a payload against max(true, 0.05 kg) (as the fit's report)."""
    return abs(fitted - true) / (max(true, 0.05) if name == "payload_kg" else abs(true))


def make_record(seed: int, duration_s: float, current: bool = True):
    arm, motor = random_plant(seed)
    rec, summary = simulate_record(Excitation(duration_s=duration_s, seed=seed), arm, motor,
                                   SENSOR, current=current, current_noise_a=CURRENT_NOISE_A)
    return arm, motor, rec, summary


def check_recovered(res, arm, motor, record):
    """Issue 25's bars: every free parameter within 3 % (friction 10 %), the twin's
    open-loop angle within 1 % RMS of the record, and the fit at the noise floor."""
    assert not res.failed and res.verdict.startswith("at the noise floor"), res.verdict
    for k in res.free:
        true = value_of(arm, motor, k)
        bar = 0.10 if k in FRICTION else 0.03
        assert rel_err(k, res.fitted[k], true) < bar, (k, res.fitted[k], true)
    rms = np.sqrt(np.mean((res.twin["angle_rad"] - record.angle_rad) ** 2))
    assert rms / np.sqrt(np.mean(record.angle_rad**2)) < 0.01
    assert res.rms_pct["angle"] < 1.0


# -- the record format ------------------------------------------------------------------------
def _good_rows(n: int = 1500, dt: float = 1e-3) -> list[list[float]]:
    t = np.arange(n) * dt
    return [[ti, np.sin(5 * ti), 0.1 * np.sin(3 * ti), 0.5 * np.cos(5 * ti)] for ti in t]


def _write(path: Path, header: str, rows) -> Path:
    path.write_text(header + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")
    return path


def test_a_good_record_is_read_with_and_without_current(tmp_path):
    rows = _good_rows()
    rec = read_record(_write(tmp_path / "a.csv", "time_s,voltage_v,angle_rad,current_a", rows))
    assert rec.has_current and rec.n_samples == len(rows)
    assert rec.current_a[10] == pytest.approx(rows[10][3])
    # any column order, extra columns ignored, times shifted to start at 0, no current
    shifted = [[r[0] + 5.0, r[2], r[1], 1.0] for r in rows]
    rec = read_record(_write(tmp_path / "b.csv", "time_s,angle_rad,voltage_v,extra", shifted))
    assert not rec.has_current and rec.time_s[0] == 0.0
    assert rec.voltage_v[7] == pytest.approx(rows[7][1])


def _bad_files(d: Path) -> dict[str, tuple[Path, str]]:
    """name -> (file, a phrase its one-line error must hold)."""
    rows = _good_rows()
    head = "time_s,voltage_v,angle_rad"
    three = [r[:3] for r in rows]
    bad = {}

    def case(name, header, data, phrase):
        bad[name] = (_write(d / f"{name}.csv", header, data), phrase)

    case("missing_column", "time_s,volts,angle_rad", three,
         "missing column voltage_v; a record needs time_s, voltage_v, angle_rad (current_a "
         "optional); found: time_s,volts,angle_rad")
    case("decreasing_time", head, three[:50] + [[0.01, 0, 0]] + three[51:], "decreasing time")
    case("repeated_time", head, three[:50] + [three[49]] + three[51:], "repeated time")
    case("nan", head, three[:9] + [[three[9][0], "nan", 0]] + three[10:],
         "line 11: NaN or infinite value")
    case("inf", head, three[:9] + [[three[9][0], 0, "inf"]] + three[10:], "NaN or infinite")
    case("not_number", head, three[:9] + [[three[9][0], "abc", 0]] + three[10:],
         "line 11: not a number")
    case("few_samples", head, three[:MIN_SAMPLES - 1],
         f"{MIN_SAMPLES - 1} samples; a record needs at least {MIN_SAMPLES}")
    case("too_short", head, three[:500], "too short to identify anything")
    case("no_excitation", head, [[r[0], 2.0, r[2]] for r in three], "voltage never changes")
    case("short_row", head, three[:20] + [[three[20][0], 1.0]] + three[21:],
         "line 22: 2 fields, the header has 3")
    case("empty", "", [], "empty file")
    (d / "binary.csv").write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe\x00garbage")
    bad["binary"] = (d / "binary.csv", "not a text (UTF-8) CSV file")
    (d / "folder.csv").mkdir()
    bad["folder"] = (d / "folder.csv", "a folder, not a record file")
    bad["missing_file"] = (d / "nowhere.csv", "record file not found")
    return bad


def test_every_malformed_record_gives_one_line_naming_the_file(tmp_path):
    for name, (path, phrase) in _bad_files(tmp_path).items():
        with pytest.raises(RecordError) as exc:
            read_record(path)
        msg = str(exc.value)
        assert isinstance(exc.value, UserError), name
        assert "\n" not in msg and phrase in msg and str(path) in msg, (name, msg)


def test_the_command_exits_2_with_one_line_and_writes_nothing(tmp_path, armsim_run):
    bad, _ = _bad_files(tmp_path)["missing_column"]
    out = tmp_path / "fit"
    code, _, err = armsim_run("identify.py", bad, "--out", out)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "missing column voltage_v" in lines[0], err
    assert "Traceback" not in err and not out.exists()


def test_bad_flags_exit_2_before_any_work(tmp_path, capsys):
    rec = _write(tmp_path / "r.csv", "time_s,voltage_v,angle_rad", [r[:3] for r in
                                                                    _good_rows()])
    for argv, phrase in (([str(rec), "--free", "inductance", "--out", str(tmp_path / "o")],
                          "cannot fit 'inductance'"),
                         ([str(rec), "--free", "payload_kg", "payload_kg"], "named twice"),
                         ([str(rec), "--angle-noise", "0"], "outside")):
        assert cli.run(argv, "identify.py") == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and phrase in err[0], err
    assert not (tmp_path / "o").exists()


# -- the replay -------------------------------------------------------------------------------
def test_the_replay_is_the_plant_itself():
    """A record the plant wrote (exact encoder, no noise) replayed with the plant's own
    parameters gives back its angle and current; at a coarser record rate the held voltage
    is the same, so the replay equals the plant run with that voltage."""
    arm, motor = random_plant(1)
    exc = Excitation(duration_s=2.0, seed=1)
    rec, _ = simulate_record(exc, arm, motor, SensorParams(counts_per_rev=0))
    angle, current = simulate(Replay(rec, 1e-3), [arm], [motor])
    assert np.max(np.abs(angle[:, 0] - rec.angle_rad)) < 1e-9
    assert np.max(np.abs(current[:, 0] - rec.current_a)) < 1e-9
    # a 5 ms record (voltage held 5 physics steps) against the plant's own 1 ms run
    coarse = Record(rec.time_s[::5], rec.voltage_v[::5], rec.angle_rad[::5])
    replay = Replay(coarse, 1e-3)
    held = np.repeat(coarse.voltage_v, 5)[:replay.rows]
    assert np.allclose(replay.volts[:len(held)], held, rtol=0, atol=1e-12)
    profile = np.column_stack([coarse.time_s - 0.5e-3, coarse.voltage_v])
    plant = Plant(arm, motor, SensorParams(counts_per_rev=0),
                  SimConfig(duration_s=replay.rows * 1e-3))
    traj = plant.run(OpenLoopVoltage(1e-3, 24.0, profile=profile), np.zeros(replay.rows))
    a2, _ = simulate(replay, [arm], [motor])
    assert np.allclose(a2[:, 0], traj.angle_rad[::5][:coarse.n_samples], rtol=0, atol=1e-12)


def test_arms_of_one_batched_replay_match_single_runs():
    arm, motor = random_plant(2)
    rec, _ = simulate_record(Excitation(duration_s=1.5, seed=2), arm, motor)
    other = (ArmParams(payload_kg=1.0), MotorParams(resistance_ohm=0.4))
    replay = Replay(rec, 1e-3)
    both = simulate(replay, [arm, other[0]], [motor, other[1]])
    for k, (a, m) in enumerate(((arm, motor), other)):
        one = simulate(replay, [a], [m])
        assert np.max(np.abs(both[0][:, k] - one[0][:, 0])) < 1e-9


# -- the fit ----------------------------------------------------------------------------------
# the tests of the command's fit run on one worker, which makes the fit once
COMMAND_FIT = pytest.mark.xdist_group("identify-command-fit")


@pytest.fixture(scope="module")
def command_fit(tmp_path_factory):
    """identify.py (in-process) on an 8 s record with current of random plant 0."""
    d = tmp_path_factory.mktemp("fit")
    arm, motor, rec, _ = make_record(0, 8.0)
    path = d / "record.csv"
    rec.to_csv(path)
    assert cli.run([str(path), "--out", str(d / "out"), "--quiet"], "identify.py") == 0
    return arm, motor, read_record(path), d / "out"


@COMMAND_FIT
def test_a_fit_with_current_recovers_every_parameter(command_fit):
    arm, motor, rec, out = command_fit
    start = ExperimentConfig()
    fitted = ExperimentConfig.from_file(out / "fitted.json")  # an experiment config
    man = json.loads((out / "manifest.json").read_text())
    assert man["fit"]["free"] == list(DEFAULT_FREE) and man["record"]["current"]
    assert man["fit"]["converged"] and not man["fit"]["failed"]
    for k in DEFAULT_FREE:
        true, got = value_of(arm, motor, k), value_of(fitted.arm, fitted.motor, k)
        off = value_of(start.arm, start.motor, k)
        bar = 0.10 if k in FRICTION else 0.03
        assert rel_err(k, got, true) < bar, (k, got, true)
        assert man["fit"]["fitted"][k] == got
        # the start (the datasheet) was far off: the value came from the record
        if k in ("resistance_ohm", "gear_efficiency", "coulomb_friction_nm", "payload_kg"):
            assert rel_err(k, off, true) > 0.10, k
    assert fitted.motor.back_emf_constant_v_s_per_rad == fitted.motor.torque_constant_nm_per_a
    assert man["fit"]["not_separable"] == {}
    assert man["fit"]["rms_residual_pct"]["angle"] < 1.0
    assert man["fit"]["rms_residual_pct"]["current"] < 1.0
    # the files of the folder
    md = (out / "fit.md").read_text()
    assert "| resistance_ohm | R |" in md and "| tau_m |" in md
    assert (out / "fit.png").stat().st_size > 10_000
    assert man["config"] == start.to_dict() and "git_commit" in man


def check_reported(res):
    """Every parameter reported not separable has its reason: a correlation beyond 0.95,
    a relative error beyond 10 % or a bound; every other one has neither."""
    for j, k in enumerate(res.free):
        worst = np.max(np.abs(np.delete(res.corr[j], j)))
        flagged = worst > 0.95 or res.rel_error(k) > 0.10 or k in res.at_bound
        assert (k in res.not_separable) == flagged, (k, res.not_separable)


def test_link_mass_payload_and_rotor_inertia_are_reported_inseparable():
    """Three inertia parameters, two numbers the record sets (the inertia M and the gravity
    moment G): the fit says so, and gets M and G."""
    arm, motor = ArmParams(payload_kg=1.2), MotorParams()
    rec, _ = simulate_record(Excitation(duration_s=3.0, seed=0), arm, motor, SENSOR,
                             current_noise_a=CURRENT_NOISE_A)
    res = fit(rec, free=("payload_kg", "link_mass_kg", "rotor_inertia_kg_m2"), log=None)
    assert set(res.not_separable) == set(res.free)
    assert all("rho" in why for why in res.not_separable.values())
    check_reported(res)
    combos = {c["name"]: c for c in res.combinations}
    for name in ("M", "G"):
        true = COMBINATIONS[name][2](arm, motor)
        assert abs(combos[name]["value"] - true) < 0.01 * true, name
        assert combos[name]["stderr"] < 0.01 * true
    assert "| Kt/R |" not in report(res)  # R and Kt were not fitted: not reported as found
    assert "## Correlation matrix" in report(res)


@pytest.mark.slow
@COMMAND_FIT
def test_a_fit_without_current_names_what_it_cannot_separate(command_fit):
    arm, motor, rec, _ = command_fit
    no_current = Record(rec.time_s, rec.voltage_v, rec.angle_rad, None, rec.source)
    res = fit(no_current, log=None)
    assert res.converged and res.not_separable  # what the angle alone leaves open is said
    assert not res.failed, res.verdict
    check_reported(res)
    combos = {c["name"]: c for c in res.combinations}
    for name in ("Kt/R", "tau_m", "eta N Kt/R", "G"):
        true = COMBINATIONS[name][2](arm, motor)
        assert abs(combos[name]["value"] - true) < 0.05 * abs(true), name
    assert res.rms_pct["angle"] < 1.0


# -- the excitation ---------------------------------------------------------------------------
def test_the_excitation_keeps_its_limits_on_heavy_and_light_plants():
    exc = Excitation(duration_s=6.0, seed=4)
    for payload in (0.0, 2.0):
        arm = ArmParams(payload_kg=payload, coulomb_friction_nm=0.09)
        rec, summary = simulate_record(exc, arm, MotorParams(gear_efficiency=0.55), SENSOR)
        assert np.max(np.abs(rec.voltage_v)) <= exc.amplitude_v + 1e-12
        assert max(abs(a) for a in summary["angle_range_rad"]) < exc.angle_limit_rad
        assert summary["peak_current_a"] < MotorParams().current_limit_a  # never clamps
        assert np.all(rec.voltage_v[rec.time_s < exc.rest_s - 1e-9] == 0.0)  # the rest


def test_the_law_drops_the_multisine_beyond_the_limit():
    exc = Excitation(duration_s=2.0, seed=0, kp_v_per_rad=1.0)  # no clipping here
    law = ExcitationLoop(exc)
    law.reset()
    _, target, ms = plan(exc)
    k = 1500
    for _ in range(k):
        law.measured.append(0.0)
    inside = law.compute(k * exc.dt_s, 0.0, 0.5)
    law.measured.pop()
    outside = law.compute(k * exc.dt_s, 0.0, 1.2)
    a = exc.amplitude_v
    assert inside == pytest.approx(np.clip(exc.kp_v_per_rad * (target[k] - 0.5) + ms[k], -a, a))
    assert outside == pytest.approx(np.clip(exc.kp_v_per_rad * (target[k] - 1.2), -a, a))
    assert abs(inside) < exc.amplitude_v and abs(outside) < exc.amplitude_v
    assert abs(ms[k]) > 0.1  # the multisine is on at 1.5 s: dropping it shows


def test_same_seed_same_plan_and_record():
    a = plan(Excitation(duration_s=3.0, seed=7))
    b = plan(Excitation(duration_s=3.0, seed=7))
    c = plan(Excitation(duration_s=3.0, seed=8))
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[2], c[2])
    assert random_plant(3) == random_plant(3) and random_plant(3) != random_plant(4)


def test_excite_command_writes_plan_record_and_true_plant(tmp_path):
    out = tmp_path / "plan.csv"
    argv = ["--out", str(out), "--simulate", "--no-current", "--random-plant", "--seed", "5",
            "--duration", "3"]
    assert cli.run(argv, "excite.py") == 0
    assert out.read_text().splitlines()[0] == "time_s,target_rad,excitation_v"
    rec = read_record(tmp_path / "plan-simulated.csv")
    assert not rec.has_current and rec.duration_s == pytest.approx(3.0 - 1e-3)
    true = ExperimentConfig.from_file(tmp_path / "plan-simulated.json")
    assert (true.arm, true.motor) == random_plant(5)
    assert cli.run(argv, "excite.py") == 2  # the files exist now


def test_tune_pid_tunes_on_a_config_plant(tmp_path):
    """tune_pid.py --config: the tuner's cases run on the config's plant (another plant,
    another objective at the same seeded population) and the gains file names it."""
    heavy = ExperimentConfig().with_(motor={"resistance_ohm": 0.45},
                                     arm={"coulomb_friction_nm": 0.5})
    cfg = tmp_path / "plant.json"
    cfg.write_text(json.dumps(heavy.to_dict()))
    tiny = ["--seeds", "113", "--payloads", "0.5", "--duration", "1.5", "--maxiter", "1",
            "--popsize", "2", "--quiet"]
    files = []
    for extra in ([], ["--config", str(cfg)]):
        files.append(tmp_path / f"g{len(files)}.json")
        assert cli.run([*tiny, *extra, "--out", str(files[-1])], "tune_pid.py") == 0
    nominal, on_config = (json.loads(f.read_text()) for f in files)
    assert on_config["training_cases"]["plant"]["motor"]["resistance_ohm"] == 0.45
    assert on_config["objective"]["value"] != nominal["objective"]["value"]


# -- six random plants (slow) ------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("seed", range(1, 6))
def test_six_random_plants_8_s_records(seed):
    """Every free parameter of six random plants from 8 s records, as the fast fit (a 20 s
    record, the excitation's default, costs 2.5x the time). Plant 0's two fits are the
    command's (``command_fit``: :func:`test_a_fit_with_current_recovers_every_parameter`,
    :func:`test_a_fit_without_current_names_what_it_cannot_separate`), not made twice."""
    arm, motor, rec, _ = make_record(seed, 8.0)
    res = fit(rec, log=None)
    assert res.converged
    check_recovered(res, arm, motor, rec)
    assert not res.not_separable
    no_current = Record(rec.time_s, rec.voltage_v, rec.angle_rad, None)
    res = fit(no_current, log=None)
    assert res.converged and res.not_separable and not res.failed, res.verdict
    check_reported(res)
    combos = {c["name"]: c for c in res.combinations}
    for name in ("Kt/R", "tau_m"):
        true = COMBINATIONS[name][2](arm, motor)
        assert abs(combos[name]["value"] - true) < 0.05 * abs(true), name
    assert res.rms_pct["angle"] < 1.0


# -- records a fit would fit silently wrong (issue 38) -----------------------------------------
@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """A 3 s record with current of random plant 0 (the excitation's rest, 0.5 s, first)."""
    arm, motor, rec, _ = make_record(0, 3.0)
    return rec


def _variant(rec: Record, **columns) -> Record:
    cols = {"time_s": rec.time_s, "voltage_v": rec.voltage_v, "angle_rad": rec.angle_rad,
            "current_a": rec.current_a, **columns}
    return Record(cols["time_s"], cols["voltage_v"], cols["angle_rad"], cols["current_a"])


def _refused(tmp_path, capsys, rec: Record, phrase: str, config: ExperimentConfig | None = None,
             extra=()) -> None:
    """identify.py on ``rec`` exits 2 with one line holding ``phrase``, writes nothing and
    prints no warning."""
    import warnings

    path = tmp_path / "r.csv"
    rec.to_csv(path)
    argv = [str(path), "--out", str(tmp_path / "out"), "--quiet", *extra]
    if config is not None:
        (tmp_path / "start.json").write_text(json.dumps(config.to_dict()))
        argv += ["--config", str(tmp_path / "start.json")]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code = cli.run(argv, "identify.py")
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and phrase in err[0], (code, err)
    assert "Traceback" not in err[0] and not (tmp_path / "out").exists()
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)], caught


def test_an_angle_in_milliradians_or_degrees_is_refused(good, tmp_path, capsys):
    """The no-load speed bounds the arm's speed: 1000 or 57.3 times the angle turns faster
    than any voltage within the supply can."""
    for scale in (1e3, 180 / np.pi):
        _refused(tmp_path, capsys, _variant(good, angle_rad=good.angle_rad * scale),
                 "milliradians or degrees")


def test_a_current_in_milliamps_or_with_its_sign_flipped_is_refused(good, tmp_path, capsys):
    _refused(tmp_path, capsys, _variant(good, current_a=good.current_a * 1e3), "milliamps")
    _refused(tmp_path, capsys, _variant(good, current_a=-good.current_a), "sign is flipped")


def test_turns_and_offsets_of_whole_turns_are_refused(good, tmp_path, capsys):
    t = good.time_s
    ramp = np.clip((t - 0.5) / (t[-1] - 0.5), 0.0, 1.0)
    # two turns at a speed the motor can give; fifty turns faster than it can
    _refused(tmp_path, capsys, _variant(good, angle_rad=good.angle_rad + 4 * np.pi * ramp),
             "turns")
    _refused(tmp_path, capsys, _variant(good, angle_rad=good.angle_rad + 100 * np.pi * ramp),
             "faster than this motor")
    _refused(tmp_path, capsys, _variant(good, angle_rad=good.angle_rad + 6 * np.pi),
             "3 whole turn(s) from hanging")


def test_a_record_without_a_rest_at_the_start_is_refused(good, tmp_path, capsys):
    k = 500  # the excitation's rest
    cut_rec = Record(good.time_s[k:] - good.time_s[k], good.voltage_v[k:],
                     good.angle_rad[k:], good.current_a[k:])
    _refused(tmp_path, capsys, cut_rec, "no rest at the start")
    # 0 V for the first 0.5 s, but the arm still swinging there (a record cut after a move)
    t = good.time_s
    swing = np.where(t < 0.5, 0.2 * np.cos(2 * np.pi * 1.5 * t), 0.0)
    _refused(tmp_path, capsys, _variant(good, angle_rad=good.angle_rad + swing),
             "the angle moves during the first 500 samples at 0 V")


def test_a_frozen_encoder_or_an_unplugged_current_sensor_is_refused(good, tmp_path, capsys):
    _refused(tmp_path, capsys, _variant(good, angle_rad=np.zeros_like(good.angle_rad)),
             "angle_rad never moves")
    _refused(tmp_path, capsys, _variant(good, current_a=np.zeros_like(good.current_a)),
             "current_a never leaves its noise")


def test_start_configs_far_from_the_record_are_refused(good, tmp_path, capsys):
    cfg = ExperimentConfig()
    for changes, phrase in (
            ({"motor": {"resistance_ohm": 1e-6}}, "resistance_ohm is about"),
            ({"motor": {"torque_constant_nm_per_a": 1e-9,
                        "back_emf_constant_v_s_per_rad": 1e-9}},
             "torque_constant_nm_per_a is about"),
            ({"arm": {"coulomb_friction_nm": 1000.0}}, "Coulomb friction 1000 N*m"),
            ({"arm": {"link_length_m": 10.0, "link_mass_kg": 100.0}}, "needs"),
            ({"sim": {"physics_dt_s": 0.1, "control_dt_s": 0.1}}, "physics step 0.1 s"),
            ({"motor": {"gear_efficiency": 0.1}}, "gear_efficiency 0.1 is outside")):
        _refused(tmp_path, capsys, good, phrase, cfg.with_(**changes))
    # without current the start's friction against its motor's torque still shows
    no_current = _variant(good, current_a=None)
    _refused(tmp_path, capsys, no_current, "its arm never moves",
             cfg.with_(motor={"torque_constant_nm_per_a": 1e-9,
                              "back_emf_constant_v_s_per_rad": 1e-9}))


def test_every_inertia_parameter_free_is_said(good):
    """Link mass, length, payload and rotor inertia free: the record sets two numbers of
    them; the fit says so (a warning in its result and fit.md) whatever its budget."""
    res = fit(good, free=("payload_kg", "link_mass_kg", "link_length_m",
                          "rotor_inertia_kg_m2"), max_evaluations=4, n_candidates=0,
              log=None)
    assert res.warnings and "inertia M and the gravity moment G" in res.warnings[0]
    assert "warning: payload_kg, link_mass_kg, link_length_m" in report(res)


# -- the fit's verdict (issues 38 and 39) ------------------------------------------------------
class _Played:
    """An open-loop voltage per control step, keeping the encoder's readings (the record's
    angle), as excite.ExcitationLoop does."""

    name = "played"

    def __init__(self, volts: np.ndarray) -> None:
        self.volts = volts

    def reset(self) -> None:
        self.measured = []

    def compute(self, t_s: float, reference_rad: float, measured_rad: float) -> float:
        self.measured.append(measured_rad)
        return float(self.volts[min(len(self.measured) - 1, len(self.volts) - 1)])


def over_the_top_record(seed: int, duration_s: float = 4.0, amplitude_v: float = 9.0,
                        commanded: bool = False):
    """Random plant ``seed`` driven open loop by a 0.7 Hz square wave of ``amplitude_v`` plus
    three sines, after a 0.5 s rest: the arm swings over the top and the drive clamps at
    its current limit; 1e-3 rad encoder noise on the quantised angle, 0.01 A current noise.
    The voltage column: the one the drive applied (where it clamps, the one that holds the
    limit, as excite.simulate_record records), or with ``commanded`` the rig's command."""
    arm, motor = random_plant(seed)
    dt = 1e-3
    t = np.arange(round(duration_s / dt)) * dt
    rng = np.random.default_rng(seed)
    on = t >= 0.5
    volts = on * (amplitude_v * np.sign(np.sin(2 * np.pi * 0.7 * (t - 0.5)))
                  + sum(rng.uniform(0.3, 1.0) * np.sin(2 * np.pi * f * t + rng.uniform(0, 6))
                        for f in (1.3, 2.9, 4.1)))
    law = _Played(volts)
    sim = SimConfig(duration_s=duration_s, seed=seed)
    traj = Plant(arm, motor, SENSOR, sim).run(law, np.zeros(sim.n_steps))
    current = traj.current_a + np.random.default_rng([seed, 1]).normal(0, CURRENT_NOISE_A,
                                                                        len(t))
    rec = Record(traj.time_s, volts if commanded else traj.voltage_v, np.array(law.measured),
                 current, "simulated")
    at_limit = float(np.mean(np.abs(traj.current_a) >= motor.current_limit_a * (1 - 1e-9)))
    return arm, motor, rec, float(np.max(np.abs(traj.angle_rad))), at_limit


def summary_of(res) -> dict:
    """A FitResult as the manifest's ``fit`` part holds it (None for a missing error)."""
    def finite(v):
        return v if np.isfinite(v) else None

    return {"free": list(res.free), "failed": res.failed, "verdict": res.verdict,
            "fitted": res.fitted, "noise_ratio": res.noise_ratio,
            "noise_limit": res.noise_limit,
            "stderr": {k: finite(v) for k, v in res.stderr.items()},
            "combinations": [{"stderr": finite(c["stderr"])} for c in res.combinations]}


def check_right_or_failed(fit_: dict, arm, motor) -> dict:
    """Issue 39's bar on a fit (the manifest's ``fit`` part): every free parameter within
    3 % (friction 10 %), or the fit says it failed and gives no standard error; never a
    wrong value with a confident one. Returns the parameters beyond their bar."""
    wrong = {k: v for k, v in fit_["fitted"].items()
             if rel_err(k, v, value_of(arm, motor, k)) > (0.10 if k in FRICTION else 0.03)}
    if fit_["failed"]:
        assert "not at the noise floor" in fit_["verdict"]
        assert all(v is None for v in fit_["stderr"].values())
        assert all(c["stderr"] is None for c in fit_["combinations"])
    else:
        assert max(fit_["noise_ratio"].values()) <= fit_["noise_limit"]
        for k, v in wrong.items():  # beyond its bar only where its error says so (3 sigma)
            se = fit_["stderr"][k]
            assert se is not None and abs(v - value_of(arm, motor, k)) < 3 * se, (k, v, se)
    return wrong


@COMMAND_FIT
def test_a_fit_at_the_noise_floor_says_so(command_fit):
    _, _, _, out = command_fit
    man = json.loads((out / "manifest.json").read_text())["fit"]
    assert not man["failed"] and man["verdict"].startswith("at the noise floor")
    # the rest's 500 samples and the record's 8000: 1 + 3 sqrt(1 / 1000 + 1 / 16000)
    assert man["noise_limit"] == pytest.approx(1 + 3 * np.sqrt(1 / 1000 + 1 / 16000))
    assert 0.9 < min(man["noise_ratio"].values()) <= max(man["noise_ratio"].values()) \
        <= man["noise_limit"]
    assert man["noise_floor"]["angle"] == pytest.approx(1e-3, rel=0.1)  # SENSOR's noise
    assert man["noise_floor"]["current"] == pytest.approx(CURRENT_NOISE_A, rel=0.1)
    assert all(v is not None and v > 0 for v in man["stderr"].values())
    assert "**at the noise floor" in (out / "fit.md").read_text()


def test_a_fit_the_plant_cannot_follow_says_it_failed(good, tmp_path, capsys):
    """A start whose payload is 0.5 kg off, the payload not free: no R fits the record to
    its noise; identify.py exits 1 with one line, the folder marked failed."""
    path = tmp_path / "r.csv"
    good.to_csv(path)
    arm, _ = random_plant(0)
    start = ExperimentConfig().with_(arm={"payload_kg": arm.payload_kg + 0.5})
    (tmp_path / "start.json").write_text(json.dumps(start.to_dict()))
    code = cli.run([str(path), "--out", str(tmp_path / "out"), "--quiet", "--free",
                    "resistance_ohm", "--config", str(tmp_path / "start.json")], "identify.py")
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and "failed: not at the noise floor" in err[0], err
    man = json.loads((tmp_path / "out" / "manifest.json").read_text())["fit"]
    assert man["failed"] and man["stderr"] == {"resistance_ohm": None}
    assert min(man["noise_ratio"].values()) > man["noise_limit"]
    md = (tmp_path / "out" / "fit.md").read_text()
    assert "**failed: not at the noise floor" in md and "| resistance_ohm | R |" in md


@pytest.mark.slow
def test_over_the_top_into_the_current_limit_is_right_or_says_it_failed(tmp_path, capsys):
    """Issue 39's case: an open-loop voltage swings the arm over the top and into the
    current limit. Either every parameter is right, or identify.py exits 1 with one line,
    its folder marked failed, fit.md saying "not at the noise floor", no standard errors."""
    arm, motor, rec, peak, at_limit = over_the_top_record(0)
    assert peak > np.pi / 2 and at_limit > 0.05  # past horizontal, into the limit
    path = tmp_path / "r.csv"
    rec.to_csv(path)
    code = cli.run([str(path), "--out", str(tmp_path / "out"), "--quiet"], "identify.py")
    err = capsys.readouterr().err.strip().splitlines()
    man = json.loads((tmp_path / "out" / "manifest.json").read_text())["fit"]
    fitted = ExperimentConfig.from_file(tmp_path / "out" / "fitted.json")
    assert man["fitted"] == {k: value_of(fitted.arm, fitted.motor, k) for k in man["free"]}
    check_right_or_failed(man, arm, motor)
    if man["failed"]:
        assert code == 1 and len(err) == 1 and "not at the noise floor" in err[0], err
        md = (tmp_path / "out" / "fit.md").read_text()
        assert "**failed: not at the noise floor" in md and "no standard errors" in md
    else:
        assert code == 0


def test_a_parameter_at_its_bound_is_named_with_what_it_means(good):
    """A plant without payload: the payload ends at its bound 0 kg; the fit names it, says
    what that means and gives it no standard error."""
    arm, motor = random_plant(0)
    arm = ArmParams(**{**arm.to_dict(), "payload_kg": 0.0})
    rec, _ = simulate_record(Excitation(duration_s=3.0, seed=0), arm, motor, SENSOR,
                             current_noise_a=CURRENT_NOISE_A)
    res = fit(rec, log=None)
    assert "payload_kg" in res.at_bound and "payload_kg" in res.not_separable
    assert "lower bound 0 kg, the physical limit" in res.bounds["payload_kg"]
    assert np.isnan(res.stderr["payload_kg"])
    assert f"- payload_kg: {res.bounds['payload_kg']}" in report(res)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(4))
def test_plants_not_told_into_the_current_limit_are_right_or_failed(seed):
    """Random plants the fit was not told: a closed-loop excitation at the full supply that
    runs into the current limit, and an open-loop one over the top: right, or failed."""
    arm, motor = random_plant(seed)
    exc = Excitation(duration_s=6.0, seed=seed, amplitude_v=24.0, multisine_v=8.0,
                     angle_limit_rad=1.4)
    rec, summary = simulate_record(exc, arm, motor, SENSOR, current_noise_a=CURRENT_NOISE_A)
    assert summary["peak_current_a"] >= motor.current_limit_a * (1 - 1e-9)
    check_right_or_failed(summary_of(fit(rec, log=None)), arm, motor)
    for commanded in (False, True):
        arm, motor, rec, peak, at_limit = over_the_top_record(seed, 6.0, commanded=commanded)
        assert peak > np.pi / 2 and at_limit > 0
        check_right_or_failed(summary_of(fit(rec, log=None)), arm, motor)


@pytest.mark.slow
def test_over_the_top_with_the_commanded_voltage_is_fitted_by_continuation():
    """The record of the rig's command (the plant's own clamp replays the current limit):
    the whole record's fit stops in a local minimum, the fit over growing stretches
    (1, 2 s, then 4 s) reaches the noise floor and every parameter."""
    arm, motor, rec, _, _ = over_the_top_record(0, commanded=True)
    res = fit(rec, log=None)
    assert not res.failed, res.verdict
    wrong = check_right_or_failed(summary_of(res), arm, motor)
    assert not wrong
