"""The GPU benchmark (`benchmarks/gpu.sh`): the full dbhl task on MuJoCo Warp + CUDA.

    env steps/s of the task (random actions) at 1024 / 4096 / 8192 worlds
    PPO: iteration time and end-to-end env steps/s at 4096 worlds (GPU learner defaults)
    peak GPU memory of each

Prints one markdown table last. The anchor: ~82k env steps/s end to end for a G1 velocity task,
as reported for Isaac Lab (G1 rough, RTX 4090) and mjlab (4096 envs, RTX 5090).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import torch

from dbhl.errors import DbhlError


def _env(num_worlds: int, device: str):
    from dbhl.task.env import DbhlEnv
    from dbhl.task.registry import make_task_config

    return DbhlEnv(make_task_config("dbhl", num_envs=num_worlds), device=device, backend="warp")


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _reset_peak(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats()


def _peak_gb(device: str) -> float:
    return torch.cuda.max_memory_allocated() / 2**30 if device.startswith("cuda") else float("nan")


def task_rate(num_worlds: int, device: str, steps: int = 100, warmup: int = 20) -> dict:
    """The task's env steps/s and, on the same worlds, bare Warp physics (the backend stepped
    with PD targets drawn like the task's random actions, no task code): the task's floor."""
    _reset_peak(device)
    env = _env(num_worlds, device)
    sim = env.sim
    ids = torch.arange(num_worlds, device=sim.device)
    spawn = sim.qpos.clone(), sim.qvel.clone(), sim.ctrl.clone()
    act = torch.zeros(num_worlds, env.num_actions, device=device)
    for _ in range(warmup):  # kernel compilation, graph capture
        env.step(act.normal_(0, 0.5))
    _sync(device)
    start = time.perf_counter()
    for _ in range(steps):
        env.step(act.normal_(0, 0.5))
    _sync(device)
    seconds = time.perf_counter() - start
    # the floor: the same worlds back at their spawn states, random PD targets around the
    # default pose (the task's own spread), the same substeps per step
    sim.reset(ids, *spawn)
    default, spread = spawn[2], env.cfg.control.action_scale * 0.5
    _sync(device)
    start = time.perf_counter()
    for _ in range(steps):
        sim.ctrl[:] = default + spread * torch.randn_like(default)
        sim.step(env.cfg.sim.substeps)
    _sync(device)
    physics_s = time.perf_counter() - start
    task = steps * num_worlds / seconds
    physics = steps * num_worlds / physics_s
    return {"worlds": num_worlds, "env_steps_per_s": task, "physics_env_steps_per_s": physics,
            "ratio_to_physics": task / physics, "gpu_mem_gb": _peak_gb(device),
            "unstable": env.unstable_total, "overflow": sim.total_overflow}


def cpu_floor(num_worlds: int = 1024, control_steps: int = 50) -> dict:
    """mujoco.batch on every core of this machine (the CPU physics floor), in env steps/s."""
    from dbhl.bench.physics import BenchConfig, run_physics_bench

    r = run_physics_bench(BenchConfig(num_worlds=num_worlds, control_steps=control_steps))
    return {"worlds": num_worlds, "threads": r["nthread"],
            "env_steps_per_s": r["raw_steps_per_s"] / r["substeps"]}


def train_rate(num_worlds: int, device: str, iterations: int = 5) -> dict:
    from dbhl.learner.run import TrainingRun, TrainSettings

    _reset_peak(device)
    run = TrainingRun(TrainSettings(num_envs=num_worlds, device=device, backend="warp"),
                      "unused", write=False)
    r = run.runner
    obs = run.env.get_observations()
    r.alg.train_mode()
    obs = r._iteration(0, 0, 1, obs)  # warm-up: compile, capture
    times = []
    for i in range(iterations):
        start = time.perf_counter()
        obs = r._iteration(i, 0, iterations, obs)
        _sync(device)
        times.append((time.perf_counter() - start, *r.last_times))
    total = sum(t[0] for t in times)
    steps = iterations * num_worlds * r.cfg["num_steps_per_env"]
    return {"worlds": num_worlds, "iteration_s": total / iterations,
            "collect_s": sum(t[1] for t in times) / iterations,
            "update_s": sum(t[2] for t in times) / iterations,
            "env_steps_per_s": steps / total,
            "gpu_mem_gb": _peak_gb(device)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--worlds", type=int, nargs="+", default=[1024, 4096, 8192])
    p.add_argument("--train-worlds", type=int, default=4096)
    p.add_argument("--cpu-floor-worlds", type=int, default=1024)
    p.add_argument("--device", default="cuda:0",
                   help="cuda[:i]; 'cpu' runs Warp's CPU device (a smoke run of this script)")
    p.add_argument("--json", default=None, help="also write the figures here")
    args = p.parse_args(argv)
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        print("gpu bench: error: no CUDA device visible to torch", file=sys.stderr)
        return 2
    try:
        floor = cpu_floor(args.cpu_floor_worlds)
        print(f"CPU floor (mujoco.batch, {floor['threads']} threads, {floor['worlds']} worlds): "
              f"{floor['env_steps_per_s']:,.0f} env steps/s", flush=True)
        rows = []
        for n in args.worlds:
            rows.append(task_rate(n, args.device))
            print(f"task {n} worlds: {rows[-1]['env_steps_per_s']:,.0f} env steps/s "
                  f"(Warp physics alone {rows[-1]['physics_env_steps_per_s']:,.0f})", flush=True)
        train = train_rate(args.train_worlds, args.device)
    except DbhlError as err:
        print(f"gpu bench: error: {err}", file=sys.stderr)
        return 2
    name = torch.cuda.get_device_name() if args.device.startswith("cuda") else "Warp CPU device"
    result = {"device": name, "cpu_floor": floor, "task": rows, "train": train}
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=1)
    print(format_table(result))
    return 0


def format_table(result: dict) -> str:
    """Markdown: each figure with its ratio to Warp physics of the same worlds and to the CPU
    floor measured in the same run."""
    floor = result["cpu_floor"]["env_steps_per_s"]
    physics = {r["worlds"]: r["physics_env_steps_per_s"] for r in result["task"]}
    lines = [f"\n{result['device']}; CPU floor: mujoco.batch on {result['cpu_floor']['threads']} "
             f"threads, {result['cpu_floor']['worlds']} worlds, {floor:,.0f} env steps/s\n",
             "| measurement | worlds | env steps/s | / Warp physics | / CPU floor | GPU GB |",
             "|---|---:|---:|---:|---:|---:|"]
    for r in result["task"]:
        lines.append(f"| Warp physics alone | {r['worlds']} | "
                     f"{r['physics_env_steps_per_s']:,.0f} | 1.00 | "
                     f"{r['physics_env_steps_per_s'] / floor:.1f} | |")
        lines.append(f"| task, random actions | {r['worlds']} | {r['env_steps_per_s']:,.0f} | "
                     f"{r['ratio_to_physics']:.2f} | {r['env_steps_per_s'] / floor:.1f} | "
                     f"{r['gpu_mem_gb']:.1f} |")
    t = result["train"]
    ref = physics.get(t["worlds"])
    to_physics = "-" if ref is None else f"{t['env_steps_per_s'] / ref:.2f}"
    lines.append(f"| PPO end to end (iteration {t['iteration_s']:.2f} s: collect "
                 f"{t['collect_s']:.2f} + update {t['update_s']:.2f}) | {t['worlds']} | "
                 f"{t['env_steps_per_s']:,.0f} | {to_physics} | "
                 f"{t['env_steps_per_s'] / floor:.1f} | {t['gpu_mem_gb']:.1f} |")
    lines.append("\nanchor: ~82,000 env steps/s end to end (G1 velocity; Isaac Lab RTX 4090, "
                 "mjlab RTX 5090)")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
