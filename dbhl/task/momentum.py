"""Whole-robot momentum from the subtree sensors, and the angular-momentum reward (Eq. 8-9).

Inputs are the root subtree sensors (world frame): `root_com` p_com, `root_linvel` v_com and
`root_angmom` L_com (angular momentum about the COM), with the total mass M per world (it
changes under mass randomization). All functions are batched over worlds (leading dim N).
"""

from __future__ import annotations

import torch

from dbhl.task.zmp import GRAVITY


def linear_momentum(mass: torch.Tensor, v_com: torch.Tensor) -> torch.Tensor:
    """(N, 3) P = M v_com."""
    return mass[..., None] * v_com


def angular_momentum_about_point(l_com: torch.Tensor, mass: torch.Tensor, p_com: torch.Tensor,
                                 v_com: torch.Tensor, point: torch.Tensor,
                                 point_vel: torch.Tensor) -> torch.Tensor:
    """(N, 3) angular momentum about a moving point, link velocities taken relative to it.

    sum_i (p_i - o) x m_i (v_i - v_o) + I_i w_i splits (COM theorem) into
    L_com + M (p_com - o) x (v_com - v_o): the cross terms vanish because
    sum_i m_i (p_i - p_com) = 0 and sum_i m_i (v_i - v_com) = 0.
    """
    rel_p, rel_v = p_com - point, v_com - point_vel
    return l_com + mass[..., None] * torch.cross(rel_p, rel_v, dim=-1)


def angular_momentum_about_base(l_com: torch.Tensor, mass: torch.Tensor, p_com: torch.Tensor,
                                v_com: torch.Tensor, p_base: torch.Tensor,
                                v_base: torch.Tensor) -> torch.Tensor:
    """L_base of the paper's Eq. (9): about the pelvis origin p_base, relative to its velocity
    v_base (world frame: the free joint's qvel[0:3]); link angular velocities stay world-frame."""
    return angular_momentum_about_point(l_com, mass, p_com, v_com, p_base, v_base)


def angular_momentum_about_origin(l_com: torch.Tensor, mass: torch.Tensor, p_com: torch.Tensor,
                                  v_com: torch.Tensor) -> torch.Tensor:
    """(N, 3) L about the fixed world origin (the L of Eq. 3-5): L_com + p_com x M v_com."""
    return l_com + torch.cross(p_com, linear_momentum(mass, v_com), dim=-1)


def momentum_rate(previous: torch.Tensor, current: torch.Tensor, dt: float) -> torch.Tensor:
    """Backward difference (current - previous) / dt, e.g. of P or L_origin over a step."""
    return (current - previous) / dt


def angular_momentum_reward(l_base: torch.Tensor, scale: float = 5.0) -> torch.Tensor:
    """r_AM = exp(-|L_base| / scale), Eq. (8)."""
    return torch.exp(-torch.linalg.vector_norm(l_base, dim=-1) / scale)


# Lowest CoM height (m) the capture point is computed for: below it the robot has fallen and
# sqrt(h / g) would shrink the point onto the CoM, where it says nothing.
CAPTURE_MIN_HEIGHT = 0.3


def capture_point(p_com: torch.Tensor, v_com: torch.Tensor, sole_pos: torch.Tensor,
                  gravity: float = GRAVITY) -> torch.Tensor:
    """(N, 2) instantaneous capture point of the linear inverted pendulum, p_com + v_com / ω
    with ω = sqrt(g / h): where a foot must land for the CoM to come to rest over it. h is the
    CoM's height above the lower sole (N, 2, 3 sole positions), the pendulum's pivot height."""
    h = (p_com[:, 2] - sole_pos[:, :, 2].min(dim=1).values).clamp(min=CAPTURE_MIN_HEIGHT)
    return p_com[:, :2] + v_com[:, :2] * torch.sqrt(h / gravity)[:, None]
