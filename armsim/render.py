"""Off-screen rendering of recorded trajectories to MP4 (no display needed).

Frames are rendered after the run, by replaying the recorded angle, reference (ghost) and
payload at the video's frame times, so rendering never slows or perturbs the physics.
Shadows and multisampling are off (see arm_models/scene.xml): about 80 frames/s at 640x480
in software GL instead of about 11.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from pathlib import Path

import mujoco
import numpy as np

from armsim.errors import OutputError, cut
from armsim.io import publish, signals_deferred, temp_path, write_failed
from armsim.model import CAMERA
from armsim.plant import Plant
from armsim.trajectory import Trajectory


def frame_indices(t: np.ndarray, fps: float) -> np.ndarray:
    """Trajectory rows nearest to each frame time 0, 1/fps, ... within the run."""
    duration = t[-1] - t[0] + (t[1] - t[0] if len(t) > 1 else 0.0)
    n_frames = max(1, int(np.floor(duration * fps + 1e-9)))
    times = t[0] + np.arange(n_frames) / fps
    return np.clip(np.searchsorted(t, times - 1e-12), 0, len(t) - 1)


def render_frames(sim: Plant, traj: Trajectory, fps: float = 30.0, width: int = 640,
                  height: int = 480):
    """Yield RGB frames (height, width, 3) of the arm replaying ``traj``."""
    model, data = sim.model, mujoco.MjData(sim.model)
    saved_payload = sim.payload_kg
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA)
    renderer = mujoco.Renderer(model, height=height, width=width)
    try:
        last_payload = None
        for k in frame_indices(traj.time_s, fps):
            p = float(traj.payload_kg[k])
            if p != last_payload:
                sim.set_payload(p)  # shows or hides the payload sphere
                last_payload = p
            data.qpos[sim._qadr] = traj.angle_rad[k]
            r = traj.reference_rad[k]
            data.mocap_quat[sim._ghost_mocap] = (np.cos(r / 2), 0.0, np.sin(r / 2), 0.0)
            mujoco.mj_kinematics(model, data)
            mujoco.mj_camlight(model, data)  # camera and light poses
            renderer.update_scene(data, camera=cam)
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            yield renderer.render()
    finally:
        renderer.close()
        sim.set_payload(saved_payload)


def write_mp4(frames, path: Path | str, fps: float = 30.0) -> int:
    """Encode frames to an H.264 MP4, atomically, and check it: the temporary file is decoded
    and its frames counted before it takes its final name. Returns the count.

    Raises:
        OutputError: the encoder failed (a full disk, a file-size limit) or the file does not
            decode to the frames given; no file is left at ``path`` or beside it.
    """
    import imageio.v2 as imageio

    path = Path(path)
    tmp = None
    n = 0
    try:
        with signals_deferred():
            tmp, fd = temp_path(path, suffix=".mp4")
            os.close(fd)
        # "fatal": a failure is reported once, by the check below, not by ffmpeg as well
        writer = imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7,
                                    macro_block_size=1, ffmpeg_log_level="fatal")
        finished = False
        shape = None
        try:
            for frame in _rendered(frames, path):
                shape = np.shape(frame)
                try:
                    if n == 0:  # starts ffmpeg: no signal between its start and its cleanup,
                        with signals_deferred():  # or it would write the file after it went
                            writer.append_data(frame)
                    else:
                        writer.append_data(frame)
                except OSError as exc:  # ffmpeg stopped: a full disk, a file-size limit
                    raise _mp4_failed(path, f"the encoder stopped after {n} frames", exc
                                      ) from None
                n += 1
            finished = True
        finally:
            try:
                writer.close()
            except (OSError, RuntimeError) as exc:
                if finished:  # else the error on its way out says more
                    raise _mp4_failed(path, "the encoder did not finish", exc) from None
        _check_mp4(tmp, path, n, shape)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        publish(tmp, path)
        tmp = None
    except OSError as exc:
        raise write_failed(path, exc) from None
    finally:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
    return n


def _rendered(frames, path: Path):
    """The frames; a MuJoCo rendering failure (no OpenGL context) becomes an OutputError."""
    it = iter(frames)
    while True:
        try:
            frame = next(it)
        except StopIteration:
            return
        except mujoco.FatalError as exc:
            raise _mp4_failed(path, "rendering failed (check MUJOCO_GL)", exc) from None
        yield frame


def _mp4_failed(path: Path, what: str, exc: BaseException | None = None) -> OutputError:
    text = str(exc or "").strip()
    detail = ""
    if "moov atom" in text:
        detail = " (no moov atom: the encoder did not finish the file)"
    elif text:
        detail = f" ({cut(text.splitlines()[0], 120)})"
    return OutputError(f"cannot write {cut(path)}: {what}{detail}; no video was kept")


def _check_mp4(tmp: Path, path: Path, n_frames: int, shape) -> None:
    """The encoded file decodes to ``n_frames`` frames of ``shape``, else OutputError."""
    import imageio.v2 as imageio

    if n_frames == 0:
        raise _mp4_failed(path, "no frames to encode")
    count = 0
    try:
        with imageio.get_reader(tmp, format="FFMPEG") as reader:
            for frame in reader:
                if frame.shape != tuple(shape):
                    raise _mp4_failed(path, f"frame {count} decodes as {frame.shape}, "
                                            f"expected {tuple(shape)}")
                count += 1
    except OutputError:
        raise
    except Exception as exc:  # noqa: BLE001 - any failure to decode: the file is broken
        raise _mp4_failed(path, "the encoded file does not decode (incomplete?)", exc
                          ) from None
    if count != n_frames:
        raise _mp4_failed(path, f"the encoded file holds {count} of {n_frames} frames")


def side_by_side(*streams: Iterable[np.ndarray]) -> Iterator[np.ndarray]:
    """Join frame streams horizontally (for comparing controllers)."""
    for frames in zip(*streams, strict=True):
        yield np.concatenate(frames, axis=1)


def render_video(sim: Plant, traj: Trajectory, path: Path | str, fps: float = 30.0,
                 width: int = 640, height: int = 480) -> int:
    """Render ``traj`` to an MP4 at ``path``; returns the number of frames."""
    return write_mp4(render_frames(sim, traj, fps, width, height), path, fps)
