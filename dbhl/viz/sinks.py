"""Where `dbhl play` shows world 0: an offscreen renderer writing an mp4, or MuJoCo's passive
viewer. Both take the world's MjData (already forwarded) and the overlay markers."""

from __future__ import annotations

import contextlib
import threading
import warnings
from pathlib import Path

import mujoco
import numpy as np

from dbhl.errors import DbhlError
from dbhl.viz.camera import DEFAULT_VIEW, FollowView, follow, follow_camera
from dbhl.viz.gl import backend_in_effect, check_window_system, offscreen_hint
from dbhl.viz.overlay import Markers, add_markers
from dbhl.viz.video import VideoWriter


def make_renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    """An offscreen renderer (the model's offscreen buffer grown to fit), or a one-line error."""
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    try:
        with warnings.catch_warnings():  # GLFW warns before it fails; the error says it all
            warnings.simplefilter("ignore")
            return mujoco.Renderer(model, height, width, max_geom=model.ngeom + 1000)
    except Exception as err:  # mujoco.FatalError, ImportError, RuntimeError from the GL layer
        first = (str(err).strip().splitlines() or [type(err).__name__])[0]
        raise DbhlError(f"offscreen rendering (MUJOCO_GL={backend_in_effect()}) failed: {first}; "
                        f"{offscreen_hint()}") from None


def render_frame(renderer: mujoco.Renderer, data: mujoco.MjData, cam: mujoco.MjvCamera,
                 markers: Markers | None) -> np.ndarray:
    renderer.update_scene(data, cam)
    if markers is not None:
        add_markers(renderer.scene, markers)
    return renderer.render()


class VideoSink:
    """Renders every shown state to an mp4 at `fps`."""

    def __init__(self, model: mujoco.MjModel, path: Path, *, fps: float, width: int,
                 height: int, pelvis_id: int, view: FollowView = DEFAULT_VIEW) -> None:
        self.renderer = make_renderer(model, width, height)
        self.writer = VideoWriter(path, fps)
        self.cam, self.view, self.pelvis_id = follow_camera(view), view, pelvis_id

    @property
    def frames(self) -> int:
        return self.writer.frames

    def is_open(self) -> bool:
        return True

    def lock(self) -> contextlib.AbstractContextManager:
        return contextlib.nullcontext()

    def show(self, data: mujoco.MjData, markers: Markers | None) -> None:
        follow(self.cam, data.xpos[self.pelvis_id], self.view)
        self.writer.append(render_frame(self.renderer, data, self.cam, markers))

    def close(self) -> None:
        self.writer.close()
        self.renderer.close()


class ViewerSink:
    """MuJoCo's passive viewer on `data`; the caller writes `data` inside `lock()`."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, *, pelvis_id: int) -> None:
        import mujoco.viewer

        check_window_system()
        self.frames = 0
        before = set(threading.enumerate())
        try:
            self.viewer = mujoco.viewer.launch_passive(model, data)
        except Exception as err:  # no usable display / GLFW
            raise DbhlError(f"could not open the viewer ({err}); pass --video OUT.mp4") from None
        # the viewer's render thread (a daemon): joined on close, so that the process does not
        # exit while it is still tearing down its window
        self._threads = [t for t in threading.enumerate() if t not in before]
        with self.viewer.lock():
            self.viewer.cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
            self.viewer.cam.trackbodyid = pelvis_id
            view = DEFAULT_VIEW
            self.viewer.cam.distance, self.viewer.cam.azimuth = view.distance, view.azimuth
            self.viewer.cam.elevation = view.elevation

    def lock(self) -> contextlib.AbstractContextManager:
        return self.viewer.lock()

    def is_open(self) -> bool:
        return self.viewer.is_running()

    def show(self, data: mujoco.MjData, markers: Markers | None) -> None:
        with self.viewer.lock():
            scn = self.viewer.user_scn
            scn.ngeom = 0
            if markers is not None:
                add_markers(scn, markers)
        self.viewer.sync()
        self.frames += 1

    def close(self) -> None:
        self.viewer.close()
        for thread in self._threads:
            thread.join(timeout=10.0)
