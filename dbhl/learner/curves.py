"""Training curves of a run from its TensorBoard events: mean reward, episode length, terrain
level, a few per-term rewards, the per-head values, against env steps (`dbhl plot RUN`)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from dbhl.errors import DbhlError
from dbhl.files import save_figure

PANELS = (
    ("Train/mean_reward", "mean episode reward"),
    ("Train/mean_episode_length", "mean episode length (steps)"),
    ("Curriculum/terrain_level", "mean terrain level"),
    ("Perf/total_fps", "env steps/s (collection + update)"),
)
TERMS = ("lin_vel_tracking", "zmp", "angular_momentum", "alive", "action_smoothness",
         "feet_air_time")


def read_scalars(run_dir: str | os.PathLike) -> dict[str, dict[int, float]]:
    """{tag: {iteration: value}} over every events file of the run (a resume adds files)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    files = sorted(Path(run_dir).glob("events.out.tfevents.*"))
    if not files:
        raise DbhlError(f"{str(run_dir)!r} holds no TensorBoard events")
    out: dict[str, dict[int, float]] = {}
    for f in files:
        acc = EventAccumulator(str(f), size_guidance={"scalars": 0})
        acc.Reload()
        for tag in acc.Tags()["scalars"]:
            out.setdefault(tag, {}).update({e.step: e.value for e in acc.Scalars(tag)})
    return out


def plot_curves(run_dir: str | os.PathLike, path: str | os.PathLike,
                steps_per_iteration: int | None = None) -> Path:
    import json

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scalars = read_scalars(run_dir)
    if steps_per_iteration is None:
        cfg = json.loads((Path(run_dir) / "config.json").read_text())
        steps_per_iteration = cfg["env"]["num_envs"] * cfg["learner"]["num_steps_per_env"]

    def xy(tag: str) -> tuple[np.ndarray, np.ndarray]:
        d = scalars.get(tag, {})
        its = np.array(sorted(d))
        return (its + 1) * steps_per_iteration, np.array([d[i] for i in its])

    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5))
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
    ax.legend(fontsize=7)
    ax = axes.flat[5]
    for tag, label in (("Value/total", "V_total = Σ V_i"), ("Return/total", "return (Σ heads)")):
        x, y = xy(tag)
        if len(x):
            ax.plot(x, y, label=label)
    ax.set_title("critic", fontsize=10)
    ax.legend(fontsize=7)
    for ax in axes.flat:
        ax.set_xlabel("env steps", fontsize=8)
        ax.grid(alpha=0.3)
    return save_figure(fig, path, dpi=100)
