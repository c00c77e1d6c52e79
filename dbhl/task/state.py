"""One read of the simulator per control step: the robot's state as float tensors.

Everything the observations, rewards and terminations need comes from MuJoCo sensors and qpos/
qvel through the backend (so the same code runs on both backends), converted once to the
task's dtype and device.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import torch

from dbhl.robot.build import TOUCH_SENSORS
from dbhl.sim.backend import SimBackend
from dbhl.task.math import quat_rotate_inverse, yaw_of

_SENSORS = ("pelvis_pos", "pelvis_quat", "pelvis_gyro", "pelvis_linvel", "imu_quat", "imu_gyro",
            "root_com", "root_linvel", "root_angmom", "left_foot_contact", "right_foot_contact",
            "left_sole_pos", "right_sole_pos", "left_sole_linvel", "right_sole_linvel",
            *TOUCH_SENSORS)


@dataclass
class RobotState:
    base_pos: torch.Tensor  # (N, 3) pelvis origin, world
    base_quat: torch.Tensor  # (N, 4)
    base_lin_vel: torch.Tensor  # (N, 3) pelvis frame
    base_lin_vel_world: torch.Tensor  # (N, 3)
    base_ang_vel: torch.Tensor  # (N, 3) pelvis frame
    projected_gravity: torch.Tensor  # (N, 3) unit gravity in the pelvis frame
    yaw: torch.Tensor  # (N,)
    q: torch.Tensor  # (N, 27) joint angles, motor order
    qd: torch.Tensor  # (N, 27)
    torque: torch.Tensor  # (N, 27) actuator forces of the last substep
    com: torch.Tensor  # (N, 3)
    com_vel: torch.Tensor  # (N, 3)
    angmom_com: torch.Tensor  # (N, 3) about the COM
    foot_contacts: torch.Tensor  # (N, 2, 10) left, right: n, F, T, p (foot on ground)
    sole_pos: torch.Tensor  # (N, 2, 3)
    sole_vel: torch.Tensor  # (N, 2, 3)
    touches: torch.Tensor  # (N, len(TOUCH_SENSORS)) non-foot contacts found


class StateReader:
    """Precomputed slices of sensordata, qpos and qvel for one model."""

    def __init__(self, model: mujoco.MjModel, device: torch.device, dtype: torch.dtype) -> None:
        self.device, self.dtype = device, dtype
        self.slices: dict[str, slice] = {}
        for name in _SENSORS:
            s = model.sensor(name)
            self.slices[name] = slice(int(s.adr[0]), int(s.adr[0] + s.dim[0]))
        hinges = [i for i in range(model.njnt) if model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE]
        self.qpos_ids = torch.tensor([int(model.jnt_qposadr[i]) for i in hinges])
        self.qvel_ids = torch.tensor([int(model.jnt_dofadr[i]) for i in hinges])
        self.gravity = torch.tensor([0.0, 0.0, -1.0], dtype=dtype, device=device)

    def read(self, backend: SimBackend) -> RobotState:
        to = {"device": self.device, "dtype": self.dtype}
        sd = backend.sensordata.to(**to)
        qpos, qvel = backend.qpos.to(**to), backend.qvel.to(**to)
        force = backend.data_field("actuator_force").to(**to)

        def s(name: str) -> torch.Tensor:
            return sd[:, self.slices[name]]

        quat = s("pelvis_quat")
        lin_world = qvel[:, :3]  # the free joint's linear velocity is the pelvis origin's, world
        grav = quat_rotate_inverse(quat, self.gravity.expand_as(lin_world))
        return RobotState(
            base_pos=s("pelvis_pos"), base_quat=quat, base_lin_vel=s("pelvis_linvel"),
            base_lin_vel_world=lin_world, base_ang_vel=s("pelvis_gyro"),
            projected_gravity=grav, yaw=yaw_of(quat),
            q=qpos[:, self.qpos_ids], qd=qvel[:, self.qvel_ids], torque=force,
            com=s("root_com"), com_vel=s("root_linvel"), angmom_com=s("root_angmom"),
            foot_contacts=torch.stack([s("left_foot_contact"), s("right_foot_contact")], 1),
            sole_pos=torch.stack([s("left_sole_pos"), s("right_sole_pos")], 1),
            sole_vel=torch.stack([s("left_sole_linvel"), s("right_sole_linvel")], 1),
            touches=torch.cat([s(n) for n in TOUCH_SENSORS], 1),
        )
