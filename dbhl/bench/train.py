"""Training throughput: end-to-end PPO iterations of the full task (collection + update) against
bare `mujoco.batch` physics of the same worlds, measured in the same run.

Each turn is one training iteration (num_steps_per_env control steps of every world, then the
update) and, in alternating order, the same number of control steps of the raw loop (the env's
model with its per-world randomized fields, from its spawn states, PD targets like the env's
random actions). The iteration's wall time is split into physics (the backend's step calls),
task (the rest of env.step: observations, rewards, resets, randomization), rollout (the policy
and value inference and the storage) and update (GAE and the PPO epochs).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from dbhl.bench.physics import BenchConfig, RawBatchLoop
from dbhl.bench.task import ACTION_STD, _Timed


@dataclass(frozen=True)
class TrainBenchConfig:
    task: str = "dbhl"
    num_worlds: int | None = None  # None: the task's default
    iterations: int = 3  # timed turns each
    warmup: int = 1  # untimed training iterations first
    device: str = "cpu"
    learner_overrides: dict[str, str] = field(default_factory=dict)


def run_train_bench(cfg: TrainBenchConfig | None = None) -> dict:
    from dbhl.learner.run import TrainingRun, TrainSettings

    cfg = cfg or TrainBenchConfig()
    settings = TrainSettings(task=cfg.task, num_envs=cfg.num_worlds, device=cfg.device,
                             learner_overrides=dict(cfg.learner_overrides))
    run = TrainingRun(settings, "unused", write=False)
    env, runner = run.env, run.runner
    n, steps = env.num_envs, runner.cfg["num_steps_per_env"]
    spawn = env.sim.qpos.numpy().copy()
    physics = _Timed(env.sim.step)
    env.sim.step = physics
    env_step = _Timed(env.step)
    env.step = env_step

    rng = np.random.default_rng(0)
    default = env.default_q.double().numpy()
    targets = default + env.cfg.control.action_scale * ACTION_STD * rng.standard_normal(
        (steps, n, len(default)))
    raw = RawBatchLoop(env.model, BenchConfig(num_worlds=n, nthread=env.cfg.sim.nthread,
                                              substeps=env.cfg.sim.substeps), spawn, targets)
    for name, values in env.sim.per_world_fields.items():
        raw.batch.expand(name)[:] = values.numpy()
    raw.batch.set_const()

    obs = env.get_observations()
    runner.alg.train_mode()

    def train_turn() -> tuple[float, float, float, float]:
        physics.seconds = env_step.seconds = 0.0
        nonlocal obs
        start = time.perf_counter()
        obs = runner._iteration(0, 0, 1, obs)
        total = time.perf_counter() - start
        collect, update = runner.last_times
        return total, physics.seconds, env_step.seconds - physics.seconds, update

    def raw_turn() -> float:
        raw.reset()
        start = time.perf_counter()
        for k in range(steps):
            raw.control_step(k)
        return time.perf_counter() - start

    for _ in range(cfg.warmup):
        train_turn()
        raw_turn()
    sums = np.zeros(4)
    raw_t = 0.0
    for i in range(cfg.iterations):
        if i % 2 == 0:
            sums += train_turn()
            raw_t += raw_turn()
        else:
            raw_t += raw_turn()
            sums += train_turn()
    total, phys, task, update = sums
    env_steps = cfg.iterations * steps * n
    e2e, floor = env_steps / total, env_steps / raw_t
    a = runner.cfg["algorithm"]
    return {
        "task": cfg.task, "num_worlds": n, "num_steps_per_env": steps,
        "epochs": a["num_learning_epochs"], "mini_batches": a["num_mini_batches"],
        "actor_hidden_dims": runner.cfg["actor"]["hidden_dims"],
        "critic_hidden_dims": runner.cfg["critic"]["hidden_dims"],
        "symmetry": bool(a.get("symmetry_cfg")), "torch_threads": torch.get_num_threads(),
        "train_steps_per_s": e2e, "raw_steps_per_s": floor, "ratio": e2e / floor,
        "split": {"physics": phys / total, "task": task / total,
                  "rollout": (total - phys - task - update) / total, "update": update / total},
    }


def format_train_table(r: dict) -> str:
    s = r["split"]
    return "\n".join([
        f"training {r['task']}: {r['num_worlds']} worlds x {r['num_steps_per_env']} steps per "
        f"iteration, {r['epochs']} epochs x {r['mini_batches']} mini-batches, actor "
        f"{r['actor_hidden_dims']}, critic {r['critic_hidden_dims']}, symmetry "
        f"{'on' if r['symmetry'] else 'off'}, {r['torch_threads']} torch threads",
        "",
        "| loop | env steps/s | ratio to floor |",
        "|---|---:|---:|",
        f"| bare mujoco.batch physics, same worlds (floor) | {r['raw_steps_per_s']:,.0f} | 1.000 |",
        f"| PPO training end to end (collection + update) | {r['train_steps_per_s']:,.0f} | "
        f"{r['ratio']:.3f} |",
        "",
        f"training wall time: physics {100 * s['physics']:.0f} %, task {100 * s['task']:.0f} %, "
        f"rollout inference {100 * s['rollout']:.0f} %, PPO update {100 * s['update']:.0f} %",
    ])
