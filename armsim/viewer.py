"""A run shown in MuJoCo's interactive viewer (``mujoco.viewer.launch_passive``): the recorded
trajectory replayed at real speed, the arm at its angle and the ghost link at the reference,
in a window you can rotate and zoom. Needs a display; :func:`display_problem` says why there
is none before any work is done (MuJoCo itself ends the process when its window cannot open).
"""

from __future__ import annotations

import os
import sys
import time
import warnings

VIEWER_FPS = 60.0


def display_problem() -> str | None:
    """Why the viewer cannot open here (no display, no GLFW, macOS without ``mjpython``), or
    None when it can."""
    if sys.platform == "darwin":
        if "mjpython" not in os.path.basename(sys.executable) and not os.environ.get(
                "MJPYTHON_BIN"):
            return "on macOS MuJoCo's viewer runs only under mjpython (mjpython -m armsim ...)"
    elif not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "no display here (DISPLAY is not set); run it on a desktop, or drop --viewer " \
               "and watch the MP4"
    try:
        import glfw

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ok = glfw.init()
        if not ok:
            return f"the display {os.environ.get('DISPLAY', '')} cannot be opened (GLFW " \
                   f"failed to start)"
        glfw.terminate()
        import mujoco.viewer  # noqa: F401
    except Exception as exc:  # noqa: BLE001 - any reason the viewer cannot load, on one line
        return f"MuJoCo's viewer cannot load ({type(exc).__name__}: {exc})"
    return None


def show(model, trajectory, launch=None, clock=time.perf_counter, sleep=time.sleep) -> int:
    """Replay a one-arm ``trajectory`` in the viewer at real speed until it ends or the
    window is closed; the number of frames shown. ``launch``: the viewer's
    ``launch_passive`` (another one in tests)."""
    from armsim.render import ArmView, frame_indices

    if launch is None:
        import mujoco.viewer

        launch = mujoco.viewer.launch_passive
    import mujoco

    view = ArmView(model)
    data = mujoco.MjData(view.model)
    t = trajectory.time_s
    shown = 0
    with launch(view.model, data) as viewer:
        start = clock()
        for k in frame_indices(t, VIEWER_FPS):
            if not viewer.is_running():
                break
            with viewer.lock():
                view.pose(data, float(trajectory.angle_rad[k]),
                          float(trajectory.reference_rad[k]), float(trajectory.payload_kg[k]))
            viewer.sync()
            shown += 1
            wait = float(t[k] - t[0]) - (clock() - start)
            if wait > 0:
                sleep(wait)
    return shown


__all__ = ["display_problem", "show"]
