"""run_arm --viewer: a one-line error (exit 2, nothing written) where there is no display; the
replay itself, driven through a stand-in for MuJoCo's passive viewer."""

from contextlib import contextmanager

import numpy as np

from armsim import viewer


def test_no_display_is_one_line_and_exit_2_before_any_work(tmp_path, armsim_run, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.chdir(tmp_path)
    rc, out, err = armsim_run("run_arm.py", "--viewer", "--no-video", "--duration", "1")
    assert rc == 2 and not out
    assert err.count("\n") == 1 and "--viewer: no display here (DISPLAY is not set)" in err
    assert not list(tmp_path.iterdir())  # no runs/ folder


def test_a_display_that_cannot_be_opened_is_one_line_too(tmp_path, armsim_run, monkeypatch):
    monkeypatch.setenv("DISPLAY", ":97")  # no X server listens there
    monkeypatch.chdir(tmp_path)
    rc, _, err = armsim_run("run_arm.py", "--viewer", "--no-video", "--duration", "1")
    assert rc == 2 and err.count("\n") == 1 and "--viewer:" in err
    assert not list(tmp_path.iterdir())


class FakeViewer:
    def __init__(self, model, data, close_after=None):
        self.model, self.data, self.poses, self.close_after = model, data, [], close_after

    def is_running(self):
        return self.close_after is None or len(self.poses) < self.close_after

    @contextmanager
    def lock(self):
        yield

    def sync(self):
        self.poses.append(float(self.data.qpos[0]))


def _launcher(close_after=None):
    made = []

    @contextmanager
    def launch(model, data):
        made.append(FakeViewer(model, data, close_after))
        yield made[-1]

    return launch, made


def _result(duration="2"):
    from armsim.config import ExperimentConfig
    from armsim.experiments.experiment import prepare, run

    cfg = ExperimentConfig().with_(sim={"duration_s": float(duration)})
    return run(prepare(cfg))


def test_the_replay_shows_the_recorded_angles_at_real_speed():
    res = _result()
    launch, made = _launcher()
    now, slept = [0.0], []

    def sleep(s):
        slept.append(s)
        now[0] += s

    n = viewer.show(res.plant.model, res.trajectory, launch=launch, clock=lambda: now[0],
                    sleep=sleep)
    assert n == len(made[0].poses) == 120  # 2 s at 60 frames/s
    t = res.trajectory.time_s
    k = np.searchsorted(t, 1.0)
    assert min(abs(p - res.trajectory.angle_rad[k]) for p in made[0].poses) < 1e-3
    assert abs(now[0] - (t[-1] - 1 / 60)) < 0.02  # paced to the run's own clock


def test_closing_the_window_ends_the_replay():
    res = _result("1")
    launch, made = _launcher(close_after=5)
    assert viewer.show(res.plant.model, res.trajectory, launch=launch, sleep=lambda s: None) == 5
