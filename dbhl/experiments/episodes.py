"""Why a run's training episodes end: its deterministic actor in its own training env.

The training curves say how many episodes end by each reason, not which ones. `episode_census`
loads a run (or checkpoint) as a resume would — config, worlds, terrain levels, training level
s — restarts every world's episode so that all commands are drawn at the run's s, steps the
mean action for `steps` control steps (s held, the terrain curriculum moving as in training)
and tabulates each ended episode by what it was asked (forward command, lateral command), where
it was (tile kind, terrain level) and how it ended: the share of each termination reason and of
the terrain curriculum's moves up and down. That shows which episodes hold the terrain level
where it is. The actor runs without exploration noise, so the figures are the policy's, a
little better than the noisy rollouts PPO sees.

`push` / `angular_push` replace the run's push ranges (±value, before the training level's
scaling, like training's) for the census only, to measure how many of the ended episodes the
pushes account for; 0 for both switches the pushes off. `push_interval` replaces the mean time
between pushes, so that runs trained with other intervals are compared on the same pushes.
`randomization_off` names Table II rows (dbhl.task.randomization.ROWS) to switch off for the
census: the nominal model's values in every world, so a census per row says which of them the
falls come from. The run itself is not changed.
"""

from __future__ import annotations

import math
import os
from dataclasses import replace
from typing import Any

import torch

from dbhl.errors import check_range

VX_BINS: tuple[tuple[str, float, float], ...] = (
    ("backward", -math.inf, -0.1), ("stand", -0.1, 0.1), ("0.1-0.4", 0.1, 0.4),
    ("0.4-0.7", 0.4, 0.7), ("0.7+", 0.7, math.inf))
VY_BINS: tuple[tuple[str, float, float], ...] = (
    ("<0.05", 0.0, 0.05), ("0.05-0.1", 0.05, 0.1), ("0.1+", 0.1, math.inf))


def episode_census(run_or_checkpoint: str | os.PathLike, *, steps: int = 1000,
                   push: float | None = None, angular_push: float | None = None,
                   push_interval: float | None = None,
                   randomization_off: tuple[str, ...] | list[str] = (),
                   log=print) -> dict[str, Any]:
    """{"iteration", "training_level", "terrain_level", "steps", "push", "randomization_off",
    "episodes", "groups": {by: [row]}} with rows {name, episodes, length_s, walked_m, up, down,
    <reason>: share}; "push" is the push row the census ran with ({enabled, interval_mean_s,
    lin_vel_xy, ang_vel, pushes})."""
    from dbhl.learner.run import TrainingRun

    check_range("steps", steps, 1, 10**7)
    for name, value in (("push", push), ("angular_push", angular_push)):
        if value is not None:
            check_range(name, value, 0.0, 10.0)
    if push_interval is not None:
        check_range("push_interval", push_interval, 0.0, 1e6, low_open=True)
    run = TrainingRun.resume(run_or_checkpoint, write=False)
    env = run.env
    pushes = env.randomizer.pushes
    changes: dict[str, Any] = {}
    if push is not None:
        changes["lin_vel_xy"] = (-push, push)
    if angular_push is not None:
        changes["ang_vel"] = (-angular_push, angular_push)
    if push_interval is not None:
        changes["interval_mean_s"] = push_interval
    if push == 0 and angular_push == 0:
        changes["enabled"] = False
    pushes.cfg = replace(pushes.cfg, **changes)
    off = list(dict.fromkeys(randomization_off))
    env.randomizer.switch_off(off)  # before the restart: no episode draws them
    actor = run.runner.get_inference_policy(device=str(env.device))
    # s stays the run's: the census measures the policy at one training level
    env.curriculum.cfg = replace(env.curriculum.cfg, enabled=False)
    env.report_ended = True
    env.restart_episodes()
    kicks_before = int(pushes.count.sum())
    log(f"iteration {run.completed_iterations}: {env.num_envs} worlds, training level s "
        f"{env.curriculum.level:.2f}, terrain level {env.mean_terrain_level:.2f}; {steps} steps")
    ended: list[dict[str, torch.Tensor]] = []
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(steps):
            obs, _, _, extras = env.step(actor(obs))
            if "ended" in extras:
                ended.append(extras["ended"])
    kinds = env.terrain.kinds
    rows = _flatten(ended, kinds)
    groups = {
        "all": [_row("all", rows)],
        "command v_x (m/s)": [_row(n, [r for r in rows if lo <= r["vx"] < hi])
                              for n, lo, hi in VX_BINS],
        "command |v_y| (m/s)": [_row(n, [r for r in rows if lo <= abs(r["vy"]) < hi])
                                for n, lo, hi in VY_BINS],
        "tile": [_row(k, [r for r in rows if r["kind"] == k]) for k in sorted(set(kinds.flat))],
        "terrain level": [_row(str(level), [r for r in rows if r["level"] == level])
                          for level in sorted({r["level"] for r in rows})],
    }
    push_row = {"enabled": pushes.cfg.enabled, "interval_mean_s": pushes.cfg.interval_mean_s,
                "lin_vel_xy": list(pushes.cfg.lin_vel_xy),
                "ang_vel": list(pushes.cfg.ang_vel),
                "pushes": int(pushes.count.sum()) - kicks_before}
    return {"iteration": run.completed_iterations, "training_level": env.curriculum.level,
            "terrain_level": env.mean_terrain_level, "steps": steps, "push": push_row,
            "randomization_off": off,
            "episodes": len(rows),
            "groups": {k: [r for r in v if r["episodes"]] for k, v in groups.items()}}


def _flatten(ended: list[dict[str, Any]], kinds) -> list[dict[str, Any]]:
    out = []
    for e in ended:
        reasons = {k: v.tolist() for k, v in e["reasons"].items()}
        for j in range(len(e["ids"])):
            level, col = int(e["level"][j]), int(e["column"][j])
            out.append({"vx": float(e["command"][j, 0]), "vy": float(e["command"][j, 1]),
                        "level": level, "kind": str(kinds[level, col]),
                        "length_s": float(e["length_s"][j]), "walked": float(e["walked"][j]),
                        "move": int(e["level_move"][j]),
                        "reasons": [k for k, flags in reasons.items() if flags[j]]})
    return out


def _row(name: str, rows: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(rows)
    out: dict[str, Any] = {"name": name, "episodes": n}
    if not n:
        return out
    out["length_s"] = sum(r["length_s"] for r in rows) / n
    out["walked_m"] = sum(r["walked"] for r in rows) / n
    out["up"] = sum(r["move"] > 0 for r in rows) / n
    out["down"] = sum(r["move"] < 0 for r in rows) / n
    for reason in ("time_out", "tilt", "off_path", "height", "body_contact", "unstable"):
        out[reason] = sum(reason in r["reasons"] for r in rows) / n
    return out


def format_census(census: dict[str, Any]) -> str:
    """The census as one markdown table per grouping."""
    cols = ("episodes", "length_s", "walked_m", "up", "down", "time_out", "tilt", "off_path",
            "height", "body_contact")
    lines = [f"iteration {census['iteration']}, training level s "
             f"{census['training_level']:.2f}, terrain level {census['terrain_level']:.2f}, "
             f"{census['episodes']} episodes in {census['steps']} control steps"]
    p = census["push"]
    lines[0] += (f"; pushes ±{p['lin_vel_xy'][1]:g} m/s, ±{p['ang_vel'][1]:g} rad/s every "
                 f"{p['interval_mean_s']:g} s on average ({p['pushes']} kicks)"
                 if p["enabled"] else "; pushes off")
    if census.get("randomization_off"):
        lines[0] += "; randomization off: " + ", ".join(census["randomization_off"])
    for by, rows in census["groups"].items():
        lines += ["", f"| {by} | " + " | ".join(cols) + " |",
                  "|---|" + "---:|" * len(cols)]
        for r in rows:
            cells = [str(r["episodes"])] + [f"{r[c]:.1f}" if c in ("length_s", "walked_m")
                                            else f"{r[c]:.2f}" for c in cols[1:]]
            lines.append(f"| {r['name']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
