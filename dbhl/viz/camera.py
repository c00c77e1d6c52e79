"""A free camera behind and to the side of the robot whose look-at point follows the pelvis."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class FollowView:
    """Camera placement relative to the pelvis (MuJoCo's azimuth/elevation in degrees: azimuth 0
    looks along +x, the walking direction; negative elevation looks down)."""

    distance: float = 3.2
    azimuth: float = 35.0  # behind, on the robot's right
    elevation: float = -18.0
    lookat_drop: float = 0.3  # aim this far below the pelvis: the whole body is in frame


DEFAULT_VIEW = FollowView()


def follow_camera(view: FollowView = DEFAULT_VIEW) -> mujoco.MjvCamera:
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance, cam.azimuth, cam.elevation = view.distance, view.azimuth, view.elevation
    return cam


def follow(cam: mujoco.MjvCamera, pelvis: np.ndarray, view: FollowView = DEFAULT_VIEW) -> None:
    """Point the camera at the pelvis (world position, m)."""
    cam.lookat[:] = np.asarray(pelvis, dtype=np.float64) - (0.0, 0.0, view.lookat_drop)
