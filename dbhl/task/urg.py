"""The Unitree RL Gym (URG) baseline: a phase-based, legs-only H1-2 policy (paper Table I).

What URG is, as unitree_rl_gym's H1-2 config defines it (legged_gym/envs/h1_2/h1_2_config.py,
h1_2_env.py): the 12 leg joints are the action
(scale 0.25, torso and arms held at the default pose by their PD); a gait clock of period 0.8 s
(left leg phase = (t mod T) / T, right leg offset by half a period, a leg in stance while its
phase < 0.55); the actor sees 47 proprioceptive values with sin/cos of the phase, the critic
those plus the base linear velocity and (as the paper added it) the 187-point height field;
URG's 15 weighted reward terms (its feet_air_time and collision weigh 0), weights per
second, summed and clipped at 0 (only-positive rewards).

Importing this module registers the URG reward terms (`urg_*`) in
`dbhl.task.rewards.REWARD_TERMS` and the "urg" observation set in
`dbhl.task.observe.OBSERVATION_SETS`; `urg()` is the task's `TaskConfig` for the registry.
Everything else (terrain, commands, terminations, curriculum, domain randomization, physics at
dt 0.005 x 4) is DBHL's, so the comparison isolates the method.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING

import torch
from tensordict import TensorDict

from dbhl.errors import DbhlError
from dbhl.robot.figures import load_figures
from dbhl.robot.mirror import MirrorMap, mirror_map
from dbhl.task import observations as obs
from dbhl.task.config import ControlConfig, RewardConfig, TaskConfig
from dbhl.task.legs import leg_joints
from dbhl.task.observe import OBSERVATION_SETS
from dbhl.task.rewards import REWARD_TERMS, RewardContext, RewardFn
from dbhl.task.state import RobotState
from dbhl.task.symmetry import SymmetryAugmentation

if TYPE_CHECKING:
    from dbhl.task.env import DbhlEnv

OBSERVATION_SET = "urg"
GAIT_PHASE = "gait_phase"  # raw term: [sin 2π φ_left, cos 2π φ_left]
BASE_LIN_VEL = "base_lin_vel"


# ---------------------------------------------------------------- configuration


@dataclass(frozen=True)
class GaitConfig:
    """URG's gait clock: one period per stride, the right leg half a period behind the left."""

    period: float = 0.8  # s
    right_offset: float = 0.5  # of a period
    stance_fraction: float = 0.55  # a leg is in stance while its phase is below this

    def __post_init__(self) -> None:
        if not self.period > 0:
            raise DbhlError(f"gait period={self.period} is out of range; allowed: > 0")
        if not 0.0 < self.stance_fraction < 1.0:
            raise DbhlError(f"gait stance_fraction={self.stance_fraction} is out of range; "
                            "allowed: (0, 1)")
        if not 0.0 <= self.right_offset < 1.0:
            raise DbhlError(f"gait right_offset={self.right_offset} is out of range; "
                            "allowed: [0, 1)")


def _sole_plane_depth(robot: str = "h1_2") -> float:
    """How far the sole plane lies below the ankle-roll link's origin (0.045 m on the H1-2)."""
    return -float(load_figures(robot).collision["sole"]["plane_z"])


# Weights per second (× control dt in the env), in the order the terms reach the learner.
URG_WEIGHTS: dict[str, float] = {
    "lin_vel_tracking": 1.0,  # URG tracking_lin_vel
    "ang_vel_tracking": 0.5,  # URG tracking_ang_vel
    "urg_lin_vel_z": -2.0,
    "urg_ang_vel_xy": -0.05,
    "orientation": -1.0,
    "base_height": -10.0,
    "urg_dof_acc": -2.5e-7,
    "urg_dof_vel": -1e-3,
    "urg_action_rate": -0.01,
    "urg_dof_pos_limits": -5.0,
    "urg_alive": 0.15,
    "urg_hip_pos": -1.0,
    "urg_contact_no_vel": -0.2,
    "urg_feet_swing_height": -20.0,
    "urg_contact": 0.18,
}


@dataclass(frozen=True)
class UrgRewardConfig(RewardConfig):
    """DBHL's reward config with URG's weights, only-positive sum and gait clock.

    Inherited values URG shares: tracking_sigma 0.25, base_height_target 1.0, swing_height
    0.08, soft_joint_limit 0.9.
    """

    weights: dict[str, float] = field(default_factory=lambda: dict(URG_WEIGHTS))
    only_positive: bool = True
    gait: GaitConfig = field(default_factory=GaitConfig)
    # URG measures swing height at the foot link's origin (the ankle-roll axis), this far above
    # the sole plane the env reports; 0 measures it at the sole
    swing_origin_above_sole: float = field(default_factory=_sole_plane_depth)


@dataclass(frozen=True)
class UrgObservationConfig(obs.ObservationConfig):
    """DBHL's scales and noise (legged_gym's, which URG uses), without history.

    actor_height_field: append the 187-point height field to the actor too (off: the actor stays
    proprioceptive, as DBHL's does; the critic always has it).
    """

    history: int = 1
    base_lin_vel_scale: float = 2.0  # legged_gym's obs_scales.lin_vel (critic only)
    actor_height_field: bool = False


# ---------------------------------------------------------------- the gait clock


def leg_phases(episode_time: torch.Tensor, gait: GaitConfig) -> torch.Tensor:
    """(N,) seconds since the episode began -> (N, 2) [left, right] phases in [0, 1)."""
    left = torch.remainder(episode_time, gait.period) / gait.period
    right = torch.remainder(left + gait.right_offset, 1.0)
    return torch.stack([left, right], dim=-1)


def in_stance(phases: torch.Tensor, gait: GaitConfig) -> torch.Tensor:
    """(N, 2) bool: each leg's phase is in its stance part."""
    return phases < gait.stance_fraction


def phase_features(episode_time: torch.Tensor, gait: GaitConfig) -> torch.Tensor:
    """The actor's clock (N, 2): sin and cos of 2π × the left leg's phase."""
    angle = 2.0 * math.pi * leg_phases(episode_time, gait)[:, 0]
    return torch.stack([torch.sin(angle), torch.cos(angle)], dim=-1)


def _gait(ctx: RewardContext) -> GaitConfig:
    return getattr(ctx.cfg, "gait", None) or GaitConfig()


# ---------------------------------------------------------------- reward terms (new to URG)


def urg_lin_vel_z(ctx: RewardContext) -> torch.Tensor:
    """Vertical base velocity squared (pelvis frame)."""
    return ctx.state.base_lin_vel[:, 2] ** 2


def urg_ang_vel_xy(ctx: RewardContext) -> torch.Tensor:
    """Roll and pitch rates squared (pelvis frame)."""
    return torch.sum(ctx.state.base_ang_vel[:, :2] ** 2, dim=1)


@lru_cache(maxsize=8)
def _leg_ids(device: torch.device) -> torch.Tensor:
    """Motor-order indices of the 12 leg joints: URG's H1-2 model (its 12-dof URDF, upper body
    welded) has no other dofs, so its dof terms sum over these."""
    motors = load_figures().motor_order
    return torch.tensor([motors.index(j) for j in leg_joints()], device=device)


def urg_dof_vel(ctx: RewardContext) -> torch.Tensor:
    """‖q̇‖² of the leg joints (DBHL's joint_velocity, over URG's dofs)."""
    qd = ctx.state.qd
    return torch.sum(qd[:, _leg_ids(qd.device)] ** 2, dim=1)


def urg_dof_acc(ctx: RewardContext) -> torch.Tensor:
    """‖q̈‖² of the leg joints over the control step."""
    acc = ctx.joint_acc
    return torch.sum(acc[:, _leg_ids(acc.device)] ** 2, dim=1)


def urg_dof_pos_limits(ctx: RewardContext) -> torch.Tensor:
    """Leg angles outside the soft limits, summed (DBHL's joint_position_limit, URG's dofs)."""
    ids = _leg_ids(ctx.state.q.device)
    q, lim = ctx.state.q[:, ids], ctx.soft_limits[ids]
    return torch.sum(torch.clamp(lim[:, 0] - q, min=0) + torch.clamp(q - lim[:, 1], min=0), dim=1)


def urg_action_rate(ctx: RewardContext) -> torch.Tensor:
    """‖a_t − a_{t−1}‖² (first difference only; DBHL's action_smoothness adds the second)."""
    return torch.sum((ctx.actions - ctx.last_actions) ** 2, dim=1)


def urg_alive(ctx: RewardContext) -> torch.Tensor:
    return torch.ones_like(ctx.base_height)


@lru_cache(maxsize=8)
def _hip_roll_yaw_ids(device: torch.device) -> torch.Tensor:
    motors = load_figures().motor_order
    ids = [i for i, j in enumerate(motors) if "hip_roll" in j or "hip_yaw" in j]
    return torch.tensor(ids, device=device)


def urg_hip_pos(ctx: RewardContext) -> torch.Tensor:
    """Squared hip roll and hip yaw angles of both legs (their default is 0)."""
    q = ctx.state.q
    return torch.sum(q[:, _hip_roll_yaw_ids(q.device)] ** 2, dim=1)


def urg_contact_no_vel(ctx: RewardContext) -> torch.Tensor:
    """Squared sole velocity (all three axes) of the feet in contact."""
    speed2 = torch.sum(ctx.state.sole_vel**2, dim=2)
    return torch.sum(speed2 * ctx.contact, dim=1)


def urg_feet_swing_height(ctx: RewardContext) -> torch.Tensor:
    """Σ over feet not in contact of (foot height − 0.08 m)², the foot height at URG's point."""
    cfg = ctx.cfg
    height = ctx.sole_height + getattr(cfg, "swing_origin_above_sole", 0.0)
    return torch.sum((height - cfg.swing_height) ** 2 * ~ctx.contact, dim=1)


def urg_contact(ctx: RewardContext) -> torch.Tensor:
    """Per foot 1 when its contact matches its phase (stance ↔ contact), summed: 0, 1 or 2."""
    gait = _gait(ctx)
    stance = in_stance(leg_phases(ctx.episode_time, gait), gait)
    return torch.sum(stance == ctx.contact, dim=1).to(ctx.base_height.dtype)


URG_REWARD_TERMS: dict[str, RewardFn] = {
    fn.__name__: fn for fn in (
        urg_lin_vel_z, urg_ang_vel_xy, urg_dof_vel, urg_dof_acc, urg_action_rate,
        urg_dof_pos_limits, urg_alive, urg_hip_pos, urg_contact_no_vel, urg_feet_swing_height,
        urg_contact,
    )
}


# ---------------------------------------------------------------- observations


def urg_actor_terms(cfg: UrgObservationConfig, num_joints: int = 12) -> tuple[obs.ObsTerm, ...]:
    """The actor's 47 (12 action joints): ω·0.25, g, command·[2, 2, 0.25], q − q0, q̇·0.05,
    last action, [sin, cos] of the gait phase; + the height field if `actor_height_field`."""
    h, n = cfg.history, num_joints
    terms = (
        obs.ObsTerm(obs.BASE_ANG_VEL, 3, "axial", scale=cfg.ang_vel_scale,
                    noise=cfg.ang_vel_noise, history=h,
                    description="pelvis angular velocity in the pelvis frame (rad/s)"),
        obs.ObsTerm(obs.PROJECTED_GRAVITY, 3, "polar", scale=cfg.gravity_scale,
                    noise=cfg.gravity_noise, history=h,
                    description="unit gravity direction in the pelvis frame"),
        obs.ObsTerm(obs.COMMAND, 3, "command", scale=cfg.command_scale,
                    description="commanded [v_x, v_y, w_z] (m/s, m/s, rad/s)"),
        obs.ObsTerm(obs.JOINT_POS, n, "joint", scale=cfg.joint_pos_scale,
                    noise=cfg.joint_pos_noise, history=h,
                    description="q - q_default of the action joints (rad)"),
        obs.ObsTerm(obs.JOINT_VEL, n, "joint", scale=cfg.joint_vel_scale,
                    noise=cfg.joint_vel_noise, history=h,
                    description="joint velocities of the action joints (rad/s)"),
        obs.ObsTerm(obs.LAST_ACTION, n, "joint", scale=cfg.action_scale,
                    noise=cfg.action_noise, history=h,
                    description="previous policy action (unscaled network output)"),
        # the mirror swaps the legs, i.e. shifts the left phase by half a period: (sin, cos)
        # -> (-sin, -cos), exactly a `signed` term
        obs.ObsTerm(GAIT_PHASE, 2, "signed",
                    description="[sin, cos] of 2π × the left leg's gait phase"),
    )
    if cfg.actor_height_field:
        terms = (*terms, obs.height_scan_term(cfg.height_scan))
    return terms


def urg_critic_terms(cfg: UrgObservationConfig, num_joints: int = 12) -> tuple[obs.ObsTerm, ...]:
    """The actor's 47 (noise-free), the base linear velocity, then the height field: 237."""
    actor = tuple(t for t in urg_actor_terms(cfg, num_joints) if t.name != obs.HEIGHT_SCAN)
    lin_vel = obs.ObsTerm(BASE_LIN_VEL, 3, "polar", scale=cfg.base_lin_vel_scale,
                          description="pelvis linear velocity in the pelvis frame (m/s)")
    return (*actor, lin_vel, obs.height_scan_term(cfg.height_scan))


def urg_groups(cfg: UrgObservationConfig, joint_map: MirrorMap
               ) -> tuple[obs.ObsGroup, obs.ObsGroup]:
    """The `policy` (noisy) and `critic` (noise-free) groups over the action joints' map."""
    n = len(joint_map.joints)
    return (obs.ObsGroup("policy", urg_actor_terms(cfg, n), noise=True, joint_map=joint_map),
            obs.ObsGroup("critic", urg_critic_terms(cfg, n), noise=False, joint_map=joint_map))


def _observation_config(env: DbhlEnv) -> UrgObservationConfig:
    cfg = env.cfg.observations
    if not isinstance(cfg, UrgObservationConfig):
        raise DbhlError(f"the '{OBSERVATION_SET}' observation set takes a UrgObservationConfig; "
                        f"got {type(cfg).__name__}")
    return cfg


def _gait_of(env: DbhlEnv) -> GaitConfig:
    return getattr(env.cfg.rewards, "gait", None) or GaitConfig()


class UrgObservations:
    """URG's `policy` (47) and `critic` (237) groups over the env's action joints (the legs).

    The clock the actor sees is the one the rewards use (`cfg.rewards.gait`), read from the
    env's step counter: after step k of an episode both use t = k · dt.
    """

    def __init__(self, env: DbhlEnv) -> None:
        self.env = env
        self.cfg = cfg = _observation_config(env)
        self.gait = _gait_of(env)
        self.observed_joints = tuple(env.action_joints)  # q, q̇ and actions: the legs
        self.joint_map = mirror_map(self.observed_joints)
        self.groups = urg_groups(cfg, self.joint_map)
        self.manager = obs.ObservationManager(self.groups, env.num_envs, env.device, env.dtype,
                                              seed=env.cfg.seed + 1)
        self.manager.train(env.training)

    def layouts(self) -> dict[str, list[dict]]:
        return self.manager.layouts()

    def symmetry(self) -> SymmetryAugmentation:
        """Mirror augmentation of both groups and the 12 leg actions (rsl-rl's Symmetry)."""
        return SymmetryAugmentation({g.name: g for g in self.groups}, self.joint_map)

    def episode_time(self) -> torch.Tensor:
        return self.env.episode_length_buf.to(self.env.dtype) * self.env.dt

    def raw_terms(self, s: RobotState) -> dict[str, torch.Tensor]:
        env, ids = self.env, self.env.action_ids
        return {
            obs.BASE_ANG_VEL: s.base_ang_vel,
            obs.PROJECTED_GRAVITY: s.projected_gravity,
            obs.COMMAND: env.command,
            obs.JOINT_POS: s.q[:, ids] - env.default_q[ids],
            obs.JOINT_VEL: s.qd[:, ids],
            obs.LAST_ACTION: env.actions,
            GAIT_PHASE: phase_features(self.episode_time(), self.gait),
            BASE_LIN_VEL: s.base_lin_vel,
            obs.HEIGHT_SCAN: obs.height_scan_values(s.base_pos[:, 2], env.probe(s).scan,
                                                    self.cfg.height_scan.offset),
        }

    def compute(self, s: RobotState, reset_ids: torch.Tensor | None = None) -> TensorDict:
        if reset_ids is not None and len(reset_ids):
            self.manager.reset(reset_ids)
        return obs.make_tensordict(self.manager.compute(self.raw_terms(s)))


# ---------------------------------------------------------------- the task


def urg(*, actor_height_field: bool = False) -> TaskConfig:
    """The URG baseline: legs-only action, phase-based rewards, only-positive sum; DBHL's
    terrain, commands, terminations, randomization and physics."""
    register()
    return TaskConfig(
        name="urg",
        control=ControlConfig(action_scale=0.25, action_joints=leg_joints()),
        rewards=UrgRewardConfig(),
        observations=UrgObservationConfig(actor_height_field=actor_height_field),
        observation_set=OBSERVATION_SET,
    )


def register() -> None:
    """Put the URG reward terms and observation set where the env looks them up (idempotent)."""
    clash = [k for k in URG_REWARD_TERMS if REWARD_TERMS.get(k, URG_REWARD_TERMS[k])
             is not URG_REWARD_TERMS[k]]
    if clash:
        raise DbhlError(f"reward terms {clash} are already registered by another module")
    REWARD_TERMS.update(URG_REWARD_TERMS)
    OBSERVATION_SETS[OBSERVATION_SET] = UrgObservations


register()
