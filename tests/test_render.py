"""armsim.render: framing that keeps the arm in view, on-screen text, the live plot strip, and
videos decoded back (frame size, text present where a frame without overlays has none)."""

import math

import mujoco
import numpy as np
import pytest

from armsim.params import ArmParams, SimConfig
from armsim.plant import Plant
from armsim.render import (
    ArmTrack,
    ArmView,
    TextOverlay,
    render_side_by_side_video,
    render_track_frames,
    render_track_video,
    render_video,
)

ANGLES = (-math.pi, -math.pi / 2, 0.0, math.pi / 2, math.pi)
MOVING_GEOMS = ("link_geom", "payload_geom", "ghost_link")


@pytest.fixture(scope="module")
def default_model():
    return Plant().model


@pytest.fixture(scope="module")
def long_model():
    # twice the link, three times the payload radius: the tip swings below the floor's height
    return Plant(arm=ArmParams(link_length_m=0.6, payload_radius_m=0.08)).model


def track(n=400, angle=0.5, reference=0.6, payload=0.5, voltage=3.0, label="PID", t0=0.0):
    t = t0 + np.arange(n) * 1e-3
    ramp = np.linspace(0, 1, n)
    return ArmTrack(t, angle * ramp, np.full(n, reference), np.full(n, payload),
                    voltage * ramp, label)


def decode(path) -> list[np.ndarray]:
    import imageio.v2 as imageio

    return [f for f in imageio.get_reader(path)]  # not list(): len() of the reader is inf


# -- framing ---------------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["default", "long link, big payload"])
@pytest.mark.parametrize("size", [(640, 480, 44), (320, 480, 62), (160, 240, 0)])
def test_framing_keeps_the_arm_payload_and_ghost_inside_the_frame(which, size, default_model,
                                                                  long_model):
    model = default_model if which == "default" else long_model
    width, height, top = size
    view = ArmView(model)
    view.frame(width, height, top_px=top)
    ids = {mujoco.mj_name2id(view.model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in MOVING_GEOMS}
    payload = mujoco.mj_name2id(view.model, mujoco.mjtObj.mjOBJ_GEOM, "payload_geom")
    data = mujoco.MjData(view.model)
    renderer = mujoco.Renderer(view.model, height, width)
    renderer.enable_segmentation_rendering()
    spans = {}
    try:
        for angle in ANGLES:
            view.pose(data, angle, angle, 1.0)
            renderer.update_scene(data, camera=view.camera_id)
            seg = renderer.render()
            geom = np.where(seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM, seg[..., 0], -1)
            moving = np.isin(geom, list(ids))
            rows, cols = np.nonzero(geom == payload)
            assert rows.size > 20, f"payload hidden at {angle:+.3f} rad"
            assert not moving[:, [0, -1]].any() and not moving[[-1]].any(), angle
            assert not moving[: top + 1].any(), f"arm under the text band at {angle:+.3f} rad"
            spans[angle] = (cols.min(), cols.max(), rows.min(), rows.max())
    finally:
        renderer.close()
    # tight, not merely inside: the sweep spans most of the limiting side of the free area
    x0, x1, y0, y1 = (f(s[i] for s in spans.values()) for i, f in enumerate((min, max) * 2))
    assert max((x1 - x0) / width, (y1 - y0) / (height - top)) > 0.75


def test_framing_is_derived_from_the_model_size(default_model, long_model):
    short, long = ArmView(default_model), ArmView(long_model)
    assert short.tip_distance_m == pytest.approx(0.3) and short.payload_radius_m == 0.025
    assert long.tip_distance_m == pytest.approx(0.6) and long.payload_radius_m == 0.08
    assert long.sweep_radius_m == pytest.approx(0.68)
    for v in (short, long):
        v.frame(320, 480)
    cam = short.camera_id
    dist = [np.linalg.norm(v.model.cam_pos[cam] - v.hinge_m) for v in (short, long)]
    assert dist[1] / dist[0] == pytest.approx(0.68 / 0.325, rel=0.02)


def test_the_callers_model_is_not_changed(default_model):
    before = {k: np.array(getattr(default_model, k)) for k in ("cam_pos", "geom_rgba", "geom_pos")}
    frames = render_track_frames(default_model, track(payload=0.0), 10, 64, 48)
    assert next(frames).shape == (48, 64, 3)
    frames.close()
    for k, v in before.items():
        np.testing.assert_array_equal(getattr(default_model, k), v)


def test_track_rejects_bad_arrays():
    t = np.arange(3) * 1e-3
    with pytest.raises(ValueError, match="voltage_v has 2 rows"):
        ArmTrack(t, t, t, t, t[:2])
    with pytest.raises(ValueError, match="angle_rad"):
        ArmTrack(t, np.array([0, np.nan, 0]), t, t, t)
    with pytest.raises(ValueError, match="increasing"):
        ArmTrack(t[::-1], t, t, t, t)


# -- text ------------------------------------------------------------------------------------
@pytest.mark.parametrize("width,columns", [(640, 4), (320, 2), (160, 1)])
def test_text_layout_fits_the_width(width, columns):
    text = TextOverlay(width, 480)
    assert text.columns == columns
    assert text.height < 480 / 4


def _band_checks(with_text: np.ndarray, without: np.ndarray, band: int) -> None:
    a, b = with_text[:band].astype(float), without[:band].astype(float)
    assert np.abs(a - b).mean() > 40  # the band is there: darker than the sky, with text
    bright = a.mean(axis=2) > 170
    assert 0.01 < bright.mean() < 0.4  # text, not an empty box
    assert np.median(a.mean(axis=2)) < 90  # on a dark box


def test_single_video_has_its_size_and_text(tmp_path, default_model):
    tr = track(n=600, label="PID")  # 0.6 s at 10 frames/s: 6 frames
    n_text = render_track_video(default_model, tr, tmp_path / "text.mp4", 10, 320, 240)
    n_plain = render_track_video(default_model, tr, tmp_path / "plain.mp4", 10, 320, 240,
                                 overlay=False)
    text, plain = decode(tmp_path / "text.mp4"), decode(tmp_path / "plain.mp4")
    assert n_text == n_plain == len(text) == len(plain) == 6
    assert text[3].shape == plain[3].shape == (240, 320, 3)
    band = TextOverlay(320, 240).height
    _band_checks(text[3], plain[3], band)
    # the time and the values change from frame to frame
    changed = np.abs(text[0][:band].astype(int) - text[5][:band]).max(axis=2) > 80
    assert changed.sum() > 20


def test_side_by_side_video_labels_each_panel(tmp_path, default_model):
    panels = [(default_model, track(label="PID")), (default_model, track(angle=-1, label="ANN"))]
    n = render_side_by_side_video(panels, tmp_path / "sbs.mp4", 10, 320, 240)
    plain = render_side_by_side_video(panels, tmp_path / "plain.mp4", 10, 320, 240,
                                      overlay=False)
    text, without = decode(tmp_path / "sbs.mp4"), decode(tmp_path / "plain.mp4")
    assert n == plain == len(text) == 4
    assert text[2].shape == (240, 320, 3)  # two 160-wide panels
    band = TextOverlay(160, 240).height
    for half in (slice(0, 160), slice(160, 320)):
        _band_checks(text[2][:, half], without[2][:, half], band)
    # the labels differ, so the two panels' bands differ
    assert np.abs(text[2][:band, 2:60].astype(float) - text[2][:band, 162:220]).mean() > 2


def test_compatibility_wrapper_renders_an_armsim_run(tmp_path):
    sim = Plant(config=SimConfig(duration_s=0.2))
    from armsim.references import StepReference
    from controllers import PID

    traj = sim.run(PID(1e-3, 24.0), StepReference(0.0, 0.5, 0.05))
    assert render_video(sim, traj, tmp_path / "a.mp4", 10, 160, 120, label="PID") == 2
    assert decode(tmp_path / "a.mp4")[1].shape == (120, 160, 3)
    assert sim.payload_kg == 0.5 and sim.model.geom_rgba[sim._payload_geom][3] == 1


# -- live plot -------------------------------------------------------------------------------
def test_live_plot_strip_draws_angle_and_reference(default_model):
    tr = track(n=2000, angle=1.0, reference=0.8)
    with_plot = render_track_frames(default_model, tr, 1, 320, 240, live_plot=True)
    frames = list(with_plot)
    assert len(frames) == 2 and frames[1].shape == (240, 320, 3)
    strip = frames[1][240 - 48:].astype(int)
    orange = (strip[..., 0] > 200) & (strip[..., 1] > 130) & (strip[..., 2] < 130)
    green = (strip[..., 1] > 200) & (strip[..., 0] < 160) & (strip[..., 2] < 160)
    assert orange.sum() > 50 and green.sum() > 50
    # the newest sample sits at the right edge: the reference line reaches it
    assert green[:, -3:].any()
