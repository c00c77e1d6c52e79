"""What an evaluation runs: terrains, widths, episodes, the simulator's settings.

The paper's hard setting (Sec. IV, Table I): a narrow flat path with random pushes up to
0.6 m/s, a slope of gradient 0.2, stairs of 0.08 m rise, each at widths 0.25 / 0.30 / 0.35 m;
in MuJoCo 100 episodes of 25 s at a 0.3 m/s heading command. Success = x-displacement >= 4 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from dbhl.errors import DbhlError, check_choice, check_range
from dbhl.terrain.tracks import HARD_SLOPE, HARD_STEP_HEIGHT, TRACK_WIDTHS

TERRAINS = ("flat", "slope", "stairs")  # the paper's three (flat = with pushes)
EXTRA_TERRAINS = ("planar",)  # plain ground over the whole tile (no pit), width ignored
MIN_WIDTH, MAX_WIDTH = 0.15, 1.0  # the widths a tile's platforms admit
SIMS = ("eval", "train")
SUCCESS_DISTANCE = 4.0  # m of x-displacement (paper)
MAX_LATENCY_MS = 100.0  # observation-to-action latency, ms
MAX_START_NOISE = 0.5  # rad, uniform noise on the joint angles at spawn


def latency_steps(latency_ms: float, timestep: float) -> int:
    """The latency in whole physics steps: `latency_ms` / dt rounded to the nearest step, halves
    up (1 ms at dt 0.002 s is 1 step, 0.9 ms 0 steps; at dt 0.005 s 7.5 ms is 2 steps)."""
    check_range("latency_ms", latency_ms, 0.0, MAX_LATENCY_MS)
    return int(math.floor(latency_ms / 1000.0 / timestep + 0.5 + 1e-9))


@dataclass(frozen=True)
class PushConfig:
    """Random pushes: a velocity change of the pelvis, every Exp(mean_interval_s) seconds, each
    horizontal component ~ U(-max_velocity, max_velocity) (the paper's push randomization)."""

    max_velocity: float = 0.6  # m/s
    mean_interval_s: float = 6.0

    def __post_init__(self) -> None:
        check_range("push.max_velocity", self.max_velocity, 0.0, 10.0)
        check_range("push.mean_interval_s", self.mean_interval_s, 0.0, 1e6, low_open=True)


NO_PUSH = PushConfig(max_velocity=0.0)  # evaluations with pushes off


@dataclass(frozen=True)
class SimSettings:
    """The simulator the evaluation runs: `eval` = Unitree's sim-to-sim (dt 0.002, 10 substeps
    per 50 Hz control step); `train` = the policy's own training settings (from its contract)."""

    timestep: float
    substeps: int
    duration_s: float
    speed: float  # m/s heading command


def sim_settings(name: str, contract: dict, *, duration_s: float | None = None,
                 speed: float | None = None, timestep: float | None = None) -> SimSettings:
    check_choice("sim", name, SIMS)
    control_dt = float(contract["control_dt"])
    if name == "train":
        dt, dur, v = float(contract["physics_dt"]), 20.0, 0.5
    else:
        dt, dur, v = 0.002, 25.0, 0.3
    dt = dt if timestep is None else timestep
    check_range("timestep", dt, 0.0, control_dt, low_open=True)
    substeps = round(control_dt / dt)
    if abs(substeps * dt - control_dt) > 1e-9:
        raise DbhlError(f"timestep {dt} does not divide the policy's control dt {control_dt}")
    return SimSettings(dt, substeps, dur if duration_s is None else duration_s,
                       v if speed is None else speed)


@dataclass(frozen=True)
class EvalConfig:
    terrains: tuple[str, ...] = TERRAINS
    widths: tuple[float, ...] = TRACK_WIDTHS
    episodes: int = 100
    sim: str = "eval"
    duration_s: float | None = None  # None: the sim's default (eval 25 s, train 20 s)
    speed: float | None = None  # None: the sim's default (eval 0.3, train 0.5 m/s)
    slope: float = HARD_SLOPE
    step_height: float = HARD_STEP_HEIGHT
    push: PushConfig = field(default_factory=PushConfig)
    seed: int = 0
    nthread: int = 0
    latency_ms: float = 0.0  # the action from the observation at t is applied at t + latency
    start_noise: float = 0.0  # rad: joint angles at spawn = default + U(-R, R)
    leg_collision: bool = False  # the legs collide with each other (RobotModelConfig)
    leg_gap: bool = False  # also measure how close the legs' shapes come (rollout.LegGap)

    def __post_init__(self) -> None:
        if not self.terrains or not self.widths:
            raise DbhlError("give at least one terrain and one width")
        for t in self.terrains:
            check_choice("terrain", t, TERRAINS + EXTRA_TERRAINS)
        for w in self.widths:
            check_range("width", w, MIN_WIDTH, MAX_WIDTH)
        check_range("episodes", self.episodes, 1, 100_000)
        check_choice("sim", self.sim, SIMS)
        if self.duration_s is not None:
            check_range("duration", self.duration_s, 0.0, 3600.0, low_open=True)
        if self.speed is not None:
            check_range("speed", self.speed, -1.0, 2.0)
        check_range("latency_ms", self.latency_ms, 0.0, MAX_LATENCY_MS)
        check_range("start_noise", self.start_noise, 0.0, MAX_START_NOISE)
