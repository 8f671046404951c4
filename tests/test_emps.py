"""The EMPS benchmark (``armsim.training.emps``): the rig's law against the Simulink model's
blocks, the plant's replay against an exact simulation of the reference model, a closed-loop
fit that recovers the parameters of a simulated record, the importer and the fetch's bad
inputs; on the real records (data/emps/, which scripts/fetch_emps.py fills),
the recorded law, IDIM-LS and the reference model's replay."""

from __future__ import annotations

import urllib.error
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.io import savemat
from scipy.signal import lfilter

from armsim.experiments import emps as xemps
from armsim.training import emps as em
from armsim.training.servo import SearchConfig
from controllers.cascade import CascadePP

ROOT = Path(__file__).resolve().parent.parent
GTAU, KP, KV = 35.15065188248547, 160.18, 243.45
TRUTH = em.EmpsModel(mass_kg=80.0, viscous_n_s_per_m=150.0, coulomb_n=15.0, offset_n=-4.0)


def _data_dir() -> Path | None:
    d = xemps.DATA_DIR
    return d if all((d / n).is_file() for n in xemps.FILES) else None


def _blank(duration_s: float = 3.0, pulses: bool = False) -> em.EmpsRecord:
    """An EMPS-like record's inputs: a reference over 0-0.16 m from rest at several speeds
    up to 0.3 m/s (so that viscous and Coulomb friction separate), the command within its
    +-10 V; optionally 0.2 s force pulses of 2 V (70 N)."""
    t = np.arange(0.0, duration_s, 1e-3)
    qg = 1e-4 + 0.07 * (1 - np.cos(2 * np.pi * 0.5 * t)) + 0.01 * (1 - np.cos(2 * np.pi * 1.3 * t))
    pulse = np.where((t % 1.0 > 0.4) & (t % 1.0 < 0.6), 2.0, 0.0) if pulses else 0 * t
    return em.EmpsRecord(t, np.full_like(t, 1e-4), qg, 0 * t, pulse, GTAU, KP, KV, "", "sim")


def _simulated(model: em.EmpsModel, **kw) -> em.EmpsRecord:
    """A record of ``model`` made by the exact simulation (no MuJoCo): what an encoder and
    the drive's log would hold."""
    blank = _blank(**kw)
    sim = em.simulate_exact(blank, model)
    return replace(blank, position_m=sim.position_m[:, 0],
                   command_v=sim.force_n[:, 0] / GTAU)


# -- the law ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("delay", [0, 1])
def test_the_law_is_the_simulink_blocks(delay):
    """CascadePP (compiled) equals the Simulink model's blocks run as discrete filters
    (scipy's lfilter): FIR [0.5 0.5], [1 -1]/tec, Sum2, kv, Unit Delay, +-viradm."""
    rng = np.random.default_rng(0)
    n, dt = 400, 1e-3
    y = np.cumsum(rng.normal(0, 2e-4, n))
    r = y + rng.normal(0, 5e-4, n)
    padded = np.r_[y[0], y[0], y]  # before two readings: the first (no velocity)
    velocity = lfilter([1, -1], [dt], lfilter([0.5, 0.5], [1], padded))[2:]
    u = KV * (KP * (r - y) - velocity)
    expected = np.clip(np.r_[0.0, u[:-1]] if delay else u, -10, 10)
    law = CascadePP(dt, 10.0, KP, KV, delay_samples=delay)
    got = np.array([law.compute(k * dt, r[k], y[k]) for k in range(n)])
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-9)
    assert np.any(np.abs(expected) == 10.0) and np.any(np.abs(expected) < 10.0)


def test_the_law_batched_is_the_law_per_arm():
    rng = np.random.default_rng(1)
    y, r = rng.normal(0, 1e-3, (50, 3)), rng.normal(0, 1e-3, (50, 3))
    kv = np.array([100.0, 243.45, 300.0])
    batch = CascadePP(1e-3, 10.0, KP, kv, delay_samples=1, n_arms=3)
    got = np.array([batch.compute(0.0, r[k], y[k]) for k in range(50)])
    for i in range(3):
        one = CascadePP(1e-3, 10.0, KP, float(kv[i]), delay_samples=1)
        np.testing.assert_array_equal(got[:, i], [one.compute(0.0, r[k, i], y[k, i])
                                                  for k in range(50)])


# -- the plant against an independent simulation ---------------------------------------------------
def test_the_analogy_round_trips_and_the_link_is_negligible():
    servo = TRUTH.servo(GTAU)
    assert em.EmpsModel.of_servo(servo) == TRUTH
    assert servo.motor.drive == "current" and servo.motor.ideal_joint_torque_per_amp_nm_per_a \
        == pytest.approx(GTAU)
    assert servo.arm.gravity_moment_nm() * np.sin(0.25) < 1e-5 * TRUTH.coulomb_n
    assert servo.arm.link_inertia_about_joint_kg_m2() < 1e-7 * TRUTH.mass_kg


def test_pulses_become_force_windows():
    rec = _blank(pulses=True)
    events = em.pulse_faults(rec).events
    assert len(events) == 3
    assert [e.start_s for e in events] == pytest.approx([0.401, 1.401, 2.401], abs=1.5e-3)
    assert all(e.duration_s == pytest.approx(0.199, abs=1.5e-3) for e in events)
    assert all(e.torque_nm == pytest.approx(2 * GTAU) for e in events)


@pytest.mark.parametrize("pulses", [False, True])
def test_the_replay_matches_the_exact_simulation(pulses):
    """The plant's replay (MuJoCo, the compiled law, the current drive, the pulses as
    external forces) against the reference model integrated exactly between samples: within
    0.3 % of the force (RMS) and 0.2 um of position at the 0.1 ms physics step, and the
    difference shrinks with the step as a first-order method's (1 ms: several times more)."""
    rec = _blank(pulses=pulses)
    exact = em.simulate_exact(rec, em.REFERENCE)
    errs = {}
    for h in (1e-4, 1e-3):
        plant = em.replay(rec, [em.REFERENCE], physics_dt_s=h)
        df = plant.force_n - exact.force_n
        errs[h] = np.sqrt(np.mean(df**2)) / np.sqrt(np.mean(exact.force_n**2))
        if h == 1e-4:
            assert np.sqrt(np.mean((plant.position_m - exact.position_m) ** 2)) < 2e-7
    assert errs[1e-4] < 0.003 and errs[1e-4] < 0.2 * errs[1e-3]


def test_the_fit_recovers_a_simulated_axis():
    """A record of an axis the fit is not told (M 80, Fv 150, Fc 15, offset -4), made by the
    exact simulation, fitted on the plant from a start 40-70 % off: within 3 % each."""
    rec = _simulated(TRUTH)
    start = em.EmpsModel(mass_kg=50.0, viscous_n_s_per_m=250.0, coulomb_n=8.0, offset_n=-1.2)
    fit = em.fit_emps(rec, start, search=SearchConfig(step=0.15, popsize=8, generations=45),
                      log=None)
    for k, v in TRUTH.as_dict().items():
        assert fit.model.as_dict()[k] == pytest.approx(v, rel=0.03), k
    assert not fit.at_bound


def test_a_wrong_model_fits_worse():
    """The loss can tell: the truth scores far below the reference model on that record."""
    rec = _simulated(TRUTH)
    loss = em.losses(rec, [TRUTH, em.REFERENCE])
    assert loss[0] < 0.1 * loss[1]


# -- the importer and bad inputs -------------------------------------------------------------------
def _mat(path: Path, drop: str = "", **extra) -> Path:
    rec = _simulated(TRUTH, duration_s=0.5)
    d = {"t": rec.time_s[:, None], "qm": rec.position_m[:, None], "qg": rec.reference_m[:, None],
         "vir": rec.command_v[:, None], "gtau": [[GTAU]], "kp": [[KP]], "kv": [[KV]], **extra}
    d.pop(drop, None)
    savemat(path, d)
    return path


def test_the_importer_reads_a_mat_file(tmp_path):
    n = 500
    rec = em.read_emps_mat(_mat(tmp_path / "r.mat", pulses_N=np.full((n, 1), 5, np.uint8)))
    assert len(rec.time_s) == n and rec.dt_s == pytest.approx(1e-3)
    assert rec.gtau_n_per_v == GTAU and rec.kp_per_s == KP and rec.kv_v_s_per_m == KV
    assert np.all(rec.pulse_v == 5.0) and rec.label == "r"
    assert np.all(em.read_emps_mat(_mat(tmp_path / "s.mat")).pulse_v == 0.0)


def test_a_mat_without_qm_is_one_line(tmp_path):
    with pytest.raises(em.EmpsDataError, match=r"missing variable\(s\) qm;") as info:
        em.read_emps_mat(_mat(tmp_path / "r.mat", drop="qm"))
    assert "\n" not in str(info.value)
    (tmp_path / "junk.mat").write_bytes(b"not a mat file at all" * 10)
    with pytest.raises(em.EmpsDataError, match="not a readable MATLAB"):
        em.read_emps_mat(tmp_path / "junk.mat")


def test_the_command_refuses_bad_data_with_one_line(tmp_path, armsim_run):
    data = tmp_path / "data"
    data.mkdir()
    _mat(data / "DATA_EMPS.mat", drop="qm")
    _mat(data / "DATA_EMPS_PULSES.mat")
    code, _, err = armsim_run("fit_emps.py", "--data", data, "--out", tmp_path / "out")
    assert code == 2 and err.count("\n") == 1 and "qm" in err
    code, _, err = armsim_run("fit_emps.py", "--data", tmp_path / "none", "--out",
                              tmp_path / "out")
    assert code == 2 and err.count("\n") == 1 and "fetch_emps.py" in err
    assert not (tmp_path / "out").exists()


def test_the_fetch_offline_is_one_line(tmp_path, monkeypatch, armsim_run):
    def offline(*a, **k):
        raise urllib.error.URLError("[Errno -3] Temporary failure in name resolution")

    monkeypatch.setattr("urllib.request.urlopen", offline)
    code, _, err = armsim_run("fetch_emps.py", "--out", tmp_path / "d")
    assert code == 1 and err.count("\n") == 1 and "cannot download" in err
    assert not list((tmp_path / "d").iterdir())


def test_the_fetch_refuses_a_wrong_file(tmp_path, monkeypatch):
    class Response:
        def __enter__(self):
            return self

        def __exit__(self, *a):
            return False

        def read(self, n):
            return b"a file that is not the record"

    monkeypatch.setattr("urllib.request.urlopen", lambda *a, **k: Response())
    with pytest.raises(xemps.FetchError, match="sha256"):
        xemps.fetch(tmp_path, log=None)
    assert not list(tmp_path.iterdir())


def test_the_twin_config_runs(tmp_path, armsim_run):
    """fitted.json's form (the model on the plant with the rig's law) runs as any config."""
    import json

    cfg = xemps.twin_config(TRUTH, _blank())
    (tmp_path / "twin.json").write_text(json.dumps(cfg.to_dict()))
    code, out, err = armsim_run("run_arm.py", "--config", tmp_path / "twin.json", "--no-video",
                                "--duration", "0.5", "--out", tmp_path / "run")
    assert code == 0 and not err and "cascade" in out


def test_the_data_folder_is_ignored_by_git():
    assert "data/emps/" in (ROOT / ".gitignore").read_text().split()


# -- the real records ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def real():
    d = _data_dir()
    if d is None:
        pytest.skip("EMPS records absent: python scripts/fetch_emps.py puts them in data/emps/")
    return xemps.records(d)


def test_the_real_records_match_their_checksums(real):
    for rec in real:
        assert xemps.sha256(rec.source) == xemps.FILES[Path(rec.source).name]


def test_the_recorded_command_is_the_law(real):
    """vir is the law on the recorded qm and qg, without the Simulink model's delay (to
    0.01 V of 1.5 V RMS), plus the pulse on the validation record."""
    for rec in real:
        law = em.rig_law(rec, delay_samples=0)
        u = np.array([law.compute(0.0, r, y) for r, y in zip(rec.reference_m, rec.position_m,
                                                              strict=True)])
        resid = (rec.command_v - u)[2:]
        on = rec.pulse_v[2:] != 0
        assert np.sqrt(np.mean(resid[~on] ** 2)) < 0.01
        if on.any():  # the pulse as the log holds it: 5.06 V for pulses_N = 5
            assert np.mean(resid[on]) == pytest.approx(5.0, rel=0.02)


def test_idim_ls_reproduces_the_reference(real):
    """Script_IDIM_LS.m on DATA_EMPS.mat gives the reference parameters to 0.6 %."""
    res = em.idim_ls(real[0])
    for k, v in em.REFERENCE.as_dict().items():
        assert res.model.as_dict()[k] == pytest.approx(v, rel=0.006), k


def test_the_reference_model_replays_the_validation_record(real):
    """The reference model through the rig's law follows the validation record to 3 um and
    its force to 8 % RMS, and the plant agrees with the exact simulation to 1 % of force."""
    val = real[1]
    s = em.score(val, [em.REFERENCE])[0]
    assert s.position_rms_m < 3e-6 and s.force_rel_pct < 8.0
    plant, exact = em.replay(val, [em.REFERENCE]), em.simulate_exact(val, em.REFERENCE)
    assert np.linalg.norm(plant.force_n - exact.force_n) < 0.01 * np.linalg.norm(exact.force_n)


@pytest.mark.slow
def test_the_fit_on_the_real_record(real):
    """CMA-ES on the plant (the command's settings, about 70 s) lands within 3 % of the
    reference and within 1 % of where Nelder-Mead on the exact simulation does (Fv and Fc
    trade along a flat valley, where the plant's 0.4 % force difference from the exact
    simulation moves the optimum by about 0.5 %), and the twin errs no more than the
    reference model on the validation record (1 %)."""
    est, val = real
    start = em.EmpsModel(mass_kg=50.0, viscous_n_s_per_m=100.0, coulomb_n=10.0, offset_n=0.0)
    fit = em.fit_emps(est, start, log=None)
    exact, _ = em.fit_exact(est)
    ref = em.REFERENCE.as_dict()
    for k, v in fit.model.as_dict().items():
        assert v == pytest.approx(exact.as_dict()[k], rel=0.01), k
        assert v == pytest.approx(ref[k], rel=0.03), k
    twin, reference = em.score(val, [fit.model, em.REFERENCE])
    assert twin.force_rms_n <= 1.01 * reference.force_rms_n
    assert twin.position_rms_m <= 1.01 * reference.position_rms_m


def test_the_fetch_keeps_files_already_there(real, tmp_path, monkeypatch):
    """Records already in place with the right checksums need no network."""
    import shutil

    for rec in real:
        shutil.copy(rec.source, tmp_path / Path(rec.source).name)
    monkeypatch.setattr("urllib.request.urlopen", lambda *a, **k: pytest.fail("downloaded"))
    assert [p.name for p in xemps.fetch(tmp_path, log=None)] == list(xemps.FILES)
