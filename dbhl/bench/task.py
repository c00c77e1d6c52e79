"""Task throughput: the full environment (observations, every reward, randomization on, random
actions) against bare `mujoco.batch` physics of the same worlds (the env's model with the env's
per-world randomized fields, its spawn states, PD targets of the same distribution), measured in
the same run.

The two take turns in blocks of control steps so machine-load drift hits both alike. The
task's wall time is split into physics (the backend's step calls) and the rest (task).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from dbhl.bench.physics import BenchConfig, RawBatchLoop
from dbhl.task.env import DbhlEnv
from dbhl.task.registry import make_task_config

ACTION_STD = 0.5  # random actions, N(0, 0.5^2) per joint


@dataclass(frozen=True)
class TaskBenchConfig:
    task: str = "dbhl"
    num_worlds: int = 512
    blocks: int = 4  # turns each
    block_steps: int = 25  # control steps per turn
    warmup: int = 5
    seed: int = 0


class _Timed:
    """Wraps the backend's step to accumulate the seconds spent in physics."""

    def __init__(self, step) -> None:
        self.step, self.seconds = step, 0.0

    def __call__(self, *args, **kwargs):
        start = time.perf_counter()
        out = self.step(*args, **kwargs)
        self.seconds += time.perf_counter() - start
        return out


def run_task_bench(cfg: TaskBenchConfig | None = None) -> dict:
    cfg = cfg or TaskBenchConfig()
    env = DbhlEnv(make_task_config(cfg.task, num_envs=cfg.num_worlds, seed=cfg.seed))
    spawn = env.sim.qpos.numpy().copy()  # every world at its spawn point
    timed = _Timed(env.sim.step)
    env.sim.step = timed
    gen = torch.Generator().manual_seed(cfg.seed)

    # the floor: the env's own randomized worlds from their spawn states, PD targets drawn like
    # the env's random actions (default + action_scale * N(0, 0.5^2))
    rng = np.random.default_rng(cfg.seed)
    default = env.default_q.double().numpy()
    scale = env.cfg.control.action_scale * ACTION_STD
    targets = default + scale * rng.standard_normal((cfg.block_steps, cfg.num_worlds,
                                                     len(default)))
    floor = BenchConfig(num_worlds=cfg.num_worlds, nthread=env.cfg.sim.nthread,
                        substeps=env.cfg.sim.substeps)
    raw = RawBatchLoop(env.model, floor, spawn, targets)
    for name, values in env.sim.per_world_fields.items():
        raw.batch.expand(name)[:] = values.numpy()
    raw.batch.set_const()

    def raw_block(steps: int) -> float:
        raw.reset()
        start = time.perf_counter()
        for k in range(steps):
            raw.control_step(k % cfg.block_steps)
        return time.perf_counter() - start

    def task_block(steps: int) -> float:
        start = time.perf_counter()
        for _ in range(steps):
            env.step(ACTION_STD * torch.randn(cfg.num_worlds, env.num_actions, generator=gen))
        return time.perf_counter() - start

    task_block(cfg.warmup)
    raw_block(cfg.warmup)
    timed.seconds = 0.0
    task_t = raw_t = 0.0
    for b in range(cfg.blocks):
        first, second = (task_block, raw_block) if b % 2 == 0 else (raw_block, task_block)
        t1, t2 = first(cfg.block_steps), second(cfg.block_steps)
        task_t += t1 if first is task_block else t2
        raw_t += t2 if first is task_block else t1
    env_steps = cfg.blocks * cfg.block_steps * cfg.num_worlds
    task_rate, raw_rate = env_steps / task_t, env_steps / raw_t
    return {
        "task_steps_per_s": task_rate,
        "raw_steps_per_s": raw_rate,
        "ratio": task_rate / raw_rate,
        "task": cfg.task,
        "num_worlds": cfg.num_worlds,
        "substeps": env.cfg.sim.substeps,
        "physics_fraction": timed.seconds / task_t,
        "task_fraction": 1.0 - timed.seconds / task_t,
        "unstable_worlds": env.unstable_total,
        "mean_terrain_level": env.mean_terrain_level,
    }


def format_task_table(r: dict) -> str:
    return "\n".join([
        f"task {r['task']}: {r['num_worlds']} worlds, {r['substeps']} substeps per env step, "
        "random actions, randomization on",
        "",
        "| loop | env steps/s | ratio to floor |",
        "|---|---:|---:|",
        f"| bare mujoco.batch physics, same worlds (floor) | {r['raw_steps_per_s']:,.0f} | 1.000 |",
        f"| dbhl task (obs, rewards, DR) | {r['task_steps_per_s']:,.0f} | {r['ratio']:.3f} |",
        "",
        f"task wall time: physics {100 * r['physics_fraction']:.0f} %, "
        f"task code {100 * r['task_fraction']:.0f} %",
    ])
