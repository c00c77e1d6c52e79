"""The GPU benchmark (`benchmarks/gpu.sh`): the full dbhl task on MuJoCo Warp + CUDA.

    env steps/s of the task (random actions) at 1024 / 4096 / 8192 worlds
    PPO: iteration time and end-to-end env steps/s at 4096 worlds (GPU learner defaults)
    peak GPU memory of each

Prints one markdown table last. The anchor (issue 6): ~82k env steps/s end to end for a G1
velocity task (Isaac Lab on an RTX 4090, mjlab on an RTX 5090).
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


def task_rate(num_worlds: int, device: str, steps: int = 100, warmup: int = 20) -> dict:
    torch.cuda.reset_peak_memory_stats()
    env = _env(num_worlds, device)
    act = torch.zeros(num_worlds, env.num_actions, device=device)
    for _ in range(warmup):  # kernel compilation, graph capture
        env.step(act.normal_(0, 0.5))
    torch.cuda.synchronize()
    start = time.perf_counter()
    for _ in range(steps):
        env.step(act.normal_(0, 0.5))
    torch.cuda.synchronize()
    seconds = time.perf_counter() - start
    return {"worlds": num_worlds, "env_steps_per_s": steps * num_worlds / seconds,
            "gpu_mem_gb": torch.cuda.max_memory_allocated() / 2**30,
            "unstable": env.unstable_total}


def train_rate(num_worlds: int, device: str, iterations: int = 5) -> dict:
    from dbhl.learner.run import TrainingRun, TrainSettings

    torch.cuda.reset_peak_memory_stats()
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
        torch.cuda.synchronize()
        times.append((time.perf_counter() - start, *r.last_times))
    total = sum(t[0] for t in times)
    steps = iterations * num_worlds * r.cfg["num_steps_per_env"]
    return {"worlds": num_worlds, "iteration_s": total / iterations,
            "collect_s": sum(t[1] for t in times) / iterations,
            "update_s": sum(t[2] for t in times) / iterations,
            "env_steps_per_s": steps / total,
            "gpu_mem_gb": torch.cuda.max_memory_allocated() / 2**30}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--worlds", type=int, nargs="+", default=[1024, 4096, 8192])
    p.add_argument("--train-worlds", type=int, default=4096)
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--json", default=None, help="also write the figures here")
    args = p.parse_args(argv)
    if not torch.cuda.is_available():
        print("gpu bench: error: no CUDA device visible to torch", file=sys.stderr)
        return 2
    try:
        rows = []
        for n in args.worlds:
            rows.append(task_rate(n, args.device))
            print(f"task {n} worlds: {rows[-1]['env_steps_per_s']:,.0f} env steps/s", flush=True)
        train = train_rate(args.train_worlds, args.device)
    except DbhlError as err:
        print(f"gpu bench: error: {err}", file=sys.stderr)
        return 2
    result = {"device": torch.cuda.get_device_name(), "task": rows, "train": train}
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=1)
    print(f"\n{result['device']}\n")
    print("| measurement | worlds | env steps/s | GPU memory (GB) |")
    print("|---|---:|---:|---:|")
    for r in rows:
        print(f"| task, random actions | {r['worlds']} | {r['env_steps_per_s']:,.0f} | "
              f"{r['gpu_mem_gb']:.1f} |")
    print(f"| PPO end to end (iteration {train['iteration_s']:.2f} s: collect "
          f"{train['collect_s']:.2f} + update {train['update_s']:.2f}) | {train['worlds']} | "
          f"{train['env_steps_per_s']:,.0f} | {train['gpu_mem_gb']:.1f} |")
    print("\nanchor: ~82,000 env steps/s end to end (G1 velocity; Isaac Lab RTX 4090, "
          "mjlab RTX 5090)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
