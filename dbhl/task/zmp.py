"""Zero-moment line, support centre and the ZMP-distance reward (paper Sec. III-A, Eq. 3-7).

Conventions (dbhl's reading of the paper, docs/task.md): world frame, z up, g = (0, 0, -g).
P is the robot's linear momentum, L its angular momentum about the WORLD ORIGIN. For a height z,
Eq. (4)-(5) give the ZMP p(z) on the horizontal plane at z; the set {p(z)} is the zero-moment
line (ZML). Proj_ZML(p_csp) is the ZML point at the height of the support centre p_csp, and the
ZMP-distance is the horizontal distance between the two.

Two ways to feed the ZML, both batched over worlds (leading dim N), any device:
- the ground's wrench on the robot (f, tau about the origin) from the foot contact sensors:
  `ground_wrench` -> `zmp_from_wrench` (exact Newton-Euler, no history; the env's choice);
- momentum rates dP/dt, dL/dt (e.g. finite differences over a step): `zmp_from_momentum`, the
  paper's Eq. (4)-(5) literally; `wrench_from_momentum` turns them into (f, tau).

Foot contact sensor layout (dbhl.robot.build): 10 values per foot, (n_contacts, F xyz, T xyz,
p xyz): F, T are what the FOOT exerts on the GROUND about the contacts' centroid p, world frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

GRAVITY = 9.81
# Vertical ground force (N) below which the ZMP is undefined: p(z) ~ tau / f_z blows up as
# f_z -> 0 (flight, a fall, a foot only brushing the ground). ~8 % of the H1-2's 657 N weight.
MIN_NORMAL_FORCE = 50.0
# ZMP-distance (m) reported where no ZMP is defined; exp(-1.0 / 0.05) ~ 2e-9, i.e. r_zmp ~ 0.
DISTANCE_CAP = 1.0

_FORCE = slice(1, 4)
_TORQUE = slice(4, 7)
_POINT = slice(7, 10)


@dataclass
class ZmpResult:
    """ZMP-distance and the points it was measured between, per world."""

    distance: torch.Tensor  # (N,) horizontal |p_csp - Proj_ZML(p_csp)|, DISTANCE_CAP if invalid
    zmp: torch.Tensor  # (N, 3) ZML point at p_csp's height (p_csp itself where invalid)
    p_csp: torch.Tensor  # (N, 3) support centre, Eq. (6)
    valid: torch.Tensor  # (N,) bool: vertical ground force >= min_normal_force
    zmp_ground: torch.Tensor | None = None  # (N, 3) ZML point at the given ground height


def foot_contact(foot_contacts: torch.Tensor, threshold_newton: float = 1.0) -> torch.Tensor:
    """(N, F) bool contact indicator c of Eq. (6): |net foot force| > threshold.

    The paper's indicator is |f| > 0; a 1 N floor ignores solver round-off on a lifted foot.
    """
    return torch.linalg.vector_norm(foot_contacts[..., _FORCE], dim=-1) > threshold_newton


def ground_wrench(foot_contacts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Total ground reaction on the robot from (N, F, 10) foot sensors: force (N, 3) and torque
    about the world origin (N, 3).

    Per foot the ground exerts -F and, about the origin, -(T + p x F) (reaction of the sensor's
    wrench, moved from p to the origin). A foot without contacts reads all zeros.
    """
    force = foot_contacts[..., _FORCE]
    torque = foot_contacts[..., _TORQUE] + torch.cross(foot_contacts[..., _POINT], force, dim=-1)
    return -force.sum(dim=-2), -torque.sum(dim=-2)


def wrench_from_momentum(mass: torch.Tensor | float, com: torch.Tensor, dP: torch.Tensor,
                         dL: torch.Tensor, g: float = GRAVITY) -> tuple[torch.Tensor, torch.Tensor]:
    """External (ground) wrench implied by momentum rates, Eq. (3) solved for f and tau:
    f = dP - M g, tau = dL - p_com x M g (tau about the origin)."""
    weight = _weight(mass, g, com)
    return dP - weight, dL - torch.cross(com, weight, dim=-1)


def _weight(mass: torch.Tensor | float, g: float, like: torch.Tensor) -> torch.Tensor:
    """M g as (N, 3) vectors, g pointing down."""
    w = torch.zeros_like(like)
    w[..., 2] = -torch.as_tensor(mass, dtype=like.dtype, device=like.device) * g
    return w


def zmp_from_wrench(z: torch.Tensor | float, force: torch.Tensor,
                    torque: torch.Tensor) -> torch.Tensor:
    """(N, 3) ZML point at height z from the ground wrench (force, torque about the origin).

    Derivation: put dP = M g + f and dL = p_com x M g + tau into Eq. (4)-(5). With
    g = (0, 0, -g): p_com x M g = (-M g y_c, M g x_c, 0), so dL_y = M g x_c + tau_y,
    dL_x = -M g y_c + tau_x and M g + dP_z = f_z. The COM terms cancel:
        x(z) = (z f_x - tau_y) / f_z,    y(z) = (z f_y + tau_x) / f_z,
    which is also tau = p x f + tau_p with tau_p,x = tau_p,y = 0 (Eq. 2) solved for p: the ZML
    is the line of action of the ground force. Undefined for f_z = 0: callers mask with
    f_z >= MIN_NORMAL_FORCE (see zmp_distance); here f_z = 0 gives inf/NaN.
    """
    z = torch.as_tensor(z, dtype=force.dtype, device=force.device).expand(force.shape[:-1])
    fx, fy, fz = force.unbind(-1)
    x = (z * fx - torque[..., 1]) / fz
    y = (z * fy + torque[..., 0]) / fz
    return torch.stack([x, y, z], dim=-1)


def zmp_from_momentum(z: torch.Tensor | float, mass: torch.Tensor | float, com: torch.Tensor,
                      dP: torch.Tensor, dL: torch.Tensor, g: float = GRAVITY) -> torch.Tensor:
    """(N, 3) ZMP at height z, Eq. (4)-(5) as printed; dL is about the world origin."""
    z = torch.as_tensor(z, dtype=com.dtype, device=com.device).expand(com.shape[:-1])
    mg = torch.as_tensor(mass, dtype=com.dtype, device=com.device) * g
    den = mg + dP[..., 2]
    x = (mg * com[..., 0] + z * dP[..., 0] - dL[..., 1]) / den
    y = (mg * com[..., 1] + z * dP[..., 1] + dL[..., 0]) / den
    return torch.stack([x, y, z], dim=-1)


def support_centre(sole_pos: torch.Tensor, contact: torch.Tensor,
                   eps: float = 1e-3) -> torch.Tensor:
    """p_csp, Eq. (6): sole centres (N, 2, 3) weighted by contact (N, 2) + eps.

    Both feet (or neither) -> their midpoint; one foot -> within eps/(1 + 2 eps) of it.
    """
    w = contact.to(sole_pos.dtype) + eps
    return (sole_pos * w[..., None]).sum(dim=-2) / w.sum(dim=-1, keepdim=True)


def zmp_distance(force: torch.Tensor, torque: torch.Tensor, sole_pos: torch.Tensor,
                 contact: torch.Tensor, *, ground_z: torch.Tensor | float | None = None,
                 min_normal_force: float = MIN_NORMAL_FORCE, cap: float = DISTANCE_CAP,
                 eps: float = 1e-3) -> ZmpResult:
    """ZMP-distance of Eq. (7) from the ground wrench (see ground_wrench, wrench_from_momentum).

    Proj_ZML(p_csp) is the ZML point at p_csp's height (the ZMP on the horizontal plane through
    the support centre); `ground_z` (N,) or scalar
    adds the ZML point at that height (e.g. the terrain under the feet) as `zmp_ground`.
    No support (f_z < min_normal_force, or non-finite input): valid = False, distance = cap,
    zmp = p_csp (placeholder), so rewards see ~0 and never NaN. Valid distances are clipped to
    cap too: near the threshold tau / f_z may be metres away and means the same thing (a fall).
    """
    p_csp = support_centre(sole_pos, contact, eps)
    valid = (force[..., 2] >= min_normal_force) & _finite(force, torque, p_csp)
    # a harmless wrench where invalid keeps the division (and any autograd) finite
    safe_f = torch.where(valid[..., None], force, _unit_up(force))
    safe_t = torch.where(valid[..., None], torque, torch.zeros_like(torque))
    zmp = torch.where(valid[..., None], zmp_from_wrench(p_csp[..., 2], safe_f, safe_t), p_csp)
    dist = torch.linalg.vector_norm(zmp[..., :2] - p_csp[..., :2], dim=-1)
    dist = torch.where(valid, dist.clamp(max=cap), torch.full_like(dist, cap))
    zmp_ground = None
    if ground_z is not None:
        zg = zmp_from_wrench(ground_z, safe_f, safe_t)
        fallback = p_csp.clone()
        fallback[..., 2] = zg[..., 2]
        zmp_ground = torch.where(valid[..., None], zg, fallback)
    return ZmpResult(distance=dist, zmp=zmp, p_csp=p_csp, valid=valid, zmp_ground=zmp_ground)


def _finite(*tensors: torch.Tensor) -> torch.Tensor:
    ok = torch.ones(tensors[0].shape[:-1], dtype=torch.bool, device=tensors[0].device)
    for t in tensors:
        ok &= torch.isfinite(t).all(dim=-1)
    return ok


def _unit_up(like: torch.Tensor) -> torch.Tensor:
    u = torch.zeros_like(like)
    u[..., 2] = 1.0
    return u


def zmp_reward(distance: torch.Tensor, scale: float = 0.05) -> torch.Tensor:
    """r_zmp = exp(-distance / scale), Eq. (7)."""
    return torch.exp(-distance / scale)
