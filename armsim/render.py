"""Off-screen rendering of recorded arm runs to MP4 (no display needed).

Frames are rendered after the run, by replaying the recorded angle, reference (ghost) and
payload at the video's frame times, so rendering never slows or perturbs the physics.
Shadows and multisampling are off (see arm_models/scene.xml): about 80 frames/s at 640x480
in software GL instead of about 11.

The module needs no simulator object. It takes

- a compiled scene (``mujoco.MjModel``) in which it finds by name the joint ``shoulder``, the
  ghost mocap body ``ghost``, the payload body ``payload`` and its geom ``payload_geom``, and
  the camera ``side`` (:class:`ArmView` works on a private copy, never on the caller's model);
- an :class:`ArmTrack`: plain per-physics-step arrays (time, angle, reference, payload,
  voltage) and a label.

Framing: :meth:`ArmView.frame` moves the ``side`` camera (in the copy; its orientation and
field of view stay) back and sideways until every moving geom (link subtree, payload, ghost),
swept through a whole turn about the hinge, lies inside the part of the frame that the text
band leaves free, with a margin of :data:`MARGIN_FRACTION` of the sweep radius. The extents
are the exact perspective silhouettes of bounding spheres, so the framing follows any link
length, payload radius and frame (or side-by-side panel) aspect ratio. A floor plane that
would hide part of the sweep (a link longer than the post is high) is lowered in the copy.

On-screen text (``overlay=True``): a dark translucent band on top of each view holds the
label, the simulated time, the reference and the measured angle (rad), the payload (kg) and
the voltage (V), blitted onto the frame before encoding from glyphs that Pillow renders once
(:class:`GlyphPainter`; about 0.5 ms a frame, a few per cent of render + encode; bench.py
measures it). ``live_plot=True`` adds a strip under the view with the angle and the
reference over the last :data:`PLOT_WINDOW_S` s (off by default; the view keeps 80 % of the
height).
"""

from __future__ import annotations

import copy
import math
import os
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from armsim.model import CAMERA, GHOST, JOINT, PAYLOAD, PAYLOAD_GEOM
from armsim.model import PAYLOAD_RGBA as DEFAULT_PAYLOAD_RGBA  # when the model hides the sphere

if TYPE_CHECKING:  # the compatibility wrappers only read .model and the trajectory columns
    from armsim.plant import Plant
    from armsim.trajectory import Trajectory
MARGIN_FRACTION = 0.06  # free space around the sweep, as a fraction of the sweep radius
PLOT_WINDOW_S = 4.0  # time span of the live plot strip

# Text colours chosen to match the scene: the ghost is green, the link orange, the payload blue.
WHITE, GREEN, ORANGE, BLUE = (240, 240, 240), (120, 230, 130), (255, 170, 80), (140, 180, 255)
GREY = (150, 150, 160)


@dataclass(frozen=True)
class ArmTrack:
    """One recorded run as plain arrays, one row per physics step.

    Attributes:
        time_s: simulated time of each row (s), increasing.
        angle_rad: measured joint angle (rad).
        reference_rad: commanded angle (rad), shown by the ghost link.
        payload_kg: tip mass (kg); 0 hides the payload sphere.
        voltage_v: armature voltage (V).
        label: what the video calls this run (e.g. the controller's name).
    """

    time_s: np.ndarray
    angle_rad: np.ndarray
    reference_rad: np.ndarray
    payload_kg: np.ndarray
    voltage_v: np.ndarray
    label: str = ""

    COLUMNS = ("time_s", "angle_rad", "reference_rad", "payload_kg", "voltage_v")

    def __post_init__(self) -> None:
        n = None
        for name in self.COLUMNS:
            a = np.asarray(getattr(self, name), dtype=float)
            if a.ndim != 1 or a.size == 0 or not np.all(np.isfinite(a)):
                raise ValueError(f"ArmTrack.{name} must be a non-empty 1-D array of finite "
                                 f"numbers, got shape {a.shape}")
            if n is not None and a.size != n:
                raise ValueError(f"ArmTrack.{name} has {a.size} rows, time_s has {n}")
            n = a.size
            object.__setattr__(self, name, a)
        if np.any(np.diff(self.time_s) <= 0):
            raise ValueError("ArmTrack.time_s must be strictly increasing")
        object.__setattr__(self, "label", str(self.label))

    @classmethod
    def from_trajectory(cls, traj, label: str = "") -> ArmTrack:
        """From any record with the five columns as attributes (a one-arm ``Trajectory``)."""
        return cls(**{c: getattr(traj, c) for c in cls.COLUMNS}, label=label)


def frame_indices(t: np.ndarray, fps: float) -> np.ndarray:
    """Trajectory rows nearest to each frame time 0, 1/fps, ... within the run."""
    duration = t[-1] - t[0] + (t[1] - t[0] if len(t) > 1 else 0.0)
    n_frames = max(1, int(np.floor(duration * fps + 1e-9)))
    times = t[0] + np.arange(n_frames) / fps
    return np.clip(np.searchsorted(t, times - 1e-12), 0, len(t) - 1)


# -- the scene ---------------------------------------------------------------------------------
def _name2id(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str, what: str) -> int:
    i = mujoco.mj_name2id(model, obj, name)
    if i < 0:
        raise ValueError(f"the scene lacks the {what} named '{name}'")
    return i


def _axis_quat(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    s = math.sin(angle_rad / 2)
    return np.array([math.cos(angle_rad / 2), s * axis[0], s * axis[1], s * axis[2]])


def _rotations(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) about a unit axis (Rodrigues)."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    s, c = np.sin(angles)[:, None, None], np.cos(angles)[:, None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


class ArmView:
    """The arm's scene prepared for rendering, on a private copy of ``model``.

    Args:
        model: the compiled scene; it is copied, never changed.
        payload_rgba: colour of the payload sphere when the payload is not zero (default: the
            model's, or :data:`DEFAULT_PAYLOAD_RGBA` when the model has it hidden).

    Attributes:
        model: the copy that is rendered (its ``side`` camera is moved by :meth:`frame`).
        camera_id: id of the ``side`` camera.
        hinge_m: world position of the hinge (m); axis: the hinge axis (world, unit).
        tip_distance_m: hinge to payload centre (m); payload_radius_m: payload sphere radius.
        sweep_radius_m: radius of the smallest hinge-centred circle that holds every moving
            geom at every angle (m).
    """

    def __init__(self, model: mujoco.MjModel,
                 payload_rgba: Sequence[float] | None = None) -> None:
        m = self.model = copy.deepcopy(model)
        obj = mujoco.mjtObj
        joint = _name2id(m, obj.mjOBJ_JOINT, JOINT, "joint")
        ghost = _name2id(m, obj.mjOBJ_BODY, GHOST, "ghost mocap body")
        payload = _name2id(m, obj.mjOBJ_BODY, PAYLOAD, "payload body")
        self.payload_geom = _name2id(m, obj.mjOBJ_GEOM, PAYLOAD_GEOM, "payload geom")
        self.camera_id = _name2id(m, obj.mjOBJ_CAMERA, CAMERA, "camera")
        self.mocap = int(m.body_mocapid[ghost])
        if self.mocap < 0:
            raise ValueError(f"the body '{GHOST}' must be a mocap body")
        self.qadr = int(m.jnt_qposadr[joint])
        rgba = np.array(m.geom_rgba[self.payload_geom])
        if payload_rgba is not None:
            rgba = np.asarray(payload_rgba, dtype=float)
        elif rgba[3] == 0:
            rgba = np.array(DEFAULT_PAYLOAD_RGBA)
        self._rgba = {True: rgba, False: np.zeros(4)}
        self._ghost_quat0 = np.array(m.body_quat[ghost])

        d = self._data0 = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        self.hinge_m = np.array(d.xanchor[joint])
        self.axis = np.array(d.xaxis[joint]) / np.linalg.norm(d.xaxis[joint])
        self.tip_distance_m = float(np.linalg.norm(d.xpos[payload] - self.hinge_m))
        self.payload_radius_m = float(m.geom_size[self.payload_geom, 0])

        # Bounding spheres of the moving geoms at angle 0, each with its centre of rotation.
        link_body = int(m.jnt_bodyid[joint])
        centres, radii, pivots = [], [], []
        for g in range(m.ngeom):
            b = int(m.geom_bodyid[g])
            if b == ghost:
                pivot = np.array(d.xpos[ghost])
            elif self._in_subtree(b, link_body):
                pivot = self.hinge_m
            else:
                continue
            for c, r in self._geom_spheres(g):
                centres.append(c)
                radii.append(r)
                pivots.append(pivot)
        self._centres, self._radii = np.array(centres), np.array(radii)
        self._pivots = np.array(pivots)
        angles = np.linspace(-np.pi, np.pi, 721)
        rel = (self._centres - self._pivots)[None, :, :] @ _rotations(self.axis, angles).transpose(
            0, 2, 1)
        self._swept = rel + self._pivots[None]  # (angles, spheres, 3) sphere centres
        reach = np.linalg.norm(self._swept - self.hinge_m, axis=2) + self._radii
        self.sweep_radius_m = float(reach.max())
        self._lower_floors()

    def _in_subtree(self, body: int, root: int) -> bool:
        while body > 0:
            if body == root:
                return True
            body = int(self.model.body_parentid[body])
        return root == 0

    def _geom_spheres(self, g: int) -> list[tuple[np.ndarray, float]]:
        """Spheres that together hold geom g: a capsule's or cylinder's two end spheres,
        a sphere itself, anything else its bounding sphere."""
        m, d = self.model, self._data0
        pos, size = np.array(d.geom_xpos[g]), m.geom_size[g]
        gt = mujoco.mjtGeom
        if m.geom_type[g] in (gt.mjGEOM_CAPSULE, gt.mjGEOM_CYLINDER):
            half = d.geom_xmat[g].reshape(3, 3)[:, 2] * size[1]
            return [(pos - half, float(size[0])), (pos + half, float(size[0]))]
        if m.geom_type[g] == gt.mjGEOM_SPHERE:
            return [(pos, float(size[0]))]
        return [(pos, float(m.geom_rbound[g]))]

    def _lower_floors(self) -> None:
        """Lower any upward-facing plane of the world that cuts the sweep (it would hide it)."""
        m, d = self.model, self._data0
        lowest = float((self._swept[..., 2] - self._radii).min())
        clearance = MARGIN_FRACTION * self.sweep_radius_m
        for g in range(m.ngeom):
            if (m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE and m.geom_bodyid[g] == 0
                    and d.geom_xmat[g][8] > 0.999 and d.geom_xpos[g][2] > lowest - clearance):
                m.geom_pos[g][2] -= d.geom_xpos[g][2] - (lowest - clearance)
                m.geom_sameframe[g] = 0  # else the kinematics ignores geom_pos

    # -- framing -------------------------------------------------------------------------
    def _extents(self, pos: np.ndarray, rot: np.ndarray, inflate: float) -> np.ndarray:
        """Image-plane extents (tan units) [xmin, xmax, ymin, ymax] of the swept spheres seen
        from a camera at pos with axes rot (columns: right, up, back)."""
        p = (self._swept - pos) @ rot  # camera coordinates; the camera looks along -z
        x, y, z = p[..., 0], p[..., 1], -p[..., 2]
        r = self._radii[None] + inflate
        if np.any(z <= r):
            return np.array([-np.inf, np.inf, -np.inf, np.inf])
        out = []
        for lateral in (x, y):
            centre = np.arctan2(lateral, z)
            half = np.arcsin(r / np.hypot(lateral, z))
            out += [np.tan(centre - half).min(), np.tan(centre + half).max()]
        return np.array(out)

    def frame(self, width: int, height: int, top_px: int = 0) -> None:
        """Place the camera so the whole sweep fits a ``width`` x ``height`` frame below a
        band of ``top_px`` rows, centred in what is left, with the margin."""
        m, d = self.model, self._data0
        rot = d.cam_xmat[self.camera_id].reshape(3, 3)
        ty = math.tan(math.radians(m.cam_fovy[self.camera_id]) / 2)
        tx = ty * width / height
        y_top = ty * (1 - 2 * top_px / height)
        box = np.array([-tx, tx, -ty, y_top])
        target = np.array([0.0, (y_top - ty) / 2])
        inflate = MARGIN_FRACTION * self.sweep_radius_m
        forward = -rot[:, 2]

        def place(dist: float) -> tuple[np.ndarray, bool]:
            shift = np.zeros(2)  # camera offset along its right and up axes (m)
            for _ in range(20):
                pos = self.hinge_m - forward * dist + rot[:, :2] @ shift
                e = self._extents(pos, rot, inflate)
                if not np.all(np.isfinite(e)):
                    return pos, False  # the camera is inside the sweep
                error = target - np.array([e[0] + e[1], e[2] + e[3]]) / 2
                if np.all(np.abs(error) < 1e-4 * ty):
                    break
                shift -= error * dist  # moving the camera by s moves the image by -s/dist
            return pos, bool(e[0] >= box[0] and e[1] <= box[1] and e[2] >= box[2]
                             and e[3] <= box[3])

        if not 0 <= top_px < height:
            raise ValueError(f"the text band ({top_px} rows) leaves no room in {height} rows")
        g = m.vis.global_  # the off-screen buffer must hold the frame
        g.offwidth, g.offheight = max(g.offwidth, width), max(g.offheight, height)
        near, far = self.sweep_radius_m, 2 * self.sweep_radius_m
        while not place(far)[1]:
            near, far = far, 2 * far
        for _ in range(40):
            mid = (near + far) / 2
            near, far = (near, mid) if place(mid)[1] else (mid, far)
        pos = place(far)[0]
        body = int(m.cam_bodyid[self.camera_id])
        m.cam_pos[self.camera_id] = d.xmat[body].reshape(3, 3).T @ (pos - d.xpos[body])

    # -- posing --------------------------------------------------------------------------
    def pose(self, data: mujoco.MjData, angle_rad: float, reference_rad: float,
             payload_kg: float) -> None:
        """Set the arm angle, the ghost to the reference and the payload's visibility, then
        compute the kinematics and the camera pose."""
        m = self.model
        data.qpos[self.qadr] = angle_rad
        mujoco.mju_mulQuat(data.mocap_quat[self.mocap], _axis_quat(self.axis, reference_rad),
                           self._ghost_quat0)
        m.geom_rgba[self.payload_geom] = self._rgba[bool(payload_kg > 0)]
        mujoco.mj_kinematics(m, data)
        mujoco.mj_camlight(m, data)


# -- text and the live plot --------------------------------------------------------------------
@lru_cache(maxsize=8)
def _font(px: int):
    """Pillow's bundled scalable font (Pillow >= 10.1 with FreeType, as its wheels are)."""
    from PIL import ImageFont

    return ImageFont.load_default(size=px)


def _darken(region: np.ndarray) -> None:
    """The translucent box: 35 % of the scene shows through."""
    region[:] = (region.astype(np.uint16) * 90 >> 8).astype(np.uint8)


class GlyphPainter:
    """Text blitted from a cache of glyph masks rendered once by Pillow: about ten times
    faster per frame than drawing the strings with Pillow (no kerning, which the digits and
    short labels here do not need)."""

    def __init__(self, px: int) -> None:
        self.font = _font(px)
        ascent, descent = self.font.getmetrics()
        self.height = ascent + descent
        self._glyphs: dict[str, tuple[np.ndarray, float]] = {}
        self._strings: dict[tuple[str, bool], np.ndarray] = {}

    def _glyph(self, ch: str) -> tuple[np.ndarray, float]:
        if ch not in self._glyphs:
            from PIL import Image, ImageDraw

            advance = self.font.getlength(ch)
            img = Image.new("L", (math.ceil(advance) + 2, self.height))
            ImageDraw.Draw(img).text((0, 0), ch, font=self.font, fill=255, anchor="la")
            self._glyphs[ch] = (np.asarray(img), advance)
        return self._glyphs[ch]

    def mask(self, text: str, bold: bool = False) -> np.ndarray:
        """Coverage (0-255) of ``text``, shape (self.height, width)."""
        key = (text, bold)
        if key not in self._strings:
            glyphs = [self._glyph(ch) for ch in text]
            x = np.concatenate([[0.0], np.cumsum([adv for _, adv in glyphs])])
            out = np.zeros((self.height, math.ceil(x[-1]) + 3), np.uint8)
            for (g, _), x0 in zip(glyphs, np.round(x[:-1]).astype(int), strict=True):
                np.maximum(out[:, x0:x0 + g.shape[1]], g, out=out[:, x0:x0 + g.shape[1]])
            if bold:
                out[:, 1:] = np.maximum(out[:, 1:], out[:, :-1])
            if len(self._strings) > 4096:  # times and values rarely repeat: keep it bounded
                self._strings.clear()
            self._strings[key] = out
        return self._strings[key]

    def width(self, text: str) -> float:
        return sum(self._glyph(ch)[1] for ch in text)

    def paint(self, image: np.ndarray, x: float, y: int, text: str, colour, right: bool = False,
              bold: bool = False) -> None:
        """Blend ``text`` in ``colour`` into image (h, w, 3) in place, its top-left corner (or
        top-right with ``right``) at (x, y); clipped to the image."""
        m = self.mask(text, bold)
        x0 = round(x - self.width(text)) if right else round(x)
        h, w = image.shape[:2]
        xa, xb, ya, yb = max(0, x0), min(w, x0 + m.shape[1]), max(0, y), min(h, y + m.shape[0])
        if xa >= xb or ya >= yb:
            return
        a = m[ya - y:yb - y, xa - x0:xb - x0, None].astype(np.uint16)
        region = image[ya:yb, xa:xb]
        c = np.asarray(colour, np.uint16)
        region[:] = ((region * (255 - a) + c * a + 127) // 255).astype(np.uint8)


class TextOverlay:
    """The text band on top of a view: label and time, then the four values in as many
    columns as the width allows.

    Args:
        width: frame width (px).
        height: rows the band may take at most (the view's height).
        font_px: text size; default: height / 34 (14 px at 480 rows).
    """

    FIELDS = (("reference", GREEN, "{:+.3f} rad"), ("angle", ORANGE, "{:+.3f} rad"),
              ("payload", BLUE, "{:.2f} kg"), ("voltage", WHITE, "{:+.2f} V"))

    def __init__(self, width: int, height: int, font_px: int | None = None) -> None:
        self.width = width
        px = font_px or max(9, round(height / 34))
        self.text = GlyphPainter(px)
        self.pad = max(3, px // 3)
        self.line = round(px * 1.3)
        label_w = max(self.text.width(name) for name, _, _ in self.FIELDS)
        value_w = max(self.text.width(fmt.format(-88.888)) for _, _, fmt in self.FIELDS)
        gap = px // 2
        col_w = label_w + gap + value_w + 2 * gap
        self.columns = max(1, min(4, int((width - 2 * self.pad + 2 * gap) // col_w)))
        if self.columns == 3:
            self.columns = 2  # two rows of two rather than three and one
        self.col_w = (width - 2 * self.pad) / self.columns
        self.value_dx = min(self.col_w - 2 * gap, label_w + gap + value_w)
        rows = math.ceil(len(self.FIELDS) / self.columns)
        self.height = min(height, 2 * self.pad + self.line * (1 + rows))

    def draw(self, frame: np.ndarray, label: str, t_s: float, values: Sequence[float]) -> None:
        """Draw onto the top ``self.height`` rows of frame (height, width, 3), in place."""
        band = frame[: self.height]
        _darken(band)
        paint, pad, line = self.text.paint, self.pad, self.line
        paint(band, pad, pad, label, WHITE, bold=True)
        paint(band, self.width - pad, pad, f"t = {t_s:.2f} s", WHITE, right=True)
        for i, ((name, colour, fmt), v) in enumerate(zip(self.FIELDS, values, strict=True)):
            row, col = divmod(i, self.columns)
            x, y = pad + col * self.col_w, pad + line * (1 + row)
            paint(band, x, y, name, GREY)
            paint(band, x + self.value_dx, y, fmt.format(v), colour, right=True)


class LivePlot:
    """A strip with the angle and the reference over the last ``window_s`` seconds, the
    newest sample at the right edge; the vertical scale is fixed for the whole video."""

    def __init__(self, track: ArmTrack, width: int, height: int,
                 window_s: float = PLOT_WINDOW_S) -> None:
        from PIL import Image, ImageDraw

        self.track, self.window_s = track, window_s
        self.height, self.width = height, width
        lo = min(track.angle_rad.min(), track.reference_rad.min())
        hi = max(track.angle_rad.max(), track.reference_rad.max())
        span = max(0.1, 1.2 * (hi - lo))
        self.lo, self.hi = (lo + hi - span) / 2, (lo + hi + span) / 2
        px = max(8, round(height / 8))
        font = _font(px)
        self.left = int(font.getlength("+8.88")) + 6
        legend = round(px * 1.3) if height >= 4 * px else 0  # a legend line on top, if room
        self.top, self.bottom = 3 + legend, height - 3
        bg = np.full((height, width, 3), (28, 30, 36), np.uint8)
        if self.lo < 0 < self.hi:
            bg[self._row(np.array([0.0]))[0], self.left:] = (60, 62, 70)
        img = Image.fromarray(bg)
        draw = ImageDraw.Draw(img)
        draw.line([(self.left - 1, self.top), (self.left - 1, self.bottom)], fill=(90, 90, 100))
        draw.text((self.left - 4, self.top), f"{self.hi:+.2f}", font=font, fill=GREY, anchor="rm")
        draw.text((self.left - 4, self.bottom), f"{self.lo:+.2f}", font=font, fill=GREY,
                  anchor="rd")
        draw.text((self.left - 4, (self.top + self.bottom) / 2), "rad", font=font, fill=GREY,
                  anchor="rm")
        x = self.left + 6
        for text, colour in ((f"last {window_s:g} s:", GREY), ("reference", GREEN),
                             ("angle", ORANGE)) if legend else ():
            draw.text((x, 2), text, font=font, fill=colour)
            x += font.getlength(text) + px // 2
        self.background = np.asarray(img).copy()
        n = width - self.left
        self._dt = window_s / n
        self._offsets = (np.arange(n) + 1 - n) * self._dt  # newest column at the right edge

    def _row(self, y: np.ndarray) -> np.ndarray:
        frac = (self.hi - y) / (self.hi - self.lo)
        return np.clip(np.round(self.top + frac * (self.bottom - self.top)), self.top,
                       self.bottom).astype(int)

    def draw(self, out: np.ndarray, t_s: float) -> None:
        """Draw the strip for time t into ``out`` (height, width, 3), in place."""
        out[:] = self.background
        tr = self.track
        times = t_s + self._offsets
        valid = times >= tr.time_s[0]
        rows = np.arange(self.height)[:, None]
        for series, colour in ((tr.reference_rad, GREEN), (tr.angle_rad, ORANGE)):
            r = self._row(np.interp(times, tr.time_s, series))
            prev = np.concatenate([r[:1], r[:-1]])
            lo, hi = np.minimum(r, prev), np.maximum(r, prev)
            mask = (rows >= lo - 1) & (rows <= hi) & valid
            out[:, self.left:][mask] = colour


# -- frames ------------------------------------------------------------------------------------
def _layout(height: int, live_plot: bool) -> tuple[int, int]:
    """Rows of the 3-D view and of the live plot strip."""
    strip = max(24, round(0.2 * height)) if live_plot else 0
    if height - strip < 16:
        raise ValueError(f"a {height}-px frame is too short for the live plot")
    return height - strip, strip


def render_track_frames(model: mujoco.MjModel, track: ArmTrack, fps: float = 30.0,
                        width: int = 640, height: int = 480, *, overlay: bool = True,
                        live_plot: bool = False) -> Iterator[np.ndarray]:
    """Yield RGB frames (height, width, 3) of the arm replaying ``track``.

    Args:
        model: compiled scene with the named joint, ghost, payload and camera (not changed).
        track: the run to replay; one frame per 1/fps s, from the nearest row.
        fps, width, height: frame rate and frame size (px).
        overlay: draw the text band (label, time, reference, angle, payload, voltage).
        live_plot: add a strip under the view with the last :data:`PLOT_WINDOW_S` s of
            angle and reference (the 3-D view gets the rest of the height).
    """
    view_h, strip_h = _layout(height, live_plot)
    text = TextOverlay(width, view_h, font_px=max(9, round(height / 34))) if overlay else None
    plot = LivePlot(track, width, strip_h) if live_plot else None
    view = ArmView(model)
    # The arm is framed below the text band, unless the band would take over half the view
    # (thumbnail sizes), where the text is drawn over the scene instead.
    view.frame(width, view_h, top_px=text.height if text and 2 * text.height <= view_h else 0)
    data = mujoco.MjData(view.model)
    renderer = mujoco.Renderer(view.model, height=view_h, width=width)
    tr = track
    try:
        for k in frame_indices(tr.time_s, fps):
            frame = np.empty((height, width, 3), np.uint8)
            view.pose(data, tr.angle_rad[k], tr.reference_rad[k], tr.payload_kg[k])
            renderer.update_scene(data, camera=view.camera_id)
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            renderer.render(out=frame[:view_h])
            if text:
                text.draw(frame, tr.label, tr.time_s[k], (tr.reference_rad[k], tr.angle_rad[k],
                                                          tr.payload_kg[k], tr.voltage_v[k]))
            if plot:
                plot.draw(frame[view_h:], tr.time_s[k])
            yield frame
    finally:
        renderer.close()


def side_by_side(*streams: Iterable[np.ndarray], divider_px: int = 0) -> Iterator[np.ndarray]:
    """Join frame streams horizontally (for comparing controllers), yielding one joined frame
    per step of the streams; ``divider_px`` darkens that many columns at each panel's left
    edge (after the first) to separate the panels."""
    for frames in zip(*streams, strict=True):
        for f in frames[1:]:
            f[:, :divider_px] = (20, 20, 24)
        yield np.concatenate(frames, axis=1)


def render_side_by_side_frames(panels: Sequence[tuple[mujoco.MjModel, ArmTrack]],
                               fps: float = 30.0, width: int = 640, height: int = 480, *,
                               overlay: bool = True, live_plot: bool = False
                               ) -> Iterator[np.ndarray]:
    """Yield frames of several runs side by side, left to right, each panel
    ``max(16, width // len(panels))`` px wide and framed for its own aspect ratio.

    Args:
        panels: (model, track) per run; the tracks' labels name the panels.
        fps, width, height, overlay, live_plot: as for :func:`render_track_frames`.
    """
    if not panels:
        raise ValueError("side by side needs at least one panel")
    w = max(16, width // len(panels))
    streams = [render_track_frames(m, tr, fps, w, height, overlay=overlay, live_plot=live_plot)
               for m, tr in panels]
    return side_by_side(*streams, divider_px=2)


# -- files -------------------------------------------------------------------------------------
def write_mp4(frames, path: Path | str, fps: float = 30.0) -> int:
    """Encode frames to an H.264 MP4, atomically (temp file, then rename). Returns the count."""
    import imageio.v2 as imageio

    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".mp4")
    os.close(fd)
    n = 0
    try:
        with imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7,
                                macro_block_size=1, ffmpeg_log_level="error") as writer:
            for frame in frames:
                writer.append_data(frame)
                n += 1
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return n


def render_track_video(model: mujoco.MjModel, track: ArmTrack, path: Path | str,
                       fps: float = 30.0, width: int = 640, height: int = 480, *,
                       overlay: bool = True, live_plot: bool = False) -> int:
    """Render ``track`` to an MP4 at ``path`` (see :func:`render_track_frames`); returns the
    number of frames."""
    frames = render_track_frames(model, track, fps, width, height, overlay=overlay,
                                 live_plot=live_plot)
    return write_mp4(frames, path, fps)


def render_side_by_side_video(panels: Sequence[tuple[mujoco.MjModel, ArmTrack]],
                              path: Path | str, fps: float = 30.0, width: int = 640,
                              height: int = 480, *, overlay: bool = True,
                              live_plot: bool = False) -> int:
    """Render runs side by side to an MP4 (see :func:`render_side_by_side_frames`); returns
    the number of frames."""
    frames = render_side_by_side_frames(panels, fps, width, height, overlay=overlay,
                                        live_plot=live_plot)
    return write_mp4(frames, path, fps)


# -- wrappers for callers that hold a Plant and its Trajectory --------------------------------
def render_frames(sim: Plant, traj: Trajectory, fps: float = 30.0, width: int = 640,
                  height: int = 480, *, label: str = "", overlay: bool = True,
                  live_plot: bool = False) -> Iterator[np.ndarray]:
    """Yield RGB frames (height, width, 3) of ``sim``'s arm replaying ``traj``."""
    return render_track_frames(sim.model, ArmTrack.from_trajectory(traj, label), fps, width,
                               height, overlay=overlay, live_plot=live_plot)


def render_video(sim: Plant, traj: Trajectory, path: Path | str, fps: float = 30.0,
                 width: int = 640, height: int = 480, *, label: str = "", overlay: bool = True,
                 live_plot: bool = False) -> int:
    """Render ``traj`` to an MP4 at ``path``; returns the number of frames."""
    return render_track_video(sim.model, ArmTrack.from_trajectory(traj, label), path, fps,
                              width, height, overlay=overlay, live_plot=live_plot)
