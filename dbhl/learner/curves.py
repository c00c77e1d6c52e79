"""Training curves of a run from its TensorBoard events: mean reward, episode length, terrain
level, a few per-term rewards, the per-head values, against env steps (`dbhl plot RUN`). A folder
without events but with `train_log.csv` (a shipped policy: every iteration's scalars, one column
per tag) is plotted from that."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from dbhl.errors import DbhlError
from dbhl.files import save_figure

LOG_CSV = "train_log.csv"  # columns: iteration, env_steps, then one per TensorBoard tag

PANELS = (
    ("Train/mean_reward", "mean episode reward"),
    ("Train/mean_episode_length", "mean episode length (steps)"),
    ("Curriculum/terrain_level", "mean terrain level"),
    ("Perf/total_fps", "env steps/s (collection + update)"),
)
TERMS = ("lin_vel_tracking", "zmp", "angular_momentum", "alive", "termination",
         "action_smoothness", "feet_air_time")


# what `write_log_csv` keeps by default: the curves, the termination reasons, the critic
LOG_PREFIXES = ("Train/", "Curriculum/", "Episode/", "Episode_Termination/", "Episode_Reward/",
                "Perf/", "Loss/", "Policy/", "Value/total", "Return/total", "Sim/")
# rsl_rl also logs Train/* against wall-clock seconds as "<tag>/time": those steps are seconds,
# not iterations, so the readers below leave them out
WALL_CLOCK_SUFFIX = "/time"


def event_files(run_dir: str | os.PathLike) -> list[Path]:
    """The run's TensorBoard events files, oldest first (a resume adds one)."""
    return sorted(Path(run_dir).glob("events.out.tfevents.*"))


def has_scalars(run_dir: str | os.PathLike) -> bool:
    """Whether `read_scalars` has anything to read: events, or a `train_log.csv`."""
    return bool(event_files(run_dir)) or (Path(run_dir) / LOG_CSV).is_file()


def read_scalars(run_dir: str | os.PathLike) -> dict[str, dict[int, float]]:
    """{tag: {iteration: value}} of the whole run: its `train_log.csv` (the iterations of earlier
    segments, e.g. a lineage cloned without its events), then every events file over it (a
    resume adds files)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    if not has_scalars(run_dir):
        raise DbhlError(f"{str(run_dir)!r} holds no TensorBoard events (nor {LOG_CSV})")
    files = event_files(run_dir)
    csv_path = Path(run_dir) / LOG_CSV
    out: dict[str, dict[int, float]] = read_log_csv(csv_path) if csv_path.is_file() else {}
    for f in files:
        acc = EventAccumulator(str(f), size_guidance={"scalars": 0})
        acc.Reload()
        for tag in acc.Tags()["scalars"]:
            if tag.endswith(WALL_CLOCK_SUFFIX):
                continue
            out.setdefault(tag, {}).update({e.step: e.value for e in acc.Scalars(tag)})
    return out


def read_log_csv(path: str | os.PathLike) -> dict[str, dict[int, float]]:
    """{tag: {iteration: value}} from a `train_log.csv` (empty cells: no value that iteration)."""
    import csv

    out: dict[str, dict[int, float]] = {}
    try:
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                it = int(row.pop("iteration"))
                row.pop("env_steps", None)
                for tag, value in row.items():
                    if tag and value not in (None, "") and not tag.endswith(WALL_CLOCK_SUFFIX):
                        out.setdefault(tag, {})[it] = float(value)
    except (KeyError, TypeError, ValueError) as err:
        raise DbhlError(f"{str(path)!r} is not a training log (iteration, env_steps, tags...: "
                        f"{err})") from None
    return out


def env_steps_axis(run_dir: str | os.PathLike, steps_per_iteration: int | None = None
                   ) -> Callable[[np.ndarray], np.ndarray]:
    """Iterations -> env steps at their end, for this run's iterations. A fork counts on from
    the source's env steps at the fork point (`run.json`'s `forked_from`) at its own steps per
    iteration, which may differ from the source's (a fork may change the rollout length)."""
    import json

    run_dir = Path(run_dir)
    if steps_per_iteration is None:
        cfg = json.loads((run_dir / "config.json").read_text())
        steps_per_iteration = cfg["env"]["num_envs"] * cfg["learner"]["num_steps_per_env"]
    it0, steps0 = 0, 0
    try:
        fork = json.loads((run_dir / "run.json").read_text()).get("forked_from") or {}
        it0, steps0 = int(fork["iteration"]), int(fork["env_steps"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        pass  # not a fork (or a fork recorded before the fork point's env steps were kept)
    spi = int(steps_per_iteration)
    return lambda its: steps0 + (np.asarray(its, dtype=np.int64) + 1 - it0) * spi


def write_log_csv(run_dir: str | os.PathLike, prefixes: tuple[str, ...] = LOG_PREFIXES,
                  steps_per_iteration: int | None = None) -> Path:
    """`train_log.csv` of the whole run (CSV + events, see `read_scalars`): one row per
    iteration, the tags starting with one of `prefixes`; written atomically."""
    import csv
    import io

    from dbhl.files import atomic_path

    run_dir = Path(run_dir)
    scalars = {t: v for t, v in read_scalars(run_dir).items() if t.startswith(prefixes)}
    env_steps = env_steps_axis(run_dir, steps_per_iteration)
    tags = sorted(scalars)
    its = sorted({i for d in scalars.values() for i in d})
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["iteration", "env_steps", *tags])
    for it, steps in zip(its, env_steps(np.array(its, dtype=np.int64)).tolist(), strict=True):
        w.writerow([it, steps,
                    *(f"{scalars[t][it]:.6g}" if it in scalars[t] else "" for t in tags)])
    path = run_dir / LOG_CSV
    with atomic_path(path) as tmp:
        Path(tmp).write_text(buf.getvalue())
    return path


def plot_curves(run_dir: str | os.PathLike, path: str | os.PathLike,
                steps_per_iteration: int | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scalars = read_scalars(run_dir)
    env_steps = env_steps_axis(run_dir, steps_per_iteration)

    def xy(tag: str) -> tuple[np.ndarray, np.ndarray]:
        d = scalars.get(tag, {})
        its = np.array(sorted(d), dtype=np.int64)
        return env_steps(its), np.array([d[i] for i in its])

    fig, axes = plt.subplots(3, 3, figsize=(13, 9.5))
    for ax, (tag, title) in zip(axes.flat, PANELS, strict=False):
        x, y = xy(tag)
        ax.plot(x, y)
        ax.set_title(title, fontsize=10)
    ax = axes.flat[4]
    for term in TERMS:
        x, y = xy(f"Episode_Reward/{term}")
        if len(x):
            ax.plot(x, y, label=term)
    ax.set_title("per-term episode reward (per s)", fontsize=10)
    _legend(ax)
    ax = axes.flat[5]
    for tag, label in (("Value/total", "V_total = Σ V_i"), ("Return/total", "return (Σ heads)")):
        x, y = xy(tag)
        if len(x):
            ax.plot(x, y, label=label)
    ax.set_title("critic", fontsize=10)
    _legend(ax)
    ax = axes.flat[6]
    for tag in sorted(t for t in scalars if t.startswith("Episode_Termination/")):
        x, y = xy(tag)
        if len(x) and np.nanmax(y) > 0:
            ax.plot(x, y, label=tag.split("/")[1], lw=0.8)
    ax.set_title("why episodes end (share of the ending ones)", fontsize=10)
    _legend(ax)
    ax = axes.flat[7]
    for tag, label in (("Episode/forward_velocity", "forward velocity"),
                       ("Episode/command_vx", "commanded v_x"),
                       ("Curriculum/training_level", "training curriculum s")):
        x, y = xy(tag)
        if len(x):
            ax.plot(x, y, label=label, lw=0.8)
    ax.set_title("forward velocity (m/s), training level", fontsize=10)
    _legend(ax)
    _plot_lineage(axes.flat[8], Path(run_dir))
    for ax in axes.flat:
        ax.set_xlabel("env steps", fontsize=8)
        ax.grid(alpha=0.3)
    return save_figure(fig, path, dpi=100)


def _plot_lineage(ax, run_dir: Path) -> None:
    """Success at each evaluation of a lineage record (LINEAGE.json), against env steps."""
    import json

    ax.set_title("success at each lineage evaluation", fontsize=10)
    path = run_dir / "LINEAGE.json"
    if not path.is_file():
        ax.text(0.5, 0.5, "no LINEAGE.json", ha="center", va="center", transform=ax.transAxes)
        return
    series: dict[str, list[tuple[int, float]]] = {}
    for seg in json.loads(path.read_text()).get("segments", []):
        for name, res in (seg.get("eval") or {}).items():
            for setting, m in res.get("settings", {}).items():
                series.setdefault(f"{name} {setting}", []).append(
                    (seg["end_env_steps"], m["success_rate"]))
    for label, pts in sorted(series.items()):
        ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", label=label, lw=0.8)
    ax.set_ylim(-0.02, 1.02)
    _legend(ax, 6)


def _legend(ax, size: int = 7) -> None:
    if ax.get_legend_handles_labels()[0]:  # a panel with no curve (yet) gets no legend
        ax.legend(fontsize=size)
