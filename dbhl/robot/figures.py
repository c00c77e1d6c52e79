"""The robot's physical figures, read from the data file shipped with the package.

The data file is a verbatim extract of an H1-2 figures file compiled from Unitree's public sources
(unitree_ros, unitree_mujoco, unitree_rl_gym; scripts/extract_h1_2_figures.py); every number in
the built model comes from it, so the model can be checked against it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from importlib import resources

from dbhl.errors import check_choice

ROBOTS = ("h1_2",)


@dataclass(frozen=True)
class JointFigures:
    name: str
    origin_xyz: tuple[float, float, float]  # child link frame in the parent link frame
    origin_quat: tuple[float, float, float, float]  # w, x, y, z
    axis: tuple[float, float, float]  # in the child link frame
    range: tuple[float, float]
    effort_limit: float  # N·m
    velocity_limit: float  # rad/s (MuJoCo ignores it; controllers may enforce it)
    kp: float  # N·m/rad
    kd: float  # N·m·s/rad
    default_angle: float  # rad, the standing pose


@dataclass(frozen=True)
class LinkFigures:
    name: str
    group: str
    parent: str | None
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float, float, float, float]  # ixx iyy izz ixy ixz iyz, at COM
    mesh_aabb: tuple[tuple[float, float, float], tuple[float, float, float]]
    joint: JointFigures | None  # None for the floating base


@dataclass(frozen=True)
class RobotFigures:
    name: str
    links: tuple[LinkFigures, ...]
    controlled_joints: tuple[str, ...]  # the policy's joints, in action order
    motor_order: tuple[str, ...]  # every actuated joint, in the SDK's motor order
    collision: dict
    imu_in_torso: tuple[float, float, float]
    imu_noise: dict
    mass_total: float
    standing_pelvis_height: float  # pelvis origin above flat ground at the default pose
    zero_pose_pelvis_height: float

    def link(self, name: str) -> LinkFigures:
        for link in self.links:
            if link.name == name:
                return link
        raise KeyError(name)

    @property
    def joints(self) -> tuple[JointFigures, ...]:
        return tuple(link.joint for link in self.links if link.joint is not None)

    def joint(self, name: str) -> JointFigures:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(name)


def _link(raw: dict) -> LinkFigures:
    j = raw.get("joint")
    joint = None
    if j is not None:
        joint = JointFigures(
            name=j["name"],
            origin_xyz=tuple(j["origin_xyz"]),
            origin_quat=tuple(j["origin_quat_wxyz"]),
            axis=tuple(j["axis"]),
            range=tuple(j["range"]),
            effort_limit=float(j["effort_limit"]),
            velocity_limit=float(j["velocity_limit"]),
            kp=float(j["kp"]),
            kd=float(j["kd"]),
            default_angle=float(j["default_angle"]),
        )
    ine = raw["inertial"]
    t = ine["urdf_inertia"]
    return LinkFigures(
        name=raw["name"],
        group=raw["group"],
        parent=raw["parent"],
        mass=float(ine["mass"]),
        com=tuple(ine["com"]),
        inertia=(t["ixx"], t["iyy"], t["izz"], t["ixy"], t["ixz"], t["iyz"]),
        mesh_aabb=(tuple(raw["mesh_aabb"]["min"]), tuple(raw["mesh_aabb"]["max"])),
        joint=joint,
    )


@cache
def load_figures(robot: str = "h1_2") -> RobotFigures:
    """Figures of a robot by name (only 'h1_2' ships)."""
    check_choice("robot", robot, ROBOTS)
    raw = json.loads(resources.files("dbhl.robot").joinpath(f"data/{robot}.json").read_text())
    return RobotFigures(
        name=robot,
        links=tuple(_link(r) for r in raw["links"]),
        controlled_joints=tuple(raw["controlled_joints_21"]),
        motor_order=tuple(raw["sdk_motor_order_27"]),
        collision=raw["collision"],
        imu_in_torso=tuple(raw["imu_in_torso"]),
        imu_noise=raw["imu_noise"],
        mass_total=float(raw["mass_total"]),
        standing_pelvis_height=float(raw["standing_pelvis_height"]),
        zero_pose_pelvis_height=float(raw["zero_pose_pelvis_height"]),
    )
