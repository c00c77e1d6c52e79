"""`dbhl eval`: the paper's settings for one exported policy, in native MuJoCo sim-to-sim."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from dbhl.eval.metrics import leg_gap_summary, summarize
from dbhl.eval.push_falls import push_falls, push_falls_table
from dbhl.eval.report import leg_gap_table, plot_against_width, table1, width_key
from dbhl.eval.rollout import SimToSim, random_pushes, single_push
from dbhl.eval.settings import EvalConfig, PushConfig, SimSettings, latency_steps, sim_settings
from dbhl.files import save_figure, write_json
from dbhl.runtime.policy import OnnxPolicy
from dbhl.terrain.terrain import Terrain
from dbhl.terrain.tracks import make_track, narrow_track


def setting_terrain(kind: str, width: float, cfg: EvalConfig) -> Terrain:
    """flat / slope / stairs at `width` with the configured difficulty (the paper's hard one)."""
    return narrow_track(kind, width, slope=cfg.slope, step_height=cfg.step_height)


def settings_of(cfg: EvalConfig, track: str | None = None) -> list[tuple[str, float | None]]:
    """(terrain, width) pairs to run; a named track is one setting of its own."""
    if track is not None:
        return [(track, None)]
    return [(t, w) for t in cfg.terrains for w in cfg.widths]


def evaluate(policy_path: str | os.PathLike, cfg: EvalConfig | None = None, *,
             track: str | None = None, progress: bool = True) -> dict[str, Any]:
    """Run every setting; returns {"results": {terrain: {width: metrics}}, ...meta}."""
    cfg = cfg or EvalConfig()
    policy = OnnxPolicy(policy_path)
    sim = sim_settings(cfg.sim, policy.contract, duration_s=cfg.duration_s, speed=cfg.speed)
    todo = settings_of(cfg, track)
    steps = int(round(sim.duration_s / policy.control_dt))
    bar = _bar(len(todo) * steps, progress)
    rng = np.random.default_rng(cfg.seed)
    spawn_rng = np.random.default_rng([cfg.seed, 1])  # pushes stay those of the seed
    lag = latency_steps(cfg.latency_ms, sim.timestep)
    conditions = {"latency_ms": round(lag * sim.timestep * 1000.0, 6), "latency_steps": lag,
                  "latency_ms_requested": float(cfg.latency_ms),
                  "start_noise": float(cfg.start_noise), "leg_collision": cfg.leg_collision,
                  "leg_gap": cfg.leg_gap}
    results: dict[str, dict[str, dict]] = {}
    began = time.perf_counter()
    timings = []
    for terrain_name, width in todo:
        terrain = make_track(terrain_name) if width is None else \
            setting_terrain(terrain_name, width, cfg)
        runner = SimToSim(policy, terrain, cfg.episodes, timestep=sim.timestep,
                          substeps=sim.substeps, nthread=cfg.nthread,
                          latency_ms=cfg.latency_ms, leg_collision=cfg.leg_collision,
                          leg_gap=cfg.leg_gap)
        push = None
        if terrain_name == "flat":  # the paper's flat setting is the push test
            push = random_pushes(cfg.episodes, sim.duration_s, cfg.push.max_velocity,
                                 cfg.push.mean_interval_s, rng)
        start = time.perf_counter()
        out = runner.run(sim.duration_s, sim.speed, push=push,
                         progress=bar.update if bar is not None else None,
                         start_noise=cfg.start_noise, rng=spawn_rng)
        timings.append(time.perf_counter() - start)
        key = width_key(width if width is not None else _track_width(terrain_name))
        entry = {**summarize(out.x_displacement), "falls": int(out.fell.sum()),
                 "unstable": out.unstable, "fall_causes": out.fall_cause_counts()}
        if push is not None:
            entry["push_falls"] = push_falls(out.pushes, out.fall_time, cfg.push.max_velocity)
        if out.leg_gap is not None:
            g = out.leg_gap
            entry["leg_gap"] = leg_gap_summary(g.least, g.overlap_steps, g.upright_steps)
        results.setdefault(terrain_name, {})[key] = entry
    if bar is not None:
        bar.close()
    return {"policy": str(policy_path), "source": policy.contract.get("source", {}),
            "task": policy.contract.get("task"), "sim": vars(sim) | {"name": cfg.sim},
            "push": vars(cfg.push), "conditions": conditions, "seed": cfg.seed,
            "results": results,
            "seconds": time.perf_counter() - began, "seconds_per_setting": timings}


def write_outputs(report: dict[str, Any], out_dir: str | os.PathLike,
                  name: str = "policy") -> dict[str, Path]:
    """eval.json, table1.md, width.png in `out_dir`."""
    out = Path(out_dir)
    paths = {"json": write_json(out / "eval.json", report)}
    sim: dict = report["sim"]
    cond = report.get("conditions", {})
    header = (f"Sim-to-sim ({sim['name']}: dt {sim['timestep']} x {sim['substeps']}, "
              f"{sim['duration_s']:g} s at {sim['speed']:g} m/s; latency "
              f"{cond.get('latency_ms', 0.0):g} ms, start noise "
              f"±{cond.get('start_noise', 0.0):g} rad"
              f"{', legs colliding' if cond.get('leg_collision') else ''}), "
              f"{_episodes(report)} episodes per "
              "setting; x-displacement = the rear foot's x before the fall; success = "
              "x-displacement >= 4 m; falls = episodes that fell."
              "\n\n")
    pushed = {f"{t} {w}": m["push_falls"] for t, by_width in report["results"].items()
              for w, m in by_width.items() if "push_falls" in m}
    footer = "" if not pushed else (
        "\n\nFalls after a push (a fall within "
        f"{next(iter(pushed.values()))['window_s']:g} s of a push and before the next one): "
        "falls so followed / all falls, and per size of the push's lateral component and of "
        "its forward one (negative: against the walking direction) the falls that followed / "
        "the pushes.\n\n" + push_falls_table(pushed))
    footer += leg_gap_table(report["results"])
    (out / "table1.md").write_text(header + table1(report["results"],
                                                   {name: report["results"]}) + footer + "\n")
    paths["table"] = out / "table1.md"
    paths["plot"] = plot_against_width(report["results"], out / "width.png",
                                       {name: report["results"]})
    return paths


def push_test(policy_paths: list[str], out_dir: str | os.PathLike, *, width: float = 0.30,
              at_s: float = 0.1, delta_vy: float = 0.6, duration_s: float = 4.0,
              episodes: int = 1, sim_name: str = "eval", snapshots: bool = True,
              leg_collision: bool = False) -> dict[str, Any]:
    """The paper's Fig. 5: a lateral push Δv_y at t = 0.1 s on the narrow flat path; the
    ZMP distance over time of each policy on one plot (+ offscreen snapshots)."""
    cfg = EvalConfig(terrains=("flat",), widths=(width,), episodes=episodes)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    traces = {}
    for path in policy_paths:
        policy = OnnxPolicy(path)
        sim: SimSettings = sim_settings(sim_name, policy.contract, duration_s=duration_s,
                                        speed=0.3 if sim_name == "eval" else 0.5)
        runner = SimToSim(policy, setting_terrain("flat", width, cfg), episodes,
                          timestep=sim.timestep, substeps=sim.substeps,
                          leg_collision=leg_collision)
        res = runner.run(duration_s, sim.speed, push=single_push(episodes, at_s, delta_vy),
                         record=True)
        name = _policy_name(path, traces)
        fell = bool(res.fell.any())
        traces[name] = {"t": res.times.tolist(), "zmp_distance": _mean_of_upright(
            res.zmp_distance), "fell": fell,
            "fall_time": float(res.fall_time.min()) if fell else None}
        if snapshots:
            from dbhl.viz.snapshots import push_snapshots

            one = SimToSim(policy, setting_terrain("flat", width, cfg), 1,
                           timestep=sim.timestep, substeps=sim.substeps,
                           leg_collision=leg_collision)
            push_snapshots(one, single_push(1, at_s, delta_vy), out / f"push_{name}.png")
    _plot_push(traces, out / "push_zmp.png", at_s, leg_collision)
    write_json(out / "push.json", {"width": width, "at_s": at_s, "delta_vy": delta_vy,
                                   "leg_collision": leg_collision, "traces": traces})
    return traces


def _mean_of_upright(zmp_distance: np.ndarray) -> list[float | None]:
    """Per time step, the mean over the worlds still upright (NaN marks a fallen world);
    None where none is (JSON has no NaN)."""
    finite = np.isfinite(zmp_distance)
    total = np.where(finite, zmp_distance, 0.0).sum(axis=1)
    count = finite.sum(axis=1)
    return [float(t / c) if c else None for t, c in zip(total, count, strict=True)]


def _plot_push(traces: dict, path: Path, at_s: float, leg_collision: bool) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.2))
    for name, tr in traces.items():
        z = [np.nan if v is None else v for v in tr["zmp_distance"]]
        if np.isfinite(z).any():
            ax.plot(tr["t"], z, label=name + (" (fell)" if tr["fell"] else ""))
    ax.axvline(at_s, color="k", lw=0.8, ls="--")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("ZMP distance (m)")
    legs = ", legs colliding" if leg_collision else ""
    ax.set_title(f"lateral push Δv_y at t = {at_s:.1f} s{legs}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, path)


def _policy_name(path: str, taken: dict) -> str:
    p = Path(path)
    base = (p if p.is_dir() else p.parent).name or "policy"
    name, i = base, 2
    while name in taken:
        name, i = f"{base}-{i}", i + 1
    return name


def _track_width(name: str) -> float:
    from dbhl.terrain.tracks import REALWORLD

    return REALWORLD.width if name == "realworld" else float(name.rsplit("_", 1)[1])


def _episodes(report: dict) -> int:
    for by_width in report["results"].values():
        for m in by_width.values():
            return int(m["episodes"])
    return 0


def _bar(total: int, enabled: bool):
    if not enabled or os.environ.get("DBHL_NO_PROGRESS") == "1":
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="step", desc="sim-to-sim", dynamic_ncols=True)


__all__ = ["EvalConfig", "PushConfig", "evaluate", "push_test", "setting_terrain",
           "write_outputs"]
