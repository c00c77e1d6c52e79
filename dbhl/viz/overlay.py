"""The ZMP overlay: support centre p_csp (green), ZMP on the zero-moment line (red), the ZML
itself (yellow), appended as decor geoms to an MjvScene (a Renderer's scene or a viewer's
user_scn) after the model's geoms are in it."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import torch

from dbhl.task import zmp as zmp_lib

GREEN = (0.1, 0.9, 0.2, 1.0)
RED = (0.95, 0.1, 0.1, 1.0)
YELLOW = (1.0, 0.85, 0.0, 0.8)
SPHERE_RADIUS = 0.045
LINE_RADIUS = 0.012
ZML_HEIGHT = 1.5  # m above the ground under p_csp: the ZML's top end


@dataclass(frozen=True)
class Markers:
    """One world's overlay points (world frame, m); zmp and zml are None without support."""

    p_csp: np.ndarray  # (3,)
    zmp: np.ndarray | None = None  # (3,) ZML point at p_csp's height
    zml: tuple[np.ndarray, np.ndarray] | None = None  # ZML points at the ground and 1.5 m up


def zmp_markers(env, world: int = 0) -> Markers:
    """Markers of `world` after `env.step`: p_csp and the ZMP from `env.extras["zmp"]`, the ZML
    from the ground wrench of `env.state` (drawn only where the ZMP is defined)."""
    p_csp = _np(env.extras["zmp"]["p_csp"][world])
    if not bool(env.extras["zmp"]["valid"][world]):
        return Markers(p_csp=p_csp)
    force, torque = zmp_lib.ground_wrench(env.state.foot_contacts[world:world + 1])
    xy = torch.as_tensor(p_csp[None, :2], dtype=force.dtype, device=force.device)
    ground = env.queries.height(xy.to(env.device, env.dtype)).to(force.dtype)
    low = zmp_lib.zmp_from_wrench(ground, force, torque)[0]
    high = zmp_lib.zmp_from_wrench(ground + ZML_HEIGHT, force, torque)[0]
    return Markers(p_csp=p_csp, zmp=_np(env.extras["zmp"]["point"][world]),
                   zml=(_np(low), _np(high)))


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().to("cpu", torch.float64).numpy().copy()


def add_markers(scene: mujoco.MjvScene, markers: Markers) -> int:
    """Append the markers' geoms to `scene` (as many as fit); returns how many were added."""
    before = scene.ngeom
    if markers.zml is not None:
        add_segment(scene, markers.zml[0], markers.zml[1], LINE_RADIUS, YELLOW)
    add_sphere(scene, markers.p_csp, SPHERE_RADIUS, GREEN)
    if markers.zmp is not None:
        add_sphere(scene, markers.zmp, SPHERE_RADIUS, RED)
    return scene.ngeom - before


def _next_geom(scene: mujoco.MjvScene) -> mujoco.MjvGeom | None:
    """The scene's next free geom, counted in; None when the scene is full."""
    if scene.ngeom >= scene.maxgeom:
        return None
    geom = scene.geoms[scene.ngeom]
    scene.ngeom += 1
    return geom


def _init(geom: mujoco.MjvGeom, kind: mujoco.mjtGeom, size: np.ndarray, pos: np.ndarray,
          rgba: tuple[float, ...]) -> None:
    mujoco.mjv_initGeom(geom, kind, size, np.asarray(pos, dtype=np.float64),
                        np.eye(3).flatten(), np.asarray(rgba, dtype=np.float32))
    geom.category = mujoco.mjtCatBit.mjCAT_DECOR


def add_sphere(scene: mujoco.MjvScene, pos: np.ndarray, radius: float,
               rgba: tuple[float, ...]) -> bool:
    geom = _next_geom(scene)
    if geom is None:
        return False
    _init(geom, mujoco.mjtGeom.mjGEOM_SPHERE, np.full(3, radius), pos, rgba)
    return True


def add_segment(scene: mujoco.MjvScene, start: np.ndarray, end: np.ndarray, radius: float,
                rgba: tuple[float, ...]) -> bool:
    """A capsule from `start` to `end`."""
    geom = _next_geom(scene)
    if geom is None:
        return False
    _init(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), start, rgba)
    mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, radius,
                         np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64))
    return True
