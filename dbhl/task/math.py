"""Batched quaternion helpers (w, x, y, z, MuJoCo's order), torch, any device."""

from __future__ import annotations

import torch


def quat_rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4)."""
    w, xyz = q[..., :1], q[..., 1:]
    t = 2.0 * torch.cross(xyz, v, dim=-1)
    return v + w * t + torch.cross(xyz, t, dim=-1)


def quat_rotate_inverse(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Express world vectors v in the frame of q (rotate by q's conjugate)."""
    conj = torch.cat([q[..., :1], -q[..., 1:]], dim=-1)
    return quat_rotate(conj, v)


def yaw_of(q: torch.Tensor) -> torch.Tensor:
    """Heading angle (rad) of the frame's x axis projected on the ground."""
    w, x, y, z = q.unbind(-1)
    return torch.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def to_yaw_frame(xy: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """World horizontal vectors xy (..., 2) in the heading frame of yaw (...): (forward, left)."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    x, y = xy[..., 0], xy[..., 1]
    return torch.stack([c * x + s * y, -s * x + c * y], dim=-1)


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    return torch.remainder(a + torch.pi, 2.0 * torch.pi) - torch.pi
