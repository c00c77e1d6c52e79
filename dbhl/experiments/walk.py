"""Time to walk: how many env steps (and wall minutes) an arm needs before it walks sim-to-sim.

Each arm (a task and config overrides) is trained from scratch per seed in chunks of
`eval_every` env steps up to `env_steps`; after each chunk the policy is exported and evaluated
in native MuJoCo with pushes off on

    open    plain ground (`planar`), 0.5 m/s, 20 s
    path    the 1.0 m flat path over the pit, 0.5 m/s, 20 s
    narrow  the 0.35 m flat path, 0.3 m/s, 20 s

(`episodes` each, success = x-displacement >= 4 m). "Walks" = success >= `walk_success` on
open and path. Everything lands in `<out>`: runs/<arm>/seed<k> (a resumable training run),
points/<arm>/seed<k>/<env steps>/ (the exported policy and its evaluation), walk.json, walk.md
and walk.png. Run the same command again and finished points are skipped, an interrupted
chunk resumes from its checkpoint.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from dbhl.errors import DbhlError, check_range
from dbhl.eval.settings import NO_PUSH, EvalConfig
from dbhl.experiments.lineage import setting_metrics
from dbhl.experiments.plan import slug
from dbhl.files import save_figure, write_json

# name -> (terrain, width, speed m/s)
WALK_SETTINGS: dict[str, tuple[str, float, float]] = {
    "open": ("planar", 1.0, 0.5),
    "path": ("flat", 1.0, 0.5),
    "narrow": ("flat", 0.35, 0.3),
}
WALK_GATE = ("open", "path")  # the settings that define "walks"


@dataclass(frozen=True)
class WalkArm:
    name: str
    task: str = "dbhl"
    env_overrides: dict[str, str] = field(default_factory=dict)
    learner_overrides: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class WalkConfig:
    out: Path
    arms: tuple[WalkArm, ...] = (WalkArm("defaults"),)
    seeds: int = 1
    first_seed: int = 0  # seeds first_seed .. first_seed + seeds - 1
    env_steps: float = 20e6  # budget per (arm, seed)
    eval_every: float = 2e6  # env steps between evaluations
    num_envs: int | None = None
    max_minutes: float | None = None  # wall budget of this invocation (all arms)
    episodes: int = 10
    duration_s: float = 20.0
    walk_success: float = 0.8
    base_learner_overrides: dict[str, str] = field(default_factory=dict)  # every arm (tests)
    nthread: int = 0

    def __post_init__(self) -> None:
        if not self.arms:
            raise DbhlError("give at least one arm")
        names = [a.name for a in self.arms]
        if len(set(map(slug, names))) != len(names):
            raise DbhlError(f"arm names {names} are not distinct; allowed: distinct names")
        check_range("seeds", self.seeds, 1, 100)
        check_range("first_seed", self.first_seed, 0, 10**6)
        check_range("env_steps", self.env_steps, 1, 1e12)
        check_range("eval_every", self.eval_every, 1, self.env_steps)
        check_range("episodes", self.episodes, 1, 10_000)
        check_range("walk_success", self.walk_success, 0.0, 1.0)
        if self.max_minutes is not None:
            check_range("max_minutes", self.max_minutes, 0.0, 1e7, low_open=True)


    @property
    def seed_list(self) -> range:
        return range(self.first_seed, self.first_seed + self.seeds)


def parse_arm(text: str) -> WalkArm:
    """`NAME=OVERRIDES`: space-separated `env.<path>=V` / `learner.<path>=V` (or `task=NAME`);
    `NAME` alone is the task's defaults."""
    name, _, rest = text.partition("=")
    if not name.strip():
        raise DbhlError(f"--arms {text!r}; allowed: NAME or NAME='env.a.b=1 learner.c=2'")
    env: dict[str, str] = {}
    learner: dict[str, str] = {}
    task = "dbhl"
    for item in rest.split():
        key, eq, value = item.partition("=")
        head, _, path = key.lstrip("-").partition(".")
        if key == "task" and eq:
            task = value
        elif eq and path and head in ("env", "learner"):
            (env if head == "env" else learner)[path] = value
        else:
            raise DbhlError(f"--arms {text!r}: {item!r}; allowed: env.<path>=VALUE, "
                            "learner.<path>=VALUE or task=NAME")
    return WalkArm(name.strip(), task, env, learner)


def eval_config(setting: str, cfg: WalkConfig) -> EvalConfig:
    terrain, width, speed = WALK_SETTINGS[setting]
    return EvalConfig(terrains=(terrain,), widths=(width,), episodes=cfg.episodes, sim="train",
                      duration_s=cfg.duration_s, speed=speed, push=NO_PUSH, nthread=cfg.nthread)


def run_walk(cfg: WalkConfig, log: Callable[[str], None] = print) -> dict[str, Any]:
    from dbhl.eval.evaluate import evaluate

    cfg.out.mkdir(parents=True, exist_ok=True)
    began = time.monotonic()
    record = _load(cfg.out / "walk.json")
    stopped = False
    for arm in cfg.arms:
        for seed in cfg.seed_list:
            key = f"{slug(arm.name)}/seed{seed}"
            points = record["points"].setdefault(key, [])
            while not stopped:
                done = max((p["env_steps"] for p in points), default=0)
                if done >= cfg.env_steps:
                    break
                left = None if cfg.max_minutes is None else \
                    cfg.max_minutes - (time.monotonic() - began) / 60
                if left is not None and left <= 0:
                    stopped = True
                    break
                run, complete = _train_chunk(cfg, arm, seed, done, left, log)
                if not complete:  # out of wall time: the run resumes next time
                    stopped = True
                    break
                steps = int(run.runner.logger.tot_timesteps)
                point_dir = cfg.out / "points" / key / str(steps)
                run.export(point_dir)
                point: dict[str, Any] = {
                    "env_steps": steps, "iteration": run.completed_iterations,
                    "train_minutes": float(run.runner.logger.tot_time) / 60, "settings": {}}
                for name in WALK_SETTINGS:
                    report = evaluate(point_dir, eval_config(name, cfg), progress=False)
                    (point["settings"][name],) = setting_metrics(report).values()
                points.append(point)
                log(f"{arm.name} seed {seed} @ {steps:,} env steps: " + ", ".join(
                    f"{n} {m['success_rate']:.2f}" for n, m in point["settings"].items()))
                _write(cfg, record)
    _write(cfg, record)
    return record


def _train_chunk(cfg: WalkConfig, arm: WalkArm, seed: int, done_steps: int,
                 minutes_left: float | None, log: Callable[[str], None]):
    """Train (arm, seed) up to the next evaluation point; (run, reached the point)."""
    from dbhl.learner.checkpoint import latest_checkpoint
    from dbhl.learner.run import RUN_FILE, TrainingRun, TrainSettings

    run_dir = cfg.out / "runs" / slug(arm.name) / f"seed{seed}"
    learner = {**cfg.base_learner_overrides, **arm.learner_overrides}
    if (run_dir / RUN_FILE).is_file() and latest_checkpoint(run_dir) is not None:
        run = TrainingRun.resume(run_dir, max_minutes=minutes_left)
    else:
        if run_dir.exists():  # a start that never reached its first checkpoint
            shutil.rmtree(run_dir)
        settings = TrainSettings(task=arm.task, num_envs=cfg.num_envs, seed=seed,
                                 max_minutes=minutes_left, env_overrides=dict(arm.env_overrides),
                                 learner_overrides=learner)
        run = TrainingRun.start(settings, run_dir)
    per_it = run.env.num_envs * run.runner.cfg["num_steps_per_env"]
    target_steps = min(cfg.env_steps, done_steps + cfg.eval_every)
    target_it = max(run.completed_iterations + 1, math.ceil(target_steps / per_it))
    run.settings = replace(run.settings, max_iterations=target_it, max_minutes=minutes_left)
    log(f"{arm.name} seed {seed}: training to iteration {target_it} "
        f"({target_it * per_it:,} env steps) in {run_dir}")
    done = run.train(progress=True, export=False)
    return run, done >= target_it


def _load(path: Path) -> dict[str, Any]:
    if path.is_file():
        try:
            return json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise DbhlError(f"{path} is not valid JSON ({err.msg}); move it away to start over") \
                from err
    return {"points": {}}


def first_walk(points: list[dict], threshold: float) -> dict | None:
    """The first point whose success on every `WALK_GATE` setting is >= threshold."""
    for p in sorted(points, key=lambda p: p["env_steps"]):
        if all(p["settings"][s]["success_rate"] >= threshold for s in WALK_GATE):
            return p
    return None


def walk_table(cfg: WalkConfig, record: dict) -> str:
    head = ("| arm | seed | env steps to walk | minutes to walk | last point (env steps) | "
            + " | ".join(f"{n} success / MXD (m)" for n in WALK_SETTINGS) + " |")
    rows = [head, "|" + "---|" * (5 + len(WALK_SETTINGS))]
    for arm in cfg.arms:
        for seed in cfg.seed_list:
            points = record["points"].get(f"{slug(arm.name)}/seed{seed}", [])
            if not points:
                continue
            walk = first_walk(points, cfg.walk_success)
            last = max(points, key=lambda p: p["env_steps"])
            cells = [f"{last['settings'][n]['success_rate']:.2f} / "
                     f"{last['settings'][n]['mxd']:.2f}" for n in WALK_SETTINGS]
            to_walk = f"{walk['env_steps']:,} | {walk['train_minutes']:.0f}" if walk else \
                "not yet | -"
            rows.append(f"| {arm.name} | {seed} | {to_walk} | {last['env_steps']:,} | "
                        + " | ".join(cells) + " |")
    return "\n".join(rows)


def _write(cfg: WalkConfig, record: dict) -> None:
    record["arms"] = [{"name": a.name, "task": a.task, "env": a.env_overrides,
                       "learner": a.learner_overrides} for a in cfg.arms]
    record["settings"] = {n: {"terrain": t, "width": w, "speed": v, "pushes": False,
                              "duration_s": cfg.duration_s, "episodes": cfg.episodes}
                          for n, (t, w, v) in WALK_SETTINGS.items()}
    record["walk_success"] = cfg.walk_success
    write_json(cfg.out / "walk.json", record)
    (cfg.out / "walk.md").write_text(
        f"Time to walk: success >= {cfg.walk_success:g} on open ground and the 1.0 m path at "
        f"0.5 m/s ({cfg.episodes} episodes, {cfg.duration_s:g} s, pushes off, sim-to-sim with "
        "the training sim's settings).\n\n" + walk_table(cfg, record) + "\n")
    plot_walk(cfg, record, cfg.out / "walk.png")


def plot_walk(cfg: WalkConfig, record: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(WALK_SETTINGS), figsize=(4 * len(WALK_SETTINGS), 3.2),
                             sharey=True)
    for ax, name in zip(axes, WALK_SETTINGS, strict=True):
        for key, points in sorted(record["points"].items()):
            pts = sorted(points, key=lambda p: p["env_steps"])
            if pts:
                ax.plot([p["env_steps"] / 1e6 for p in pts],
                        [p["settings"][name]["success_rate"] for p in pts], marker="o", label=key)
        ax.axhline(cfg.walk_success, color="grey", lw=0.8, ls="--")
        ax.set_title(name)
        ax.set_xlabel("env steps (M)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success rate")
    axes[0].set_ylim(-0.02, 1.02)
    axes[-1].legend(fontsize=7)
    return save_figure(fig, path)
