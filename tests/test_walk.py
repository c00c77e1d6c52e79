"""The time-to-walk protocol (dbhl experiment walk) on a tiny budget."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dbhl.errors import DbhlError
from dbhl.experiments.runner import QUICK_LEARNER
from dbhl.experiments.walk import (
    WALK_SETTINGS,
    WalkArm,
    WalkConfig,
    first_walk,
    parse_arm,
    run_walk,
)


def _tiny(out: Path, **kw) -> WalkConfig:
    return WalkConfig(out=out, arms=(WalkArm("a"), WalkArm("b", env_overrides={
        "rewards.weights.zmp": "0.1"})), env_steps=32, eval_every=16, num_envs=4, episodes=1,
        duration_s=0.5, base_learner_overrides=dict(QUICK_LEARNER), **kw)


def test_walk_trains_evaluates_at_each_point_and_resumes(tmp_path):
    cfg = _tiny(tmp_path)
    record = run_walk(cfg, log=lambda s: None)
    for key in ("a/seed0", "b/seed0"):
        pts = record["points"][key]
        assert [p["env_steps"] for p in pts] == [16, 32]  # 4 worlds x 4 steps per iteration
        assert [p["iteration"] for p in pts] == [1, 2]
        for p in pts:
            assert set(p["settings"]) == set(WALK_SETTINGS)
            assert all(0.0 <= m["success_rate"] <= 1.0 and m["episodes"] == 1
                       for m in p["settings"].values())
            assert (tmp_path / "points" / key / str(p["env_steps"]) / "policy.onnx").is_file()
    # the arm's override reached its run (and only its run)
    conf = json.loads((tmp_path / "runs" / "b" / "seed0" / "config.json").read_text())
    assert conf["env"]["rewards"]["weights"]["zmp"] == 0.1
    conf = json.loads((tmp_path / "runs" / "a" / "seed0" / "config.json").read_text())
    assert conf["env"]["rewards"]["weights"]["zmp"] != 0.1
    assert "| a | 0 |" in (tmp_path / "walk.md").read_text()
    assert (tmp_path / "walk.png").stat().st_size > 0

    # run again: every point is done, nothing trains
    said: list[str] = []
    again = run_walk(cfg, log=said.append)
    assert again["points"] == record["points"] and said == []
    # a larger budget continues the same runs from their checkpoints
    more = run_walk(WalkConfig(**{**vars(cfg), "env_steps": 48}), log=said.append)
    assert [p["env_steps"] for p in more["points"]["a/seed0"]] == [16, 32, 48]
    assert any("training to iteration 3" in s for s in said)


def test_first_walk_needs_both_gate_settings():
    def point(steps, open_, path):
        return {"env_steps": steps, "settings": {"open": {"success_rate": open_},
                                                 "path": {"success_rate": path}}}
    pts = [point(30, 0.9, 0.9), point(10, 0.9, 0.1), point(20, 0.8, 0.85)]
    assert first_walk(pts, 0.8)["env_steps"] == 20
    assert first_walk(pts, 0.95) is None


def test_parse_arm():
    arm = parse_arm("x=env.rewards.weights.zmp=0.5 learner.algorithm.entropy_coef=0.005")
    assert arm.name == "x" and arm.task == "dbhl"
    assert arm.env_overrides == {"rewards.weights.zmp": "0.5"}
    assert arm.learner_overrides == {"algorithm.entropy_coef": "0.005"}
    assert parse_arm("plain") == WalkArm("plain")
    with pytest.raises(DbhlError, match="allowed: env"):
        parse_arm("x=rewards.zmp=1")
    with pytest.raises(DbhlError, match="distinct"):
        WalkConfig(out=Path("."), arms=(WalkArm("a"), WalkArm("a")))
