"""Dotted config overrides: known paths only, parsed by type, validated by the configs."""

from __future__ import annotations

import pytest

from dbhl.errors import DbhlError
from dbhl.overrides import apply_overrides, parse_overrides
from dbhl.task.config import DEFAULT_WEIGHTS
from dbhl.task.registry import make_task_config


def test_overrides_reach_nested_fields_and_dicts():
    cfg = make_task_config("dbhl")
    new = apply_overrides(cfg, parse_overrides([
        "rewards.weights.zmp=2.5", "sim.substeps=8", "randomization.action_noise.sigma=0.1",
        "randomization.push.enabled=false", "commands.vx=-0.2,0.8", "num_envs=7"]))
    assert new.rewards.weights["zmp"] == 2.5 and new.sim.substeps == 8
    assert new.randomization.action_noise.sigma == 0.1
    assert new.randomization.push.enabled is False
    assert new.commands.vx == (-0.2, 0.8) and new.num_envs == 7
    assert cfg.rewards.weights["zmp"] == DEFAULT_WEIGHTS["zmp"] != 2.5  # the original is untouched


@pytest.mark.parametrize(("item", "needle"), [
    ("rewards.weights.zmpp=1", "did you mean 'zmp'"),
    ("sim.substep=4", "did you mean 'substeps'"),
    ("sim.substeps=four", "sim.substeps"),
    ("randomization.action_noise.sigma=-0.1", "sigma"),
    ("randomization.action_delay.delay_ms=20,4", "delay_ms"),
    ("commands.vx=1.0,-0.5", "commands.vx"),
    ("curriculum.grid.width_range=0.0,0.2", "width_range"),
    ("noequals", "dotted.path=value"),
])
def test_bad_overrides_are_one_line_errors(item, needle):
    with pytest.raises(DbhlError, match=needle) as err:
        apply_overrides(make_task_config("dbhl"), parse_overrides([item]))
    assert "\n" not in str(err.value)
