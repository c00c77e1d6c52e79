"""Velocity tracking: the forward speed a policy actually walks at, for each commanded speed.

Success rates hide how a policy follows its command: one that walks 0.3 m/s whatever it is asked
and one that stands below 0.5 m/s can score alike. `speed_map` runs the deterministic policy on
open ground at each heading command (pushes off, ±0.02 rad start noise so that episodes
differ) and measures the pelvis' forward speed after a settling time, over the episodes still
upright at the end, and the stance it walks on: the soles' mean sideways distance, which a
narrow path bounds (the 0.30 m path holds soles 8.6 cm wide only up to 0.21 m apart).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from dbhl.errors import DbhlError
from dbhl.eval.rollout import SimToSim
from dbhl.eval.settings import EvalConfig, sim_settings
from dbhl.files import save_figure, write_json
from dbhl.runtime.policy import OnnxPolicy

DEFAULT_COMMANDS = (0.0, 0.2, 0.3, 0.4, 0.5, 0.7, 1.0)  # m/s


def speed_map(policy_path: str | os.PathLike, commands=DEFAULT_COMMANDS, *, episodes: int = 4,
              duration_s: float = 20.0, settle_s: float = 5.0, sim: str = "train",
              start_noise: float = 0.02, seed: int = 0, leg_collision: bool = False
              ) -> dict[str, Any]:
    """{"rows": [{command, speed, speed_std, falls, episodes, lateral_m, stance_m}],
    ...conditions}."""
    from dbhl.eval.evaluate import setting_terrain

    if not 0 <= settle_s < duration_s:
        raise DbhlError(f"settle time {settle_s} s; allowed: 0 <= settle < duration "
                        f"({duration_s} s)")
    policy = OnnxPolicy(policy_path)
    s = sim_settings(sim, policy.contract, duration_s=duration_s, speed=0.0)
    runner = SimToSim(policy, setting_terrain("planar", 1.0, EvalConfig()), episodes,
                      timestep=s.timestep, substeps=s.substeps, leg_collision=leg_collision)
    rng = np.random.default_rng(seed)
    rows = []
    for v in commands:
        out = runner.run(s.duration_s, float(v), record=True, start_noise=start_noise, rng=rng)
        k0 = int(round(settle_s / policy.control_dt))
        upright = ~out.fell  # (a rollout stops early only when every world fell)
        speed = lateral = stance = np.zeros(0)
        if upright.any():
            dx = out.forward[-1] - out.forward[k0]
            speed = dx[upright] / (s.duration_s - k0 * policy.control_dt)
            lateral = np.abs(out.lateral[-1] - out.lateral[0])[upright]
            stance = out.stance[k0:, upright].mean(0)  # (out.stance row k: after step k + 1)
        rows.append({"command": float(v),
                     "speed": float(speed.mean()) if speed.size else None,
                     "speed_std": float(speed.std()) if speed.size else None,
                     "lateral_m": float(lateral.mean()) if lateral.size else None,
                     "stance_m": float(stance.mean()) if stance.size else None,
                     "falls": int(out.fell.sum()), "episodes": episodes})
    return {"sim": vars(s) | {"name": sim}, "settle_s": settle_s, "start_noise": start_noise,
            "seed": seed, "leg_collision": leg_collision, "rows": rows}


def format_speed_map(result: dict[str, Any]) -> str:
    lines = ["| command (m/s) | walked (m/s) | falls | lateral drift (m) | stance (m) |",
             "|---:|---:|---:|---:|---:|"]
    for r in result["rows"]:
        speed = "—" if r["speed"] is None else f"{r['speed']:.2f} ± {r['speed_std']:.2f}"
        lateral = "—" if r["lateral_m"] is None else f"{r['lateral_m']:.2f}"
        stance = "—" if r.get("stance_m") is None else f"{r['stance_m']:.3f}"  # older records
        lines.append(f"| {r['command']:.2f} | {speed} | {r['falls']}/{r['episodes']} | "
                     f"{lateral} | {stance} |")
    return "\n".join(lines)


def write_speed_map(result: dict[str, Any], out_dir: str | os.PathLike) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    rows = [r for r in result["rows"] if r["speed"] is not None]
    fig, ax = plt.subplots(figsize=(4.2, 3.4))
    top = max([r["command"] for r in result["rows"]] + [0.1])
    ax.plot([0, top], [0, top], color="0.6", lw=0.8, ls="--", label="command")
    ax.errorbar([r["command"] for r in rows], [r["speed"] for r in rows],
                yerr=[r["speed_std"] for r in rows], marker="o", capsize=3, label="walked")
    for r in result["rows"]:
        if r["falls"]:
            ax.annotate(f"{r['falls']}/{r['episodes']} fell", (r["command"], 0), fontsize=7,
                        rotation=90, va="bottom", ha="center", color="tab:red")
    ax.set_xlabel("heading command (m/s)")
    ax.set_ylabel("forward speed (m/s)")
    legs = ", legs colliding" if result.get("leg_collision") else ""
    ax.set_title(f"velocity tracking (after {result['settle_s']:g} s{legs})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return [write_json(out / "speed_map.json", result), save_figure(fig, out / "speed_map.png")]
