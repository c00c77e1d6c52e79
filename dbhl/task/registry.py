"""Tasks registered by name: the full method and the paper's variants and ablations."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from dbhl.errors import check_choice
from dbhl.robot.figures import load_figures
from dbhl.task.config import TaskConfig
from dbhl.task.legs import LEG_KINDS


def dbhl() -> TaskConfig:
    """The full method: whole body (21 joints), ZMP reward, all randomization."""
    return TaskConfig(name="dbhl")


def dbhl_no_upper() -> TaskConfig:
    """Upper body (torso, arms) held at its default pose; the legs alone are the action."""
    legs = tuple(j for j in load_figures().controlled_joints if any(k in j for k in LEG_KINDS))
    cfg = dbhl()
    return replace(cfg, name="dbhl-no-upper", control=replace(cfg.control, action_joints=legs))


def dbhl_no_zmp() -> TaskConfig:
    cfg = dbhl()
    weights = dict(cfg.rewards.weights, zmp=0.0)
    return replace(cfg, name="dbhl-no-zmp", rewards=replace(cfg.rewards, weights=weights))


def _with_action_noise(sigma: float) -> Callable[[], TaskConfig]:
    def make() -> TaskConfig:
        cfg = dbhl()
        rand = cfg.randomization
        noise = replace(rand.action_noise, sigma=sigma, enabled=sigma > 0)
        return replace(cfg, name=f"dbhl-noise-{sigma:g}",
                       randomization=replace(rand, action_noise=noise))
    make.__doc__ = f"DBHL with multiplicative action noise sigma = {sigma:g} (ablation)."
    return make


def urg() -> TaskConfig:
    """The Unitree RL Gym baseline: legs only, phase-based gait rewards, its own observations."""
    from dbhl.task.urg import urg as urg_config

    return urg_config()


TASKS: dict[str, Callable[[], TaskConfig]] = {
    "dbhl": dbhl,
    "dbhl-no-upper": dbhl_no_upper,
    "dbhl-no-zmp": dbhl_no_zmp,
    "urg": urg,
    **{f"dbhl-noise-{s:g}": _with_action_noise(s) for s in (0.0, 0.01, 0.03, 0.1)},
}


def task_names() -> list[str]:
    return list(TASKS)


def make_task_config(name: str, **overrides) -> TaskConfig:
    """The named task's config, with top-level fields replaced (num_envs=..., seed=...)."""
    check_choice("task", name, tuple(TASKS))
    return replace(TASKS[name](), **overrides)
