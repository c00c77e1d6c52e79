"""Left/right mirror of the controlled joints across the robot's x–z plane.

Reflecting y -> -y swaps each left joint with its right twin; a joint whose axis is x or z
(roll, yaw) also changes sign, a pitch joint (axis y) does not. The map is data (`perm`, `sign`)
so the learner's symmetry loss and the policy contract can carry it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from dbhl.robot.figures import load_figures

# Joint kinds whose angle flips sign under the mirror (rotation about x or z).
NEGATED_KINDS = ("hip_yaw", "hip_roll", "ankle_roll", "torso", "shoulder_roll", "shoulder_yaw",
                 "wrist_roll", "wrist_yaw")


@dataclass(frozen=True)
class MirrorMap:
    joints: tuple[str, ...]
    perm: tuple[int, ...]  # mirrored[i] = sign[i] * q[perm[i]]
    sign: tuple[float, ...]

    def apply(self, q: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
        """Mirror joint vectors (..., n)."""
        if isinstance(q, torch.Tensor):
            sign = torch.tensor(self.sign, dtype=q.dtype, device=q.device)
            return q[..., list(self.perm)] * sign
        return np.asarray(q)[..., list(self.perm)] * np.asarray(self.sign)


def _twin(name: str) -> str:
    if name.startswith("left_"):
        return "right_" + name.removeprefix("left_")
    if name.startswith("right_"):
        return "left_" + name.removeprefix("right_")
    return name  # torso: on the plane of symmetry


def _kind(name: str) -> str:
    return name.removeprefix("left_").removeprefix("right_").removesuffix("_joint")


def mirror_map(joints: tuple[str, ...] | list[str]) -> MirrorMap:
    """Mirror map over any list of joint names that holds each joint's twin."""
    joints = tuple(joints)
    perm = tuple(joints.index(_twin(j)) for j in joints)
    sign = tuple(-1.0 if _kind(j) in NEGATED_KINDS else 1.0 for j in joints)
    return MirrorMap(joints=joints, perm=perm, sign=sign)


def controlled_mirror_map(robot: str = "h1_2") -> MirrorMap:
    """Mirror map of the policy's joints, in action order."""
    return mirror_map(load_figures(robot).controlled_joints)
