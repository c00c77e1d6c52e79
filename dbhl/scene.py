"""A scene = the robot + the ground (flat floor or a narrow terrain) + the `home` keyframe.

One MjModel holds every world's terrain (legged_gym style): worlds differ only in where their
robot starts, which the simulator sets at reset.
"""

from __future__ import annotations

from functools import cache
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from dbhl.robot import collision as col
from dbhl.robot.build import ROOT, SOLE_SITES, build_robot_spec, default_joint_angles
from dbhl.robot.config import RobotModelConfig

if TYPE_CHECKING:
    from dbhl.terrain import Terrain

HOME_KEY = "home"


@cache
def standing_base_height(robot: str = "h1_2") -> float:
    """Pelvis height above the ground with the soles flat on it at the default joint angles.

    Computed by forward kinematics of the built model, not taken from the figures, so the
    figures' own standing height can check it.
    """
    model = build_robot_spec(robot).compile()
    data = mujoco.MjData(model)
    data.qpos[:] = home_qpos(model, robot, base_height=0.0)
    mujoco.mj_kinematics(model, data)
    sole_z = [data.site(s).xpos[2] for s in SOLE_SITES.values()]
    return float(-np.mean(sole_z))


def home_qpos(model: mujoco.MjModel, robot: str = "h1_2", *, base_height: float | None = None,
              spawn: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """qpos of the default standing pose with the soles on the ground at `spawn` (x, y, z)."""
    z = standing_base_height(robot) if base_height is None else base_height
    qpos = np.zeros(model.nq)
    qpos[:3] = (spawn[0], spawn[1], spawn[2] + z)
    qpos[3] = 1.0  # identity orientation: facing +x
    qpos[7:] = default_joint_angles(robot)  # hinges follow the free joint, in motor order
    return qpos


def _add_floor(spec: mujoco.MjSpec) -> None:
    tex = spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                           builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=512, height=512,
                           rgb1=[0.2, 0.3, 0.4], rgb2=[0.1, 0.2, 0.3])
    mat = spec.add_material(name="grid", texrepeat=[1, 1], reflectance=0.1)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                            material="grid", contype=col.TERRAIN, conaffinity=col.ROBOT)


def _add_lights_and_sky(spec: mujoco.MjSpec) -> None:
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, width=512, height=3072,
                     rgb1=[0.3, 0.5, 0.7], rgb2=[0.0, 0.0, 0.0])
    spec.worldbody.add_light(name="sun", pos=[0, 0, 10], dir=[0, 0, -1],
                             type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, castshadow=False)
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 720


def _skip_static_kinematics(spec: mujoco.MjSpec) -> None:
    """Let MuJoCo skip the static terrain in every step's kinematics.

    With sleeping enabled MuJoCo does not recompute the poses of geoms that cannot move; a
    curriculum grid has hundreds of static boxes, which otherwise cost more than the robot's own
    kinematics (measured: 34 -> 5 us per step with 2,167 boxes).
    The robot itself never sleeps, so its physics is exactly what it would be without the flag.
    """
    spec.option.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    spec.body(ROOT).sleep = mujoco.mjtSleepPolicy.mjSLEEP_NEVER


def build_scene_spec(terrain: Terrain | None = None, robot: str = "h1_2",
                     robot_cfg: RobotModelConfig | None = None, *, sleep: bool = True
                     ) -> mujoco.MjSpec:
    """The robot standing at the terrain's first spawn point (or the origin of a flat floor).

    `sleep=False` leaves MuJoCo's sleeping off (MuJoCo Warp has no per-tree "never" sleep
    policy); the robot's physics is the same either way."""
    spec = build_robot_spec(robot, robot_cfg)
    _add_lights_and_sky(spec)
    spawn = (0.0, 0.0, 0.0)
    if terrain is None:
        _add_floor(spec)
    else:
        from dbhl.terrain.to_mujoco import add_terrain

        add_terrain(spec, terrain, contype=col.TERRAIN, conaffinity=col.ROBOT)
        spawn = tuple(float(v) for v in terrain.origins.reshape(-1, 3)[0])
    if sleep:
        _skip_static_kinematics(spec)
    model = spec.compile()
    key = spec.add_key(name=HOME_KEY)
    key.qpos = home_qpos(model, robot, spawn=spawn)
    key.ctrl = default_joint_angles(robot)
    return spec


def build_scene(terrain: Terrain | None = None, robot: str = "h1_2",
                robot_cfg: RobotModelConfig | None = None, *, sleep: bool = True
                ) -> mujoco.MjModel:
    """Compiled scene; see build_scene_spec."""
    return build_scene_spec(terrain, robot, robot_cfg, sleep=sleep).compile()
