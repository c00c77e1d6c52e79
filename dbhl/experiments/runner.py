"""Run an experiment's stages (train -> export -> evaluate per arm and seed), then aggregate
over seeds into the paper's table and figures. See `dbhl.experiments.plan`."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dbhl.errors import DbhlError, check_range
from dbhl.eval.evaluate import evaluate, push_test, write_outputs
from dbhl.eval.report import plot_against_width, table1
from dbhl.eval.settings import EvalConfig
from dbhl.experiments.plan import Arm, experiment_arms, slug
from dbhl.files import save_figure, write_json

DONE_FILE = "done.json"
QUICK_LEARNER = {"num_steps_per_env": "4", "actor.hidden_dims": "16",
                 "critic.hidden_dims": "16", "algorithm.num_learning_epochs": "1",
                 "algorithm.num_mini_batches": "1"}


@dataclass(frozen=True)
class ExperimentConfig:
    name: str
    out: Path
    seeds: int = 3
    num_envs: int | None = None  # None: the task's default
    max_iterations: int = 1500  # per training run
    max_minutes: float | None = None  # per training run
    eval: EvalConfig = field(default_factory=EvalConfig)
    runs: dict[str, list[str]] = field(default_factory=dict)  # arm -> trained run dirs
    learner_overrides: dict[str, str] = field(default_factory=dict)
    env_overrides: dict[str, str] = field(default_factory=dict)
    push_test: bool = True  # the zmp ablation's Fig. 5

    def __post_init__(self) -> None:
        experiment_arms(self.name)
        check_range("seeds", self.seeds, 1, 100)


def quick_config(name: str, out: Path) -> ExperimentConfig:
    """A tiny version of any experiment (seconds per stage), for tests and a dry run."""
    return ExperimentConfig(
        name=name, out=out, seeds=2, num_envs=4, max_iterations=2,
        eval=EvalConfig(terrains=("flat",), widths=(0.35,), episodes=2, duration_s=1.0,
                        sim="train"),
        learner_overrides=dict(QUICK_LEARNER), env_overrides={"track": "flat_0.35"},
        push_test=False)


def run_experiment(cfg: ExperimentConfig, log: Callable[[str], None] = print
                   ) -> dict[str, Any]:
    arms = experiment_arms(cfg.name)
    unknown = set(cfg.runs) - {a.name for a in arms}
    if unknown:
        raise DbhlError(f"--runs names {sorted(unknown)}; allowed: "
                        f"{', '.join(a.name for a in arms)}")
    for dirs in cfg.runs.values():  # before anything is written
        for run_dir in map(Path, dirs):
            check_trained_run(run_dir)
    cfg.out.mkdir(parents=True, exist_ok=True)
    stages = [(arm, seed) for arm in arms for seed in range(_seeds(cfg, arm))]
    per_arm: dict[str, list[dict]] = {a.name: [] for a in arms}
    run_dirs: dict[str, list[Path]] = {a.name: [] for a in arms}
    began = time.perf_counter()
    for i, (arm, seed) in enumerate(stages, 1):
        prefix = f"[{i}/{len(stages)}] {arm.name} seed {seed}"
        run_dir = _train_stage(cfg, arm, seed, prefix, log)
        run_dirs[arm.name].append(run_dir)
        per_arm[arm.name].append(_eval_stage(cfg, arm, seed, run_dir, prefix, log))
    summary = {name: aggregate([r["results"] for r in reports])
               for name, reports in per_arm.items()}
    outputs = _write_outputs(cfg, summary, run_dirs)
    result = {"experiment": cfg.name, "seeds": cfg.seeds, "summary": summary,
              "runs": {k: [str(p) for p in v] for k, v in run_dirs.items()},
              "outputs": {k: str(v) for k, v in outputs.items()},
              "seconds": time.perf_counter() - began}
    write_json(cfg.out / "experiment.json", result)
    log(f"wrote {cfg.out / 'experiment.json'}, " + ", ".join(str(v) for v in outputs.values()))
    return result


def check_trained_run(run_dir: Path) -> None:
    """A `--runs` entry must hold an exported policy; say how to get one where it can."""
    from dbhl.learner.checkpoint import latest_checkpoint

    if not run_dir.is_dir():
        raise DbhlError(f"--runs: {str(run_dir)!r} is not a directory")
    if (run_dir / "policy.onnx").is_file():
        return
    if latest_checkpoint(run_dir) is not None:
        raise DbhlError(f"--runs: {str(run_dir)!r} has no policy.onnx; export it first: "
                        f"dbhl export {run_dir} --out {run_dir}")
    raise DbhlError(f"--runs: {str(run_dir)!r} holds neither an exported policy (policy.onnx) "
                    "nor a checkpoint")


def _seeds(cfg: ExperimentConfig, arm: Arm) -> int:
    return len(cfg.runs[arm.name]) if arm.name in cfg.runs else cfg.seeds


def _train_stage(cfg: ExperimentConfig, arm: Arm, seed: int, prefix: str,
                 log: Callable[[str], None]) -> Path:
    from dbhl.learner.checkpoint import latest_checkpoint
    from dbhl.learner.run import RUN_FILE, TrainingRun, TrainSettings

    if arm.name in cfg.runs:  # an already trained run (checked by run_experiment)
        return Path(cfg.runs[arm.name][seed])
    run_dir = cfg.out / "runs" / slug(arm.name) / f"seed{seed}"
    if (run_dir / DONE_FILE).is_file():
        log(f"{prefix}: trained ({run_dir})")
        return run_dir
    if (run_dir / RUN_FILE).is_file() and latest_checkpoint(run_dir) is not None:
        log(f"{prefix}: resuming {run_dir}")
        run = TrainingRun.resume(run_dir, max_iterations=cfg.max_iterations,
                                 max_minutes=cfg.max_minutes)
    else:
        log(f"{prefix}: training {arm.task} into {run_dir}")
        settings = TrainSettings(task=arm.task, num_envs=cfg.num_envs, seed=seed,
                                 max_iterations=cfg.max_iterations, max_minutes=cfg.max_minutes,
                                 value_heads=arm.value_heads,
                                 env_overrides=dict(cfg.env_overrides),
                                 learner_overrides={**cfg.learner_overrides,
                                                    **arm.learner_overrides})
        run = TrainingRun(settings, run_dir)
    done = run.train(progress=True, export=True)
    write_json(run_dir / DONE_FILE, {"iterations": done,
                                     "env_steps": int(run.runner.logger.tot_timesteps)})
    return run_dir


def _eval_stage(cfg: ExperimentConfig, arm: Arm, seed: int, run_dir: Path, prefix: str,
                log: Callable[[str], None]) -> dict:
    out = cfg.out / "eval" / slug(arm.name) / f"seed{seed}"
    path = out / "eval.json"
    if path.is_file():
        log(f"{prefix}: evaluated ({path})")
        return json.loads(path.read_text())
    log(f"{prefix}: evaluating {run_dir}")
    report = evaluate(run_dir, cfg.eval, progress=True)
    write_outputs(report, out, name=arm.name)
    return report


def aggregate(results: list[dict]) -> dict:
    """Mean and std over seeds of each setting's success rate and MXD."""
    out: dict[str, dict[str, dict]] = {}
    for terrain in results[0]:
        for width in results[0][terrain]:
            rows = [r[terrain][width] for r in results if width in r.get(terrain, {})]
            sr = np.array([m["success_rate"] for m in rows])
            mxd = np.array([m["mxd"] for m in rows])
            out.setdefault(terrain, {})[width] = {
                "success_rate": float(sr.mean()), "success_std": float(sr.std()),
                "mxd": float(mxd.mean()), "mxd_std": float(mxd.std()), "seeds": len(rows),
                "episodes": int(sum(m["episodes"] for m in rows))}
    return out


def _write_outputs(cfg: ExperimentConfig, summary: dict, run_dirs: dict[str, list[Path]]
                   ) -> dict[str, Path]:
    out = cfg.out
    header = (f"{cfg.name}: mean ± std over seeds ({cfg.seeds} per arm) of the success rate and"
              " the MXD (m); each seed evaluated sim-to-sim.\n\n")
    (out / "table.md").write_text(header + table1({}, summary) + "\n")
    paths = {"table": out / "table.md",
             "plot": plot_against_width({}, out / "width.png", summary)}
    if cfg.name == "vectorization":
        paths["levels"] = plot_terrain_levels(run_dirs, out / "terrain_level.png")
    if cfg.name == "action-noise":
        paths["noise"] = plot_against_noise(summary, out / "noise.png")
    if cfg.name == "zmp" and cfg.push_test:
        firsts = [str(dirs[0]) for dirs in run_dirs.values() if dirs]
        push_test(firsts, out / "push")
        paths["push"] = out / "push" / "push_zmp.png"
    return paths


def plot_terrain_levels(run_dirs: dict[str, list[Path]], path: Path) -> Path:
    """Mean terrain level against env steps, per arm (mean over its seeds): paper Fig. 6."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for name, dirs in run_dirs.items():
        curves = [scalar_curve(d, "Curriculum/terrain_level") for d in dirs]
        curves = [c for c in curves if len(c[0])]
        if not curves:
            continue
        n = min(len(c[0]) for c in curves)
        steps = curves[0][0][:n]
        ax.plot(steps, np.mean([c[1][:n] for c in curves], axis=0), label=name)
    ax.set_xlabel("env steps")
    ax.set_ylabel("mean terrain level")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def scalar_curve(run_dir: Path, tag: str) -> tuple[np.ndarray, np.ndarray]:
    """(env steps, values) of one scalar over the whole run (`curves.read_scalars`: every
    events file, and train_log.csv where the events are gone); empty for a run that logged
    nothing yet."""
    from dbhl.learner.curves import env_steps_axis, has_scalars, read_scalars

    run = Path(run_dir)
    values = read_scalars(run).get(tag, {}) if has_scalars(run) else {}
    its = np.array(sorted(values), dtype=np.int64)
    return env_steps_axis(run)(its), np.array([values[i] for i in its])


def plot_against_noise(summary: dict, path: Path) -> Path:
    """Success rate (mean over settings) against sigma_AN: paper Fig. 7."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sigmas, means = [], []
    for name, res in summary.items():
        sigmas.append(float(name.split()[-1]))
        means.append(np.mean([m["success_rate"] for by_w in res.values() for m in by_w.values()]))
    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.plot(sigmas, means, marker="o")
    ax.set_xlabel("action noise sigma_AN")
    ax.set_ylabel("mean success rate")
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


__all__ = ["ExperimentConfig", "aggregate", "quick_config", "run_experiment"]
