"""The leg joints of a robot: the action of the legs-only tasks (dbhl-no-upper, URG)."""

from __future__ import annotations

from dbhl.robot.figures import load_figures

LEG_KINDS = ("hip_yaw", "hip_pitch", "hip_roll", "knee", "ankle_pitch", "ankle_roll")


def leg_joints(robot: str = "h1_2") -> tuple[str, ...]:
    """The 12 leg joints, in the figures' (and dbhl-no-upper's) order."""
    return tuple(j for j in load_figures(robot).controlled_joints
                 if any(k in j for k in LEG_KINDS))
