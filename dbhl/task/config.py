"""The task's typed configuration, readable top to bottom (legged_gym style).

Every value can be overridden by dataclasses.replace (the CLI's dotted overrides use the same
paths, e.g. rewards.weights.zmp). Reward weights are in `RewardConfig.weights`, one entry per term,
in the order the terms reach the learner.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from dbhl.terrain.config import GridConfig


@dataclass(frozen=True)
class SimConfig:
    timestep: float = 0.005  # s, physics step
    substeps: int = 4  # physics steps per control step: 50 Hz control
    nthread: int = 0  # CPU backend threads (0: all cores)


@dataclass(frozen=True)
class ControlConfig:
    action_scale: float = 0.25  # PD target offset = scale * action (Unitree RL Gym's)
    action_clip: float = 10.0
    # the joints the policy drives, in action order; None = all 21 controlled joints
    action_joints: tuple[str, ...] | None = None


@dataclass(frozen=True)
class CommandConfig:
    vx: tuple[float, float] = (-0.5, 1.0)  # m/s, drawn once per episode
    vy: tuple[float, float] = (-0.2, 0.2)
    heading_gain: float = 0.5  # yaw rate = clip(gain * heading error, ±max)
    max_yaw_rate: float = 1.0


@dataclass(frozen=True)
class TerminationConfig:
    episode_length_s: float = 20.0
    max_tilt: float = 1.0  # rad between the pelvis z axis and the world vertical
    min_base_height: float = 0.4  # m of pelvis above the walkway under it (sitting)
    body_contact_ends: bool = True  # pelvis or upper body touching the terrain is a fall
    foot_drop: float = 0.25  # m a sole may sink below the walkway top before it counts as off


@dataclass(frozen=True)
class CurriculumConfig:
    enabled: bool = True
    max_init_level: int = 5  # new worlds start on levels 0..max_init_level
    grid: GridConfig = field(default_factory=GridConfig)


@dataclass(frozen=True)
class ResetConfig:
    joint_noise: float = 0.05  # rad, uniform, added to the default pose at spawn


# Weights are multiplied by the control dt (legged_gym convention), so they read per second.
DEFAULT_WEIGHTS: dict[str, float] = {
    # task
    "lin_vel_tracking": 1.5,
    "ang_vel_tracking": 0.5,
    "low_speed": -0.5,
    # gait
    "zmp": 1.0,
    "feet_air_time": 1.0,
    "feet_contact": 0.3,
    "feet_separation": -10.0,
    "feet_slippage": -0.25,
    "feet_height": -10.0,
    "base_height": -10.0,
    "feet_edge_distance": -20.0,
    # regularization
    "angular_momentum": 0.5,
    "orientation": -1.0,
    "base_acceleration": -0.002,
    "action_smoothness": -0.01,
    "action_closeness": -0.05,
    "torque": -1e-5,
    "joint_velocity": -1e-3,
    "joint_position_limit": -5.0,
    "collision": -1.0,
}


@dataclass(frozen=True)
class RewardConfig:
    weights: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_WEIGHTS))
    tracking_sigma: float = 0.25  # exp(-err^2 / sigma) for velocity tracking
    zmp_scale: float = 0.05  # r_zmp = exp(-d / 0.05) (paper Eq. 7)
    angular_momentum_scale: float = 5.0  # r_AM = exp(-|L| / 5) (paper Eq. 8)
    air_time_target: float = 0.4  # s
    swing_height: float = 0.08  # m of sole above the terrain at mid-swing (Unitree RL Gym)
    base_height_target: float = 1.0  # m above the terrain under the pelvis
    feet_min_separation: float = 0.10  # m lateral, in the base frame (soles are 0.086 wide)
    feet_max_separation: float = 0.35
    edge_margin: float = 0.06  # m from a sole centre to the walkway edge before a penalty
    soft_joint_limit: float = 0.9  # fraction of the joint range
    low_speed_fraction: float = 0.5  # |v_x| below this fraction of the command is "low"
    moving_command: float = 0.1  # m/s: below it the robot is asked to stand


@dataclass(frozen=True)
class TaskConfig:
    name: str = "dbhl"
    robot: str = "h1_2"
    num_envs: int = 512
    seed: int = 0
    sim: SimConfig = field(default_factory=SimConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    commands: CommandConfig = field(default_factory=CommandConfig)
    terminations: TerminationConfig = field(default_factory=TerminationConfig)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    reset: ResetConfig = field(default_factory=ResetConfig)
    rewards: RewardConfig = field(default_factory=RewardConfig)
    # filled by the randomization and observation modules' own configs
    randomization: object | None = None
    observations: object | None = None
    track: str | None = None  # a named evaluation track instead of the curriculum grid
