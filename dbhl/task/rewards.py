"""Reward terms (paper Table III), one small function each, returning (N,) per-step values.

The env multiplies each by its weight (RewardConfig.weights) and the control dt; the learner gets
the weighted terms as a vector, one column per term, in REWARD_TERMS order. Positive weights
reward, negative weights penalize; every term here is >= 0 except where noted.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from dbhl.task.config import RewardConfig
from dbhl.task.math import to_yaw_frame
from dbhl.task.state import RobotState


@dataclass
class RewardContext:
    """What the terms read, assembled once per control step by the env."""

    state: RobotState
    cfg: RewardConfig
    dt: float  # control dt
    command: torch.Tensor  # (N, 3) vx, vy (base yaw frame), yaw rate
    actions: torch.Tensor  # (N, A) this step's (clipped) actions
    last_actions: torch.Tensor
    last_last_actions: torch.Tensor
    targets: torch.Tensor  # (N, 27) PD targets sent this step
    soft_limits: torch.Tensor  # (27, 2)
    contact: torch.Tensor  # (N, 2) bool, feet on the ground
    air_time: torch.Tensor  # (N, 2) s, air time that just ended at touch-down (else 0)
    first_contact: torch.Tensor  # (N, 2) bool, touch-down this step
    sole_height: torch.Tensor  # (N, 2) sole above the terrain under it
    base_height: torch.Tensor  # (N,) pelvis above the terrain under it
    edge_distance: torch.Tensor  # (N, 2) signed distance of each sole centre to the edge
    zmp_distance: torch.Tensor  # (N,)
    angmom_base: torch.Tensor  # (N, 3) angular momentum about the base (Eq. 8)
    base_acc: torch.Tensor  # (N, 3) pelvis linear acceleration over the control step, world
    body_vel_yaw: torch.Tensor  # (N, 3) base linear velocity in the yaw frame (vx, vy, vz)
    episode_time: torch.Tensor  # (N,) s since the episode began (gait phase of baselines)
    joint_acc: torch.Tensor  # (N, 27) q̈ over the control step
    air_time_now: torch.Tensor | None = None  # (N, 2) s since each foot left the ground (0 on it)
    contact_time: torch.Tensor | None = None  # (N, 2) s since each foot touched down (0 off it)
    terminated: torch.Tensor | None = None  # (N,) bool, the episode ends here (not a time-out)
    path_offset: torch.Tensor | None = None  # (N,) m of pelvis off the path's centreline (0 planar)
    capture_edge: torch.Tensor | None = None  # (N,) capture point's signed edge distance (m)
    capture_xy: torch.Tensor | None = None  # (N, 2) capture point, world x y (m)
    since_push: torch.Tensor | None = None  # (N,) s since the last push (inf before the first)


def _moving(ctx: RewardContext) -> torch.Tensor:
    return torch.linalg.norm(ctx.command[:, :2], dim=1) > ctx.cfg.moving_command


# ---- task ----

def lin_vel_tracking(ctx: RewardContext) -> torch.Tensor:
    err = torch.sum((ctx.command[:, :2] - ctx.body_vel_yaw[:, :2]) ** 2, dim=1)
    return torch.exp(-err / ctx.cfg.tracking_sigma)


def ang_vel_tracking(ctx: RewardContext) -> torch.Tensor:
    err = (ctx.command[:, 2] - ctx.state.base_ang_vel[:, 2]) ** 2
    return torch.exp(-err / ctx.cfg.tracking_sigma)


def low_speed(ctx: RewardContext) -> torch.Tensor:
    """1 when asked to move but going slower than a fraction of the command, or backwards."""
    cmd, vx = ctx.command[:, 0], ctx.body_vel_yaw[:, 0]
    too_slow = torch.abs(vx) < ctx.cfg.low_speed_fraction * torch.abs(cmd)
    wrong_way = cmd * vx < 0
    return ((too_slow | wrong_way) & (torch.abs(cmd) > ctx.cfg.moving_command)).float()


def stand_still(ctx: RewardContext) -> torch.Tensor:
    """The pelvis's horizontal speed (m/s) while the command is to stand (below
    `moving_command`), 0 while moving. Not in Table III: at a zero command the tracking kernel
    exp(−v² / 0.25) costs 7 % at 0.13 m/s, so a policy that steps forward in place keeps 93 % of
    its standing reward while it walks 3 m in 25 s; this term charges the speed linearly.
    For `rewards.stand_still_grace` s after a push it is 0: a kicked robot may step."""
    speed = torch.linalg.norm(ctx.body_vel_yaw[:, :2], dim=1)
    charged = ~_moving(ctx)
    if ctx.cfg.stand_still_grace > 0 and ctx.since_push is not None:
        charged = charged & (ctx.since_push >= ctx.cfg.stand_still_grace)
    return speed * charged


# ---- gait ----

def zmp(ctx: RewardContext) -> torch.Tensor:
    """exp(-ZMP distance / 0.05), paper Eq. (7)."""
    return torch.exp(-ctx.zmp_distance / ctx.cfg.zmp_scale)


def feet_air_time(ctx: RewardContext) -> torch.Tensor:
    """Stepping, only while moving. `single_stance` (default): while exactly one foot is down,
    the shorter of the two feet's current phase times (the stance foot's contact time, the swing
    foot's air time), clipped at the target, per step — any step pays, a longer one more.
    `touchdown`: legged_gym's air time beyond (or short of) the target at each touch-down."""
    if ctx.cfg.air_time_mode == "touchdown":
        gain = torch.sum((ctx.air_time - ctx.cfg.air_time_target) * ctx.first_contact, dim=1)
        return gain * _moving(ctx)
    phase = torch.where(ctx.contact, ctx.contact_time, ctx.air_time_now)
    single = ctx.contact.sum(dim=1) == 1
    held = torch.clamp(phase.min(dim=1).values, max=ctx.cfg.air_time_target)
    return held * single * _moving(ctx)


def feet_contact(ctx: RewardContext) -> torch.Tensor:
    """Single support while moving (phase-free stepping), double support while standing."""
    n = ctx.contact.sum(dim=1)
    return torch.where(_moving(ctx), n == 1, n == 2).float()


def feet_separation(ctx: RewardContext) -> torch.Tensor:
    """Lateral sole distance (yaw frame) outside [min, max]: crossing feet or a too-wide stance;
    with feet_inline_gap, feet in line (that far apart fore and aft, not crossed) go free."""
    rel = to_yaw_frame(ctx.state.sole_pos[:, 0, :2] - ctx.state.sole_pos[:, 1, :2],
                       ctx.state.yaw)
    forward, lateral = rel[:, 0], rel[:, 1]  # left minus right
    low = torch.clamp(ctx.cfg.feet_min_separation - lateral, min=0.0)
    if ctx.cfg.feet_inline_gap is not None:
        in_line = (forward.abs() >= ctx.cfg.feet_inline_gap) & (lateral >= 0.0)
        low = torch.where(in_line, 0.0, low)
    high = torch.clamp(lateral - ctx.cfg.feet_max_separation, min=0.0)
    return low + high


def feet_slippage(ctx: RewardContext) -> torch.Tensor:
    speed = torch.linalg.norm(ctx.state.sole_vel[:, :, :2], dim=2)
    return torch.sum(speed * ctx.contact, dim=1)


def feet_height(ctx: RewardContext) -> torch.Tensor:
    """Swing soles away from the swing-height target (squared), while moving."""
    err = (ctx.sole_height - ctx.cfg.swing_height) ** 2
    return torch.sum(err * ~ctx.contact, dim=1) * _moving(ctx)


def base_height(ctx: RewardContext) -> torch.Tensor:
    return (ctx.base_height - ctx.cfg.base_height_target) ** 2


def feet_edge_distance(ctx: RewardContext) -> torch.Tensor:
    """How far a standing sole's centre is inside the edge margin (m); past the edge counts too."""
    short = torch.clamp(ctx.cfg.edge_margin - ctx.edge_distance, min=0.0, max=0.3)
    return torch.sum(short * ctx.contact, dim=1)


def path_offset(ctx: RewardContext) -> torch.Tensor:
    """How far the pelvis is off the centreline of its path tile (m; 0 on planar tiles). Not in
    Table III: a blind policy stays on a narrow path only by keeping its mean lateral velocity
    at zero, and 0.02 m/s of drift costs 0.2 % of the tracking kernel but 0.4 m over 20 s. The
    actor cannot see the offset; the critic's height field shows the edges it is measured to."""
    return ctx.path_offset


def capture_point(ctx: RewardContext) -> torch.Tensor:
    """How far the capture point (momentum.capture_point: where a step must land for the CoM to
    stop over it) is inside the walkway's edge margin (m), past the edge too, clipped at 0.3 m;
    0 on planar tiles. Not in Table III: on a narrow path a sideways kick is caught only by a
    step the path has room for, and the termination for a foot off the path comes a step too
    late to say which kicks the robot must slow before its catch runs out of path."""
    return torch.clamp(ctx.cfg.capture_margin - ctx.capture_edge, min=0.0, max=0.3)


def capture_stance(ctx: RewardContext) -> torch.Tensor:
    """Σ over standing soles of how far each is sideways (yaw frame) from the capture point
    beyond rewards.capture_stance_reach (m, each clipped at 0.3). Not in Table III: a kick on a
    narrow path is caught by a foot at the capture point, and a catch that ends on the walking
    stance puts the outer sole that much further out, past the edge of a 0.35 m path from
    0.3 m/s; path_offset and capture_point do not charge where the feet stand."""
    lateral = to_yaw_frame(ctx.state.sole_pos[:, :, :2] - ctx.capture_xy[:, None, :],
                           ctx.state.yaw[:, None])[..., 1]
    wide = torch.clamp(lateral.abs() - ctx.cfg.capture_stance_reach, min=0.0, max=0.3)
    return torch.sum(wide * ctx.contact, dim=1)


# ---- regularization ----

def angular_momentum(ctx: RewardContext) -> torch.Tensor:
    """exp(-|L_base| / 5), paper Eq. (8)."""
    return torch.exp(-torch.linalg.norm(ctx.angmom_base, dim=1) / ctx.cfg.angular_momentum_scale)


def orientation(ctx: RewardContext) -> torch.Tensor:
    return torch.sum(ctx.state.projected_gravity[:, :2] ** 2, dim=1)


def base_acceleration(ctx: RewardContext) -> torch.Tensor:
    return torch.sum(ctx.base_acc**2, dim=1)


def action_smoothness(ctx: RewardContext) -> torch.Tensor:
    first = ctx.actions - ctx.last_actions
    second = ctx.actions - 2.0 * ctx.last_actions + ctx.last_last_actions
    return torch.sum(first**2, dim=1) + torch.sum(second**2, dim=1)


def action_closeness(ctx: RewardContext) -> torch.Tensor:
    """PD targets far from the current joint angles (large, violent corrections)."""
    return torch.sum((ctx.targets - ctx.state.q) ** 2, dim=1)


def torque(ctx: RewardContext) -> torch.Tensor:
    return torch.sum(ctx.state.torque**2, dim=1)


def joint_velocity(ctx: RewardContext) -> torch.Tensor:
    return torch.sum(ctx.state.qd**2, dim=1)


def joint_position_limit(ctx: RewardContext) -> torch.Tensor:
    q, lim = ctx.state.q, ctx.soft_limits
    return torch.sum(torch.clamp(lim[:, 0] - q, min=0) + torch.clamp(q - lim[:, 1], min=0), dim=1)


def collision(ctx: RewardContext) -> torch.Tensor:
    """Number of body parts other than the soles touching the terrain."""
    return torch.sum(ctx.state.touches > 0, dim=1).float()


def alive(ctx: RewardContext) -> torch.Tensor:
    """1 per step survived. Not in the paper's Table III: without it the summed reward of an
    untrained policy is negative per step (the penalties of its noisy actions outweigh the
    tracking terms), so ending the episode early is what PPO learns first; legged_gym hides
    that by clipping the sum at 0, which a reward-vector critic cannot (docs/task.md)."""
    return torch.ones_like(ctx.state.base_pos[:, 0])


def termination(ctx: RewardContext) -> torch.Tensor:
    """1 on the step an episode ends by a fall (tilt, sitting, off the path, body contact), 0 on
    a time-out: with a negative weight, the one-off cost of falling that replaces a per-second
    alive bonus (Isaac Lab's and mjlab's humanoid tasks)."""
    return ctx.terminated.float()


RewardFn = Callable[[RewardContext], torch.Tensor]
# every term the env can compute, by name; baselines add theirs (dbhl.task.urg)
REWARD_TERMS: dict[str, RewardFn] = {
    fn.__name__: fn for fn in (
        lin_vel_tracking, ang_vel_tracking, low_speed, stand_still,
        zmp, feet_air_time, feet_contact, feet_separation, feet_slippage, feet_height,
        base_height, feet_edge_distance, path_offset, capture_point, capture_stance,
        angular_momentum, orientation, base_acceleration, action_smoothness, action_closeness,
        torque, joint_velocity, joint_position_limit, collision, alive, termination,
    )
}
# paper Table III (20 terms) + stand_still, path_offset, capture_point, capture_stance, alive and
# termination, in the value heads' order
DBHL_TERMS: tuple[str, ...] = tuple(REWARD_TERMS)
