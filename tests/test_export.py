"""The exported policy: ONNX equals the torch actor, policy.json round-trips and matches the
task's layout, and mismatched files are one-line errors."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from dbhl.cli.main import main
from dbhl.errors import DbhlError
from dbhl.export import load_contract, load_policy
from dbhl.learner.run import TrainingRun, TrainSettings


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    learner = {"num_steps_per_env": "4", "actor.hidden_dims": "64,32",
               "critic.hidden_dims": "32,32", "algorithm.num_learning_epochs": "1"}
    run = TrainingRun.start(TrainSettings(num_envs=4, max_iterations=2,
                                          env_overrides={"track": "flat_0.35"},
                                          learner_overrides=learner), root / "run")
    run.train(progress=False, export=True)
    return run


def test_onnx_equals_the_torch_actor_on_random_observations(trained):
    session, contract = load_policy(trained.run_dir)
    actor = trained.runner.alg.get_policy()
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(64, contract["onnx"]["input_size"], generator=gen) * 3.0
    from tensordict import TensorDict

    with torch.no_grad():
        expected = actor(TensorDict({"policy": obs}, batch_size=[64])).numpy()
    got = session.run(None, {"obs": obs.numpy()})[0]
    np.testing.assert_allclose(got, expected, atol=1e-5, rtol=0)
    assert np.abs(expected).max() > 1e-3  # not a trivially zero policy


def test_policy_json_round_trips_and_matches_the_task_layout(trained):
    contract = load_contract(trained.run_dir / "policy.json")
    env = trained.env
    assert contract == json.loads(json.dumps(contract))
    assert contract["observations"] == json.loads(json.dumps(env.observations.layouts()))
    assert contract["onnx"]["input_size"] == env.get_observations()["policy"].shape[1] == 279
    assert contract["onnx"]["output_size"] == env.num_actions == 21
    assert contract["actions"]["joints"] == list(env.action_joints)
    assert contract["control_dt"] == pytest.approx(0.02)
    assert contract["source"]["iteration"] == 2
    names = [t["name"] for t in contract["observations"]["policy"]]
    assert names[0] == "command" and all(t["history"] in (1, 4) for t in
                                         contract["observations"]["policy"])


def test_export_command_writes_the_same_policy(trained, tmp_path):
    assert main(["export", str(trained.run_dir), "--out", str(tmp_path)]) == 0
    a, _ = load_policy(trained.run_dir)
    b, contract = load_policy(tmp_path)
    x = np.random.default_rng(0).normal(size=(5, 279)).astype(np.float32)
    np.testing.assert_allclose(a.run(None, {"obs": x})[0], b.run(None, {"obs": x})[0],
                               atol=1e-6)


def test_mismatched_or_missing_contracts_are_clear_errors(trained, tmp_path):
    shutil.copy(trained.run_dir / "policy.onnx", tmp_path / "policy.onnx")
    with pytest.raises(DbhlError, match="no policy contract"):
        load_policy(tmp_path)
    contract = load_contract(trained.run_dir)
    contract["onnx"]["input_size"] = 100
    (tmp_path / "policy.json").write_text(json.dumps(contract))
    with pytest.raises(DbhlError, match="takes 279 observations but policy.json says 100"):
        load_policy(tmp_path)
    contract = load_contract(trained.run_dir)
    contract["control_dt"] = 0.01
    (tmp_path / "policy.json").write_text(json.dumps(contract))
    with pytest.raises(DbhlError, match="not the contract exported"):
        load_policy(tmp_path)
    (tmp_path / "policy.json").write_text("{")
    with pytest.raises(DbhlError, match="not valid JSON"):
        load_policy(tmp_path)
    (tmp_path / "policy.onnx").write_bytes(b"junk")
    (tmp_path / "policy.json").write_text(json.dumps(load_contract(trained.run_dir)))
    with pytest.raises(DbhlError, match="not a loadable ONNX"):
        load_policy(tmp_path)


def test_the_shipped_policy_loads_and_matches_the_current_task():
    """`make demo` runs the shipped policy: its contract must still be this code's task."""
    from dbhl.cli.demo import SHIPPED
    from dbhl.task.env import DbhlEnv
    from dbhl.task.registry import make_task_config

    session, contract = load_policy(SHIPPED)
    env = DbhlEnv(make_task_config(contract["task"], num_envs=1, track="flat_0.35"))
    assert contract["observations"]["policy"] == json.loads(json.dumps(
        env.observations.layouts()["policy"]))
    assert contract["actions"]["joints"] == list(env.action_joints)
    assert contract["source"]["iteration"] == 378 and contract["source"]["env_steps"] > 4e6
    obs = env.get_observations()["policy"].numpy()
    assert np.isfinite(session.run(None, {"obs": obs})[0]).all()
