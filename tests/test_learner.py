"""The reward-vector critic: per-head GAE by hand, linearity, storage, configs, and convergence
of every head to its term's closed-form value on a toy env (and the single head to their sum)."""

from __future__ import annotations

import dataclasses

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
    cpu_learner_config,
    default_learner_config,
)
from dbhl.learner.gae import bootstrap_time_outs, generalized_advantages, normalize_advantages
from dbhl.learner.toy import ToyVecEnv
from dbhl.overrides import apply_overrides


@pytest.fixture(autouse=True)
def _one_thread():
    """Small networks: one intra-op thread is faster and keeps timings stable."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _toy_config(value_heads: str = "vector", *, steps: int = 24, gamma: float = 0.8,
                lam: float = 0.95, **ppo) -> LearnerConfig:
    return LearnerConfig(
        num_steps_per_env=steps,
        algorithm=PpoConfig(value_heads=value_heads, gamma=gamma, lam=lam, schedule="fixed",
                            num_mini_batches=2, **ppo),
        actor=ActorConfig(hidden_dims=(16,)),
        critic=CriticConfig(hidden_dims=(64, 64)),
        symmetry=SymmetryConfig(enabled=False))


def _toy_alg(env: ToyVecEnv, cfg: LearnerConfig) -> VectorPPO:
    return VectorPPO.construct_algorithm(env.get_observations(), env, cfg.to_rsl_rl(), "cpu")


# ---------------------------------------------------------------- GAE


def test_per_head_gae_matches_a_hand_computation():
    """gamma 0.9, lambda 0.8, two heads, two worlds, three steps. World 0: a time-out after
    step 1 (its reward gets + gamma V(s_1) per head), a termination after step 2. World 1: no
    episode end, so the value of the observation after the rollout (10, 10) bootstraps."""
    env = ToyVecEnv(num_envs=2)
    alg = _toy_alg(env, _toy_config(steps=3, gamma=0.9, lam=0.8))
    last = alg.critic.mlp[-1]  # the critic outputs (10, 10) on any observation
    with torch.no_grad():
        last.weight.zero_()
        last.bias.fill_(10.0)
    rewards = torch.tensor([[[1.0, 0.5], [1.0, 1.0]],
                            [[1.0, 0.5], [1.0, 1.0]],
                            [[2.0, -1.0], [1.0, 1.0]]])
    values = torch.tensor([[[2.0, 1.0], [0.0, 0.0]],
                           [[3.0, 2.0], [0.0, 0.0]],
                           [[1.0, 0.5], [0.0, 0.0]]])
    dones = torch.tensor([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    time_outs = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    obs = env.get_observations()
    with torch.inference_mode():
        for t in range(3):
            alg.act(obs)
            alg.transition.values = values[t]
            alg.process_env_step(obs, rewards[t].sum(1), dones[t],
                                 {"time_outs": time_outs[t], "reward_terms": rewards[t],
                                  "reward_names": env.reward_names})
        alg.compute_returns(obs)
    st = alg.storage
    # world 0, head 1: deltas 1 + .9*3 - 2 = 1.7 | (1 + .9*3) - 3 = .7 | 2 - 1 = 1
    #          head 2: deltas .5 + .9*2 - 1 = 1.3 | (.5 + .9*2) - 2 = .3 | -1 - .5 = -1.5
    adv0 = torch.tensor([[1.7 + 0.72 * 0.7, 1.3 + 0.72 * 0.3], [0.7, 0.3], [1.0, -1.5]])
    # world 1: deltas 1, 1, 1 + .9*10 = 10 -> A = 6.904, 8.2, 10 on both heads
    adv1 = torch.tensor([[6.904, 6.904], [8.2, 8.2], [10.0, 10.0]])
    torch.testing.assert_close(st.returns[:, 0], adv0 + values[:, 0])
    torch.testing.assert_close(st.returns[:, 1], adv1 + values[:, 1])
    torch.testing.assert_close(st.rewards[1, 0], torch.tensor([1.0 + 0.9 * 3.0, 0.5 + 0.9 * 2.0]))
    summed = torch.stack([adv0.sum(1), adv1.sum(1)], dim=1)[..., None]  # (T, N, 1)
    torch.testing.assert_close(st.advantages, normalize_advantages(summed))
    assert alg.rollout_stats["Value/total"] == pytest.approx(float(values.sum(-1).mean()))
    assert set(alg.rollout_stats) == {"Value/total", "Return/total", "Value/big", "Value/small",
                                      "Return/big", "Return/small"}


def test_summed_head_advantages_equal_the_scalar_gae_of_the_summed_reward():
    gen = torch.Generator().manual_seed(3)
    T, N, K, gamma, lam = 16, 8, 5, 0.99, 0.95
    rewards = torch.randn(T, N, K, generator=gen)
    values = torch.randn(T, N, K, generator=gen)
    last = torch.randn(N, K, generator=gen)
    dones = (torch.rand(T, N, generator=gen) < 0.2).float()
    time_outs = dones * (torch.rand(T, N, generator=gen) < 0.5).float()
    r = torch.stack([bootstrap_time_outs(rewards[t], values[t], time_outs[t], gamma)
                     for t in range(T)])
    returns, adv = generalized_advantages(r, values, dones, last, gamma, lam)
    r1 = torch.stack([bootstrap_time_outs(rewards[t].sum(-1, keepdim=True),
                                          values[t].sum(-1, keepdim=True), time_outs[t], gamma)
                      for t in range(T)])
    returns1, adv1 = generalized_advantages(r1, values.sum(-1, keepdim=True), dones,
                                            last.sum(-1, keepdim=True), gamma, lam)
    torch.testing.assert_close(adv.sum(-1, keepdim=True), adv1, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(returns.sum(-1, keepdim=True), returns1, rtol=1e-5, atol=1e-5)


# ---------------------------------------------------------------- reward vector checks


def test_reward_must_be_the_row_sum_of_the_terms_and_names_must_match():
    env = ToyVecEnv(num_envs=4)
    alg = _toy_alg(env, _toy_config(steps=2))
    obs = env.get_observations()
    terms = torch.ones(4, 2)
    with torch.inference_mode():
        alg.act(obs)
        alg.process_env_step(obs, terms.sum(1), torch.zeros(4), {"reward_terms": terms})
        alg.act(obs)  # a clipped sum at any step of the rollout is caught when it ends
        alg.process_env_step(obs, terms.sum(1).clamp(max=1.5), torch.zeros(4),
                             {"reward_terms": terms})
        with pytest.raises(DbhlError, match="row sum"):
            alg.compute_returns(obs)
        alg.storage.clear()
        alg.act(obs)
        with pytest.raises(DbhlError, match="reward_names"):
            alg.process_env_step(obs, terms.sum(1), torch.zeros(4),
                                 {"reward_terms": terms, "reward_names": ["a", "b"]})
        with pytest.raises(DbhlError, match="reward_terms"):
            alg.process_env_step(obs, terms.sum(1), torch.zeros(4), {})
        with pytest.raises(DbhlError, match="shape"):
            alg.process_env_step(obs, terms.sum(1), torch.zeros(4),
                                 {"reward_terms": torch.ones(4, 3)})


def test_single_head_reads_the_scalar_reward():
    env = ToyVecEnv(num_envs=4)
    alg = _toy_alg(env, _toy_config("single", steps=2))
    assert alg.critic.mlp[-1].out_features == 1 and alg.reward_names == ("total",)
    obs = env.get_observations()
    with torch.inference_mode():
        alg.act(obs)
        alg.process_env_step(obs, torch.full((4,), 7.0), torch.zeros(4), {})  # no terms needed
    assert torch.equal(alg.storage.rewards[0], torch.full((4, 1), 7.0))


# ---------------------------------------------------------------- convergence on the toy


def _train_toy(value_heads: str, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """A short PPO run (the toy's rewards ignore the action, so the values do not depend on the
    policy), lr annealed 1e-3 -> 3e-4 -> 1e-4 so the optimizer noise does not hide the targets.
    Returns the critic on every state and the closed-form values."""
    torch.manual_seed(seed)
    env = ToyVecEnv(num_envs=32, episode_length=10, rewards=(1.0, 0.01), seed=seed)
    cfg = _toy_config(value_heads, steps=16)
    runner = VectorOnPolicyRunner(env, cfg.to_rsl_rl(), log_dir=None)
    for iterations, lr in ((25, 1e-3), (10, 3e-4), (10, 1e-4)):
        runner.alg.learning_rate = lr
        for group in runner.alg.optimizer.param_groups:
            group["lr"] = lr
        runner.learn(iterations)
    states = env.all_states()
    runner.alg.eval_mode()
    with torch.no_grad():
        predicted = runner.alg.critic(states)
    return predicted, env.true_values(states["critic"], cfg.algorithm.gamma)


def _relative_errors(predicted: torch.Tensor, true: torch.Tensor) -> list[float]:
    """Per head: max |V_hat - V| over the states / max |V|."""
    return ((predicted - true).abs().amax(0) / true.abs().amax(0)).tolist()


def test_each_head_converges_to_its_terms_value():
    predicted, true = _train_toy("vector")
    assert predicted.shape == (20, 2)
    assert true[:, 1].max() == pytest.approx(0.05)  # the small term: 100x smaller
    errors = _relative_errors(predicted, true)
    assert max(errors) < 0.02, errors


def test_single_head_converges_to_the_summed_value():
    predicted, true = _train_toy("single")
    assert predicted.shape == (20, 1)
    errors = _relative_errors(predicted, true.sum(1, keepdim=True))
    assert max(errors) < 0.02, errors


# ---------------------------------------------------------------- configs


def test_configs_defaults_and_rsl_rl_dict():
    cfg = LearnerConfig()
    a = cfg.algorithm
    assert (cfg.num_steps_per_env, a.num_learning_epochs, a.num_mini_batches) == (24, 5, 4)
    assert (a.learning_rate, a.schedule, a.desired_kl, a.entropy_coef) == (1e-3, "adaptive",
                                                                           0.01, 0.01)
    assert (a.gamma, a.lam, a.clip_param, a.max_grad_norm) == (0.99, 0.95, 0.2, 1.0)
    assert cfg.actor.hidden_dims == cfg.critic.hidden_dims == (512, 256, 128)
    assert a.value_heads == "vector" and cfg.symmetry.enabled
    d = cfg.to_rsl_rl()
    assert d["algorithm"]["class_name"] == "dbhl.learner.ppo:VectorPPO"
    assert d["obs_groups"] == {"actor": ["policy"], "critic": ["critic"]}
    assert d["actor"]["distribution_cfg"]["class_name"].endswith("GaussianDistribution")
    assert d["algorithm"]["symmetry_cfg"]["mirror_loss_coeff"] == cfg.symmetry.coef
    assert cpu_learner_config().actor.hidden_dims != cfg.actor.hidden_dims
    assert default_learner_config("cuda:0") == cfg
    over = apply_overrides(cfg, {"algorithm.value_heads": "single", "symmetry.coef": "0.5",
                                 "critic.hidden_dims": "64,32,16"})
    assert over.algorithm.value_heads == "single" and over.symmetry.coef == 0.5
    assert over.critic.hidden_dims == (64, 32, 16)
    for bad in ({"algorithm.value_heads": "many"}, {"algorithm.gamma": "1.5"},
                {"symmetry.coef": "-1"}, {"actor.activation": "nope"}):
        with pytest.raises(DbhlError):
            apply_overrides(cfg, bad)
    with pytest.raises(DbhlError):
        dataclasses.replace(cfg, num_steps_per_env=0)


def test_the_progress_text_shows_a_dash_before_the_first_episode_ends(tmp_path):
    env = ToyVecEnv(num_envs=4, episode_length=10, rewards=(1.0, 0.01), seed=0)
    runner = VectorOnPolicyRunner(env, _toy_config(steps=4).to_rsl_rl(),
                                  log_dir=str(tmp_path))  # the logger counts episodes then
    text = runner.progress_text()
    assert "reward -" in text and "ep.len -" in text and "nan" not in text
    runner.learn(3)  # 12 steps: the 10-step episodes have ended
    text = runner.progress_text()
    assert "reward -" not in text and "nan" not in text
