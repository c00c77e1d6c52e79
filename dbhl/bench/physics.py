"""Physics throughput: our CPU backend against a bare `mujoco.batch` loop on the same model.

Both loops run the same workload, measured in the same process, taking turns episode by
episode: N worlds of the H1-2 spread over
the curriculum grid's tiles, random PD targets around the default pose held for `substeps`
physics steps per control step, every world reset to its spawn pose every half second of sim time.
The bare loop binds the same arrays the backend exposes (state views and sensordata) and steps
with the same options, so the ratio is the backend's own overhead. The single-thread rate is one
MjData stepped with mj_step: the per-core floor.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import mujoco
import numpy as np
import torch
from mujoco.batch import Batch

from dbhl.errors import check_range
from dbhl.robot.build import default_joint_angles
from dbhl.scene import build_scene, home_qpos
from dbhl.sim.cpu import CpuBackend
from dbhl.terrain import GridConfig, make_grid


@dataclass(frozen=True)
class BenchConfig:
    num_worlds: int = 512
    control_steps: int = 200  # timed per loop: 4 s of sim time at 50 Hz
    substeps: int = 4
    reset_every: int = 25  # control steps (0.5 s): one turn of the interleaved timing
    warmup: int = 10  # untimed control steps first (memory first touched, caches warm)
    nthread: int = 0  # 0: all cores
    target_noise: float = 0.3  # rad, uniform, around the default angles
    seed: int = 0


def _workload(model: mujoco.MjModel, origins: np.ndarray,
              cfg: BenchConfig) -> tuple[np.ndarray, np.ndarray]:
    spawn = origins[np.arange(cfg.num_worlds) % len(origins)]
    qpos0 = np.stack([home_qpos(model, spawn=tuple(s)) for s in spawn])
    rng = np.random.default_rng(cfg.seed)
    default = default_joint_angles()
    targets = default + rng.uniform(-cfg.target_noise, cfg.target_noise,
                                    (cfg.reset_every, cfg.num_worlds, model.nu))
    return qpos0, targets


class _BackendLoop:
    """The workload through dbhl's CpuBackend."""

    def __init__(self, model, cfg: BenchConfig, qpos0: np.ndarray, targets: np.ndarray) -> None:
        self.be = CpuBackend(model, cfg.num_worlds, nthread=cfg.nthread)
        self.ids = torch.arange(cfg.num_worlds)
        self.q0 = torch.from_numpy(qpos0)
        self.v0 = torch.zeros(cfg.num_worlds, model.nv, dtype=torch.float64)
        self.targets, self.substeps, self.unstable = torch.from_numpy(targets), cfg.substeps, 0

    def reset(self) -> None:
        self.be.reset(self.ids, self.q0, self.v0, self.targets[0])

    def control_step(self, k: int) -> None:
        self.be.ctrl[:] = self.targets[k]
        self.unstable += self.be.step(self.substeps).num_unstable


class RawBatchLoop:
    """The workload written directly against mujoco.batch (the floor): from `qpos0` at rest,
    PD targets `targets[k]` at control step k, `substeps` physics steps each."""

    def __init__(self, model, cfg: BenchConfig, qpos0: np.ndarray, targets: np.ndarray) -> None:
        self.batch = Batch(model, cfg.num_worlds, nthread=cfg.nthread, persistent=True)
        b = self.batch
        self.qpos, self.qvel, self.ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        b.bind("sensordata")  # the backend exposes it, so the floor copies it out too
        self.qpos0, self.targets, self.substeps = qpos0, targets, cfg.substeps
        self.none = int(mujoco.mjtStage.mjSTAGE_NONE)
        self.vel = int(mujoco.mjtStage.mjSTAGE_VEL)

    def reset(self) -> None:
        self.batch.reset(stage=self.none)
        self.qpos[:], self.qvel[:], self.ctrl[:] = self.qpos0, 0.0, self.targets[0]
        self.batch.forward()

    def control_step(self, k: int) -> None:
        self.ctrl[:] = self.targets[k]
        self.batch.step(nstep=self.substeps, stage=self.vel)


def _time_interleaved(loops: list, cfg: BenchConfig) -> list[float]:
    """Seconds each loop spent stepping. The loops take turns, one episode (reset_every control
    steps, from a reset) at a time, in alternating order, so drift in machine load hits them
    alike while each keeps its own memory warm; resets and the warm-up are not timed."""
    spent = [0.0] * len(loops)
    for loop in loops:  # warm-up: memory first touched, caches filled
        loop.reset()
        for k in range(cfg.warmup):
            loop.control_step(k % cfg.reset_every)
    episodes = -(-cfg.control_steps // cfg.reset_every)
    for e in range(episodes):
        steps = min(cfg.reset_every, cfg.control_steps - e * cfg.reset_every)
        order = range(len(loops)) if e % 2 == 0 else reversed(range(len(loops)))
        for i in order:
            loops[i].reset()
            start = time.perf_counter()
            for k in range(steps):
                loops[i].control_step(k)
            spent[i] += time.perf_counter() - start
    return spent


def _time_single_thread(model, cfg, qpos0, targets) -> tuple[float, int]:
    data = mujoco.MjData(model)
    nsteps = 0
    start = time.perf_counter()
    for k in range(cfg.control_steps):
        if k % cfg.reset_every == 0:
            mujoco.mj_resetData(model, data)
            data.qpos[:] = qpos0[0]
            mujoco.mj_forward(model, data)
        data.ctrl[:] = targets[k % cfg.reset_every, 0]
        for _ in range(cfg.substeps):
            mujoco.mj_step(model, data)
        nsteps += cfg.substeps
    return time.perf_counter() - start, nsteps


def run_physics_bench(cfg: BenchConfig | None = None) -> dict:
    """Measure and return the figures (steps/s are physics steps summed over worlds)."""
    cfg = cfg or BenchConfig()
    check_range("worlds", cfg.num_worlds, 1, 1_000_000)
    terrain = make_grid(GridConfig())
    origins = terrain.origins.reshape(-1, 3)
    model = build_scene(terrain)
    qpos0, targets = _workload(model, origins, cfg)
    world_steps = cfg.num_worlds * cfg.control_steps * cfg.substeps
    raw, ours = RawBatchLoop(model, cfg, qpos0, targets), _BackendLoop(model, cfg, qpos0, targets)
    raw_t, backend_t = _time_interleaved([raw, ours], cfg)
    del raw
    st_time, st_steps = _time_single_thread(model, cfg, qpos0, targets)
    backend_rate, raw_rate = world_steps / backend_t, world_steps / raw_t
    return {
        "backend_steps_per_s": backend_rate,
        "raw_steps_per_s": raw_rate,
        "ratio": backend_rate / raw_rate,
        "single_thread_steps_per_s": st_steps / st_time,
        "backend_control_steps_per_s": backend_rate / cfg.substeps,
        "num_worlds": cfg.num_worlds,
        "nthread": cfg.nthread or os.cpu_count(),
        "substeps": cfg.substeps,
        "timestep": model.opt.timestep,
        "control_steps": cfg.control_steps,
        "terrain_tiles": int(len(origins)),
        "terrain_geoms": int(model.ngeom),
        "unstable_world_steps": int(ours.unstable),
    }


def format_table(r: dict) -> str:
    """Markdown table of a bench result, ratios against the physics floor of the same run."""
    rows = [
        ("bare mujoco.batch loop (floor)", r["raw_steps_per_s"], 1.0),
        ("dbhl CpuBackend", r["backend_steps_per_s"], r["ratio"]),
        ("single-thread mj_step", r["single_thread_steps_per_s"],
         r["single_thread_steps_per_s"] / r["raw_steps_per_s"]),
    ]
    lines = [
        f"H1-2 on the curriculum grid ({r['terrain_tiles']} tiles, {r['terrain_geoms']} geoms), "
        f"{r['num_worlds']} worlds, {r['nthread']} threads, dt {r['timestep']} x "
        f"{r['substeps']} substeps, random PD targets",
        "",
        "| loop | physics steps/s | ratio to floor |",
        "|---|---:|---:|",
    ]
    lines += [f"| {name} | {rate:,.0f} | {ratio:.3f} |" for name, rate, ratio in rows]
    lines.append("")
    lines.append(f"control steps/s through the backend: {r['backend_control_steps_per_s']:,.0f}")
    return "\n".join(lines)
