"""`dbhl play`: step the task with a policy and watch world 0 (viewer) or record it (mp4).

Import `dbhl.viz.gl` and call `choose_gl_backend()` before this module when rendering
offscreen: importing it imports mujoco, which fixes the GL backend.
"""

from __future__ import annotations

import copy
import json
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import mujoco
import numpy as np
import torch

from dbhl.errors import DbhlError, check_choice, check_range
from dbhl.runtime.contract import load_policy
from dbhl.viz.gl import has_display
from dbhl.viz.overlay import zmp_markers
from dbhl.viz.policies import OnnxActor, Policy, check_policy, is_policy_path, make_policy
from dbhl.viz.sinks import VideoSink, ViewerSink
from dbhl.viz.video import check_video_path, check_video_support

MAX_SIZE = 4096


@dataclass(frozen=True)
class PlayConfig:
    task: str = "dbhl"
    policy: str = "zero"
    video: str | None = None
    track: str | None = None
    seconds: float = 10.0
    worlds: int = 1
    seed: int = 0
    width: int = 640
    height: int = 480
    speed: float | None = None  # a fixed heading command (m/s); None: the task's random ones
    leg_collision: bool = False  # the legs collide with each other (RobotModelConfig)
    # the nominal model: no pushes and no other domain randomization (Table II), as dbhl eval's
    # named tracks; by default the task's own, which an evaluation env keeps at full strength
    nominal: bool = False


@dataclass
class PlayResult:
    steps: int
    seconds: float
    worlds: int
    distance_x: float  # world 0, m, summed over its episodes
    mean_distance_x: float  # over worlds
    falls: int  # dones that were not time-outs, all worlds
    frames: int
    video: Path | None


MIN_SPEED, MAX_SPEED = -1.0, 2.0  # m/s heading command, as dbhl eval's --speed


# ---------------------------------------------------------------- input
def validate(cfg: PlayConfig) -> None:
    """Every bad input as a one-line DbhlError, before anything is built."""
    from dbhl.task.registry import task_names
    from dbhl.terrain import track_names

    if is_policy_path(cfg.policy):
        load_policy(cfg.policy)  # a missing or mismatched export fails here, in one line
    else:
        check_policy(cfg.policy)
    check_choice("task", cfg.task, task_names())
    if cfg.track is not None:
        check_choice("track", cfg.track, track_names())
    if not math.isfinite(cfg.seconds):
        raise DbhlError(f"--seconds {cfg.seconds} is out of range; allowed: > 0")
    check_range("--seconds", cfg.seconds, 0.0, math.inf, low_open=True)
    if cfg.worlds < 1:
        raise DbhlError(f"--worlds {cfg.worlds} is out of range; allowed: an integer >= 1")
    if cfg.speed is not None and not (math.isfinite(cfg.speed) and
                                      MIN_SPEED <= cfg.speed <= MAX_SPEED):
        raise DbhlError(f"--speed {cfg.speed} is out of range; allowed: [{MIN_SPEED:g}, "
                        f"{MAX_SPEED:g}] m/s (what dbhl eval accepts)")
    for name, size in (("--width", cfg.width), ("--height", cfg.height)):
        if not 16 <= size <= MAX_SIZE or size % 2:
            raise DbhlError(f"{name} {size} is out of range; allowed: an even integer in "
                            f"[16, {MAX_SIZE}]")
    if cfg.video is None:
        if not has_display():
            raise DbhlError("no display (DISPLAY is unset): pass --video OUT.mp4 to record "
                            "offscreen")
        return
    check_video_path(cfg.video)
    check_video_support()


def num_steps(seconds: float, dt: float) -> int:
    """Control steps covering `seconds` (at least one)."""
    return max(1, math.ceil(seconds / dt - 1e-9))


# ---------------------------------------------------------------- world 0 as an MjData
def build_env(cfg: PlayConfig):
    from dbhl.task.env import DbhlEnv
    from dbhl.task.randomization import RandomizationConfig
    from dbhl.task.registry import make_task_config

    task = make_task_config(cfg.task, num_envs=cfg.worlds, track=cfg.track, seed=cfg.seed)
    if cfg.speed is not None:
        task = replace(task, commands=replace(task.commands, vx=(cfg.speed, cfg.speed),
                                              vy=(0.0, 0.0)))
    if cfg.leg_collision:
        task = replace(task, sim=replace(task.sim, leg_collision=True))
    if cfg.nominal:
        task = replace(task, randomization=RandomizationConfig.off())
    return DbhlEnv(task, training=False)


def copy_world(env, model: mujoco.MjModel, data: mujoco.MjData, world: int = 0) -> None:
    """`world`'s state into `data`, forwarded (positions of every body, contacts)."""
    batch = getattr(env.sim, "batch", None)
    if batch is not None:  # the CPU backend: the batch's own state
        batch.get_data(world, data)
    else:  # any backend: the generalized state is enough to draw it
        data.qpos[:] = env.sim.qpos[world].detach().cpu().numpy()
        data.qvel[:] = env.sim.qvel[world].detach().cpu().numpy()
    mujoco.mj_forward(model, data)


def check_contract(env, policy) -> None:
    """An exported policy against the task it is played on, before a step: the check `dbhl
    eval` makes of the robot model (the contract's joints and PD gains,
    dbhl.runtime.gains.check_gains), then what play hands the policy straight from the task
    (its `policy` observations): the control dt, the action and observed joints and each
    observation term of the ONNX input."""
    from dbhl.runtime.gains import check_gains

    model = copy.copy(env.model)
    check_gains(model, policy)  # joints vs the model's actuators; aligns the gains on the copy
    task, c = env.cfg.name, policy.contract
    if not (np.array_equal(model.actuator_gainprm, env.model.actuator_gainprm)
            and np.array_equal(model.actuator_biasprm, env.model.actuator_biasprm)):
        raise DbhlError(f"the policy contract's PD gains are not task {task!r}'s, which play "
                        f"simulates (dbhl eval uses the contract's)")
    if abs(float(c["control_dt"]) - env.dt) > 1e-9:
        raise DbhlError(f"the policy contract's control_dt {c['control_dt']} is not task "
                        f"{task!r}'s {env.dt}")
    if list(c["actions"]["joints"]) != list(env.action_joints):
        raise DbhlError(f"the policy contract's action joints are not task {task!r}'s")
    own = json.loads(json.dumps(env.contract()))
    if list(c.get("observed_joints", [])) != own["observed_joints"]:
        raise DbhlError(f"the policy contract's observed joints are not task {task!r}'s")
    if list(c["onnx"]["groups"]) != ["policy"]:
        raise DbhlError(f"the policy reads the groups {c['onnx']['groups']}; play gives it "
                        f"task {task!r}'s 'policy' observations only")
    mine, theirs = c["observations"]["policy"], own["observations"]["policy"]
    for a, b in zip(mine, theirs, strict=False):
        if a != b:
            raise DbhlError(f"the policy contract's observation term {a['name']!r} is not task "
                            f"{task!r}'s {b['name']!r} (play feeds the task's observations to "
                            f"the policy)")
    if len(mine) != len(theirs):
        raise DbhlError(f"the policy contract has {len(mine)} observation terms; task "
                        f"{task!r} has {len(theirs)}")


# ---------------------------------------------------------------- bookkeeping
@dataclass
class PlayStats:
    worlds: int
    steps: int = 0
    falls: int = 0
    distance: torch.Tensor = field(init=False)

    def __post_init__(self) -> None:
        self.distance = torch.zeros(self.worlds, dtype=torch.float64)

    def record(self, x_before: torch.Tensor, x_after: torch.Tensor, dones: torch.Tensor,
               time_outs: torch.Tensor) -> None:
        """One control step: progress in x of worlds that were not reset, falls counted."""
        done = dones.cpu().bool()
        dx = (x_after - x_before).cpu().double()
        self.distance += torch.where(done, torch.zeros_like(dx), dx)
        self.falls += int((done & ~time_outs.cpu().bool()).sum())
        self.steps += 1


class RealTime:
    """Sleeps so that step k ends no earlier than k * dt after the start."""

    def __init__(self, dt: float, enabled: bool) -> None:
        self.dt, self.enabled, self.start = dt, enabled, time.perf_counter()

    def wait(self, step: int) -> None:
        if self.enabled:
            time.sleep(max(0.0, self.start + step * self.dt - time.perf_counter()))


# ---------------------------------------------------------------- the loop
def open_sink(cfg: PlayConfig, env, model: mujoco.MjModel, data: mujoco.MjData):
    pelvis = model.body("pelvis").id
    if cfg.video is None:
        return ViewerSink(model, data, pelvis_id=pelvis)
    return VideoSink(model, check_video_path(cfg.video), fps=1.0 / env.dt, width=cfg.width,
                     height=cfg.height, pelvis_id=pelvis)


def play_steps(env, policy: Policy, sink, model: mujoco.MjModel, data: mujoco.MjData,
               steps: int, pacer: RealTime, stats: PlayStats) -> None:
    """Step, record, show world 0; `stats` holds what was done if interrupted."""
    obs = env.get_observations()
    for k in range(1, steps + 1):
        if not sink.is_open():
            break
        x_before = env.state.base_pos[:, 0].clone()
        with torch.no_grad():
            obs, _, dones, extras = env.step(policy(obs))
        stats.record(x_before, env.state.base_pos[:, 0], dones, extras["time_outs"])
        with sink.lock():
            copy_world(env, model, data)
        # world 0 just reset: its ZMP belongs to the fallen state, not to the one drawn
        sink.show(data, None if bool(dones[0]) else zmp_markers(env))
        pacer.wait(k)


def run_play(cfg: PlayConfig, policy: Policy | None = None) -> PlayResult:
    """Build the env, step it `cfg.seconds` with the policy (by default cfg.policy), show or
    record world 0. Ctrl-C ends early and still reports (and closes the video)."""
    validate(cfg)
    onnx = None
    if policy is None and is_policy_path(cfg.policy):
        onnx = OnnxActor(cfg.policy)
        cfg = replace(cfg, task=onnx.task, speed=0.5 if cfg.speed is None else cfg.speed)
        policy = onnx
    env = build_env(cfg)
    if onnx is not None:
        check_contract(env, onnx.policy)
    policy = policy or make_policy(cfg.policy, env.num_actions, seed=cfg.seed)
    model = copy.copy(env.model)  # drawing copy: its offscreen buffer may be resized
    data = mujoco.MjData(model)
    copy_world(env, model, data)
    sink = open_sink(cfg, env, model, data)
    stats = PlayStats(env.num_envs)
    try:
        play_steps(env, policy, sink, model, data, num_steps(cfg.seconds, env.dt),
                   RealTime(env.dt, enabled=cfg.video is None), stats)
    except KeyboardInterrupt:
        pass
    finally:
        sink.close()
    return PlayResult(
        steps=stats.steps, seconds=stats.steps * env.dt, worlds=env.num_envs,
        distance_x=float(stats.distance[0]), mean_distance_x=float(stats.distance.mean()),
        falls=stats.falls, frames=sink.frames,
        video=Path(cfg.video) if cfg.video else None)


def summary(result: PlayResult) -> str:
    lines = [f"simulated {result.seconds:.2f} s ({result.steps} control steps, "
             f"{result.worlds} world{'s' if result.worlds > 1 else ''})",
             f"walked in x: {result.distance_x:+.2f} m (world 0)"]
    if result.worlds > 1:
        lines[-1] += f", {result.mean_distance_x:+.2f} m (mean over worlds)"
    lines.append(f"falls: {result.falls} (dones that were not time-outs)")
    if result.video is not None:
        lines.append(f"video: {result.video} ({result.frames} frames)")
    return "\n".join(lines)
