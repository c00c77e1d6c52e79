"""The task's typed configuration, readable top to bottom (legged_gym style).

Every value can be overridden by dataclasses.replace (the CLI's dotted overrides use the same
paths, e.g. rewards.weights.zmp). Reward weights are in `RewardConfig.weights`, one entry per term,
in the order the terms reach the learner.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from dbhl.errors import DbhlError, check_choice, check_range
from dbhl.sim.warp import DEFAULT_NCONMAX, DEFAULT_NJMAX
from dbhl.task.curriculum import TrainingCurriculumConfig
from dbhl.task.observations import ObservationConfig
from dbhl.task.randomization import RandomizationConfig
from dbhl.terrain.config import GridConfig


def _check_pair(param: str, pair: tuple[float, float]) -> None:
    if len(pair) != 2 or pair[0] > pair[1]:
        raise DbhlError(f"{param}={pair}; allowed: a pair (low, high) with low <= high")


@dataclass(frozen=True)
class SimConfig:
    timestep: float = 0.005  # s, physics step
    substeps: int = 4  # physics steps per control step: 50 Hz control
    nthread: int = 0  # CPU backend threads (0: all cores)
    leg_collision: bool = False  # the legs collide with each other (RobotModelConfig)
    # MuJoCo Warp only: constraint rows and contacts allocated per world (dbhl.sim.warp); a
    # world that runs out is reset as unstable and counted (Sim/overflow_total)
    njmax: int = DEFAULT_NJMAX
    nconmax: int = DEFAULT_NCONMAX

    def __post_init__(self) -> None:
        check_range("sim.timestep", self.timestep, 0.0, 0.1, low_open=True)
        check_range("sim.substeps", self.substeps, 1, 1000)
        check_range("sim.nthread", self.nthread, 0, 1024)
        check_range("sim.njmax", self.njmax, 1, 100_000)
        check_range("sim.nconmax", self.nconmax, 1, 100_000)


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
    # True: worlds on a path tile (flat, slope, stairs) draw forward commands only — v_x from
    # the range's non-negative part, v_y = 0 — and planar tiles keep the full range. A blind
    # robot asked to side-step on a 0.3 m path can only step off it, and those episodes move
    # the terrain curriculum down whatever the path's width (docs/task.md). False: the paper's.
    forward_on_paths: bool = False
    # with forward_on_paths: path worlds draw v_x from the whole range (v_y stays 0), and those
    # asked to walk backward spawn mirrored on the far platform, so they walk the path back (every
    # path tile is symmetric in x). A kick against the walking direction is caught by a step back,
    # which forward-only path commands never train (docs/results.md). False: v_x >= 0 on paths
    backward_on_paths: bool = False
    # share of episodes, on every tile, whose command is exactly zero (Isaac Lab's
    # rel_standing_envs): a uniform v_x range asks a forward-only path world to stand in few
    # episodes, and a policy trained so walks on at a zero command (docs/results.md)
    stand_share: float = 0.0

    def __post_init__(self) -> None:
        _check_pair("commands.vx", self.vx)
        _check_pair("commands.vy", self.vy)
        check_range("commands.stand_share", self.stand_share, 0.0, 1.0)
        check_range("commands.max_yaw_rate", self.max_yaw_rate, 0.0, 100.0)


@dataclass(frozen=True)
class TerminationConfig:
    episode_length_s: float = 20.0
    max_tilt: float = 1.0  # rad between the pelvis z axis and the world vertical
    min_base_height: float = 0.4  # m of pelvis above the walkway under it (sitting)
    body_contact_ends: bool = True  # pelvis or upper body touching the terrain is a fall
    foot_drop: float = 0.25  # m a sole may sink below the walkway top before it counts as off

    def __post_init__(self) -> None:
        check_range("terminations.episode_length_s", self.episode_length_s, 0.0, 1e6,
                    low_open=True)
        check_range("terminations.max_tilt", self.max_tilt, 0.0, 3.2, low_open=True)


@dataclass(frozen=True)
class CurriculumConfig:
    enabled: bool = True
    max_init_level: int = 2  # new worlds start on levels 0..max_init_level (widths 1.0-0.92 m)
    # share of resets that move the world to a level drawn from the whole grid, whatever it
    # walked: the promotion rule alone can keep a run's worlds on the wide levels, so it never
    # trains on the narrow paths it is tested on (docs/results.md). 0: legged_gym's rule only
    random_share: float = 0.0
    # the pushes' ramp over the levels (training only): a world's kicks are scaled by
    # push_scale_start at level 0, rising linearly to 1 at level push_full_level and above, so
    # that the pushes, which end most episodes on the wide levels, grow with the narrowing
    # instead of holding the worlds there (docs/task.md). push_full_level 0: full on every level
    push_scale_start: float = 1.0
    push_full_level: int = 0
    # the same ramp for every other Table II row (gains, masses, payload, CoM, friction, delay,
    # torque RFI): each world's draw, about the nominal model, is scaled by rows_scale_start at
    # level 0, rising to the full range at rows_full_level; 0: the full rows on every level
    rows_scale_start: float = 1.0
    rows_full_level: int = 0
    grid: GridConfig = field(default_factory=GridConfig)

    def __post_init__(self) -> None:
        check_range("curriculum.random_share", self.random_share, 0.0, 1.0)
        check_range("curriculum.push_scale_start", self.push_scale_start, 0.0, 1.0)
        check_range("curriculum.push_full_level", self.push_full_level, 0, 10**6)
        check_range("curriculum.rows_scale_start", self.rows_scale_start, 0.0, 1.0)
        check_range("curriculum.rows_full_level", self.rows_full_level, 0, 10**6)


@dataclass(frozen=True)
class ResetConfig:
    joint_noise: float = 0.05  # rad, uniform, added to the default pose at spawn


# Weights are multiplied by the control dt (legged_gym convention), so they read per second.
# Tracking is the largest positive term and a fall costs a one-off termination penalty instead
# of a per-second alive bonus: with alive at 4/s standing still out-earned walking (docs/task.md).
DEFAULT_WEIGHTS: dict[str, float] = {
    # task
    "lin_vel_tracking": 2.0,
    "ang_vel_tracking": 1.0,
    "low_speed": -0.5,
    "stand_still": 0.0,  # not in Table III; off by default (rewards.stand_still)
    # gait
    "zmp": 0.5,
    "feet_air_time": 1.0,
    "feet_contact": 0.3,
    "feet_separation": -10.0,
    "feet_slippage": -0.25,
    "feet_height": -10.0,
    "base_height": -10.0,
    "feet_edge_distance": -20.0,
    "path_offset": 0.0,  # not in Table III; off by default (rewards.path_offset)
    "capture_point": 0.0,  # not in Table III; off by default (rewards.capture_point)
    "capture_stance": 0.0,  # not in Table III; off by default (rewards.capture_stance)
    # regularization
    "angular_momentum": 0.25,
    "orientation": -1.0,
    "base_acceleration": -0.002,
    "action_smoothness": -0.01,
    "action_closeness": -0.05,
    "torque": -1e-5,
    "joint_velocity": -1e-3,
    "joint_position_limit": -5.0,
    "collision": -1.0,
    # survival (not in Table III; see rewards.alive and rewards.termination)
    "alive": 0.0,
    "termination": -200.0,
}

AIR_TIME_MODES: tuple[str, ...] = ("single_stance", "touchdown")


@dataclass(frozen=True)
class RewardConfig:
    weights: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_WEIGHTS))
    tracking_sigma: float = 0.25  # exp(-err^2 / sigma) for velocity tracking
    zmp_scale: float = 0.05  # r_zmp = exp(-d / 0.05) (paper Eq. 7)
    angular_momentum_scale: float = 5.0  # r_AM = exp(-|L| / 5) (paper Eq. 8)
    air_time_target: float = 0.4  # s
    # "single_stance": while one foot is up, the shorter of the two feet's current phase
    # times, clipped at the target (a positive, dense term: any step pays); "touchdown":
    # legged_gym's (air time - target) at each touch-down (short first steps are penalized)
    air_time_mode: str = "single_stance"
    swing_height: float = 0.08  # m of sole above the terrain at mid-swing (Unitree RL Gym)
    base_height_target: float = 1.0  # m above the terrain under the pelvis
    feet_min_separation: float = 0.10  # m lateral, in the base frame (soles are 0.086 wide)
    feet_max_separation: float = 0.35
    # None: the lateral floor holds wherever the feet are. A length (m, e.g. the 0.26 m sole):
    # the floor holds only while the soles are less than it apart fore and aft, so feet in line
    # (one ahead of the other, not crossed) go free: the stance a catch on a narrow path ends in
    feet_inline_gap: float | None = None
    edge_margin: float = 0.06  # m from a sole centre to the walkway edge before a penalty
    capture_margin: float = 0.05  # m from the capture point to the walkway edge (capture_point)
    # m sideways from the capture point to a standing sole's centre before capture_stance charges
    # it: soles 0.12 m apart about the capture point go free (the floor is 0.10 m)
    capture_stance_reach: float = 0.06
    soft_joint_limit: float = 0.9  # fraction of the joint range
    low_speed_fraction: float = 0.5  # |v_x| below this fraction of the command is "low"
    moving_command: float = 0.1  # m/s: below it the robot is asked to stand
    # s after each push during which stand_still does not charge, so that a kicked robot asked
    # to stand may step to catch itself; 0: it charges always
    stand_still_grace: float = 0.0
    only_positive: bool = False  # clip the summed reward at 0 (legged_gym; the URG baseline)

    def __post_init__(self) -> None:
        for name in ("tracking_sigma", "zmp_scale", "angular_momentum_scale"):
            check_range(f"rewards.{name}", getattr(self, name), 0.0, 1e6, low_open=True)
        check_choice("rewards.air_time_mode", self.air_time_mode, AIR_TIME_MODES)
        check_range("rewards.capture_margin", self.capture_margin, -1.0, 1.0)
        check_range("rewards.capture_stance_reach", self.capture_stance_reach, 0.0, 1.0)
        check_range("rewards.stand_still_grace", self.stand_still_grace, 0.0, 1e3)
        if self.feet_inline_gap is not None:
            check_range("rewards.feet_inline_gap", self.feet_inline_gap, 0.0, 2.0)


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
    training_curriculum: TrainingCurriculumConfig = field(
        default_factory=TrainingCurriculumConfig)
    reset: ResetConfig = field(default_factory=ResetConfig)
    rewards: RewardConfig = field(default_factory=RewardConfig)
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    observations: ObservationConfig = field(default_factory=ObservationConfig)
    track: str | None = None  # a named evaluation track instead of the curriculum grid
    # which observation builder makes the `policy` and `critic` groups (dbhl.task.observe)
    observation_set: str = "dbhl"
