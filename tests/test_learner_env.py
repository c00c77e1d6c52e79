"""The learner on the real task (one PPO update with the 20-head critic) and through rsl-rl-lib's
OnPolicyRunner: per-head values in the TensorBoard log, checkpoint round trip."""

from __future__ import annotations

import math

import pytest
import torch

from dbhl.errors import DbhlError
from dbhl.learner import (
    ActorConfig,
    CriticConfig,
    LearnerConfig,
    PpoConfig,
    SymmetryConfig,
    VectorOnPolicyRunner,
    VectorPPO,
)
from dbhl.learner.toy import ToyVecEnv
from dbhl.task.env import DbhlEnv
from dbhl.task.registry import make_task_config


def _small(steps: int = 4, value_heads: str = "vector", **symmetry) -> LearnerConfig:
    return LearnerConfig(
        num_steps_per_env=steps,
        algorithm=PpoConfig(value_heads=value_heads, num_learning_epochs=1, num_mini_batches=2),
        actor=ActorConfig(hidden_dims=(32, 32)), critic=CriticConfig(hidden_dims=(32, 32)),
        symmetry=SymmetryConfig(**symmetry))


@pytest.mark.parametrize("augmentation", [False, True])
def test_one_ppo_update_on_the_dbhl_task_with_the_vector_critic(augmentation):
    env = DbhlEnv(make_task_config("dbhl", num_envs=4, track="flat_0.35"))
    cfg = _small(data_augmentation=augmentation)
    alg = VectorPPO.construct_algorithm(env.get_observations(), env, cfg.to_rsl_rl(), "cpu")
    assert alg.critic.mlp[-1].out_features == len(env.reward_names) == 21
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(cfg.num_steps_per_env):
            actions = alg.act(obs)
            obs, rewards, dones, extras = env.step(actions)
            alg.process_env_step(obs, rewards, dones, extras)
        alg.compute_returns(obs)
    assert alg.storage.returns.shape == (4, 4, 21)
    losses = alg.update()
    assert {"value", "surrogate", "entropy", "symmetry", "symmetry_policy",
            "symmetry_value", "kl"} <= set(losses)
    assert losses["kl"] >= 0.0
    assert all(math.isfinite(v) for v in losses.values()), losses
    stats = alg.rollout_stats
    assert stats["Value/total"] == pytest.approx(sum(stats[f"Value/{n}"]
                                                     for n in env.reward_names), abs=1e-4)
    assert {"Return/zmp", "Value/lin_vel_tracking"} <= set(stats)


def test_runner_logs_per_head_values_and_checkpoints_round_trip(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    env = ToyVecEnv(num_envs=8)
    runner = VectorOnPolicyRunner(env, _small(steps=8).to_rsl_rl(), log_dir=str(tmp_path))
    runner.learn(2)
    events = EventAccumulator(str(tmp_path))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"Value/total", "Return/total", "Value/big", "Return/small", "Loss/value",
            "Loss/symmetry_value"} <= tags

    path = tmp_path / "model.pt"
    runner.save(str(path))
    saved = torch.load(path, weights_only=True)
    assert saved["reward_names"] == ["big", "small"] and saved["value_heads"] == "vector"
    other = VectorOnPolicyRunner(ToyVecEnv(num_envs=8), _small(steps=8).to_rsl_rl())
    other.load(str(path))
    for a, b in zip(runner.alg.critic.state_dict().values(),
                    other.alg.critic.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    renamed = VectorOnPolicyRunner(ToyVecEnv(num_envs=8, reward_names=("a", "b")),
                                   _small(steps=8).to_rsl_rl())
    with pytest.raises(DbhlError, match="value heads"):
        renamed.load(str(path))
