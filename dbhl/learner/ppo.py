"""PPO with a reward-vector critic (paper Sec. III-C) and the Eq. 12 symmetry loss.

A subclass of rsl-rl-lib 5.5.1's `PPO`; what changes:

- the critic has K outputs (one per reward term, the env's `reward_names` order) and the storage
  holds (T, N, K) rewards, values and returns (`VectorRolloutStorage`);
- `process_env_step` stores the per-term reward vector `extras["reward_terms"]` (checked against
  the scalar reward: its row sum) and bootstraps time-outs per head;
- `compute_returns` runs GAE per head (`dbhl.learner.gae`), sums the per-head advantages and
  normalizes the sum;
- the value loss is the SUM of the per-head (clipped) losses: rsl-rl's update averages its
  elementwise loss over (B, K), so the coefficient is scaled by K;
- the symmetry extension is `MirrorSymmetry` (policy and value terms of Eq. 12).

`value_heads="single"` is the ablation: one head on the env's scalar reward (K = 1, the same
code path). The minibatch update itself (surrogate, value clipping, entropy, adaptive lr, grad
clipping, multi-GPU) is rsl-rl's, unchanged.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from rsl_rl.algorithms import PPO
from rsl_rl.env import VecEnv
from rsl_rl.models import MLPModel
from rsl_rl.utils import resolve_class, resolve_obs_groups
from tensordict import TensorDict

from dbhl.errors import DbhlError, check_choice
from dbhl.learner.config import VALUE_HEADS
from dbhl.learner.gae import bootstrap_time_outs, generalized_advantages, normalize_advantages
from dbhl.learner.storage import VectorRolloutStorage
from dbhl.learner.symmetry import MirrorSymmetry

SINGLE_HEAD_NAME = "total"


def value_head_names(env: VecEnv, value_heads: str) -> tuple[str, ...]:
    """The critic's heads: the env's reward terms in order ("vector"), or one ("single")."""
    check_choice("algorithm.value_heads", value_heads, VALUE_HEADS)
    if value_heads == "single":
        return (SINGLE_HEAD_NAME,)
    names = getattr(env, "reward_names", None)
    if not names:
        raise DbhlError("value_heads='vector' needs the env's `reward_names` (the columns of "
                        "extras['reward_terms']); use value_heads='single' otherwise")
    return tuple(names)


class VectorPPO(PPO):
    """rsl-rl's PPO with K value heads and the symmetry loss of Eq. 12."""

    storage: VectorRolloutStorage
    symmetry: MirrorSymmetry | None

    def __init__(self, actor: MLPModel, critic: MLPModel, storage: VectorRolloutStorage, *,
                 reward_names: Sequence[str], value_heads: str = "vector",
                 symmetry_cfg: dict | None = None, rnd_cfg: dict | None = None,
                 reward_sum_tolerance: float = 1e-4, **ppo_kwargs: Any) -> None:
        check_choice("algorithm.value_heads", value_heads, VALUE_HEADS)
        if rnd_cfg:
            raise DbhlError("RND is not supported with the reward-vector PPO; rnd_cfg must be None")
        names = tuple(reward_names)
        if value_heads == "single" and len(names) != 1:
            raise DbhlError(f"value_heads='single' has one head; got {len(names)} names")
        if storage.num_heads != len(names):
            raise DbhlError(f"the storage has {storage.num_heads} value columns; allowed: "
                            f"{len(names)} (one per value head)")
        if symmetry_cfg and (actor.is_recurrent or critic.is_recurrent):
            raise DbhlError("the symmetry loss is not supported for recurrent models")
        super().__init__(actor, critic, storage, symmetry_cfg=None, rnd_cfg=None, **ppo_kwargs)
        self.value_heads = value_heads
        self.reward_names = names
        self.num_heads = len(names)
        self.reward_sum_tolerance = reward_sum_tolerance
        # rsl-rl's value loss is the mean over (B, K) elements; x K makes it the sum over heads
        self.summed_value_loss_coef = self.value_loss_coef  # the configured one, on the sum
        self.value_loss_coef = self.value_loss_coef * self.num_heads
        if symmetry_cfg:
            cfg = dict(symmetry_cfg)
            env = cfg.pop("env", None)
            self.symmetry = MirrorSymmetry(env, critic=self.critic, **cfg)
        self.rollout_stats: dict[str, float] = {}
        self.regrown_heads: tuple[list[str], list[str]] | None = None  # (added, dropped) on load
        self._reward_sum_error: torch.Tensor | None = None

    # ------------------------------------------------------------------ rollout
    def reward_vector(self, rewards: torch.Tensor, extras: dict) -> torch.Tensor:
        """(N, K) rewards for the heads: the env's per-term vector, or its scalar for "single".

        The vector's row sum must equal the scalar reward: an env that clips or rescales the
        summed reward (e.g. `rewards.only_positive`) has no per-term decomposition, and its
        vector critic would learn another return. The error is accumulated on the device every
        step and checked once per rollout (`compute_returns`), so the check costs no sync.
        """
        rewards = rewards.to(self.device)
        if self.value_heads == "single":
            return rewards.reshape(-1, 1)
        terms = extras.get("reward_terms")
        if terms is None:
            raise DbhlError("value_heads='vector' needs extras['reward_terms'] from the env")
        terms = terms.to(self.device, torch.float32)
        expected = (self.storage.num_envs, self.num_heads)
        if tuple(terms.shape) != expected:
            raise DbhlError(f"extras['reward_terms'] has shape {tuple(terms.shape)}; "
                            f"allowed: {expected}")
        names = extras.get("reward_names")
        if self.storage.step == 0 and names is not None and tuple(names) != self.reward_names:
            raise DbhlError(f"extras['reward_names'] {list(names)} differ from the critic's heads "
                            f"{list(self.reward_names)}")
        flat = rewards.reshape(-1)
        err = ((terms.sum(dim=1) - flat).abs() / (1.0 + flat.abs())).max()
        first = self.storage.step == 0 or self._reward_sum_error is None
        self._reward_sum_error = err if first else torch.maximum(self._reward_sum_error, err)
        return terms

    def check_reward_sum(self) -> None:
        """Raise if a reward of this rollout was not the row sum of its terms."""
        err = self._reward_sum_error
        self._reward_sum_error = None
        if err is not None and float(err) > self.reward_sum_tolerance:
            raise DbhlError(f"the reward is not the row sum of extras['reward_terms'] (relative "
                            f"error {float(err):.3g}): a clipped or rescaled reward (e.g. "
                            "rewards.only_positive) cannot be vectorized; use value_heads='single'")

    def process_env_step(self, obs: TensorDict, rewards: torch.Tensor, dones: torch.Tensor,
                         extras: dict) -> None:
        terms = self.reward_vector(rewards, extras)
        if "time_outs" in extras:
            terms = bootstrap_time_outs(terms, self.transition.values,
                                        extras["time_outs"].to(self.device), self.gamma)
        self.transition.rewards = terms  # the storage copies it
        self.transition.dones = dones
        self.storage.add_transition(self.transition)
        self.transition.clear()
        self.actor.reset(dones)
        self.critic.reset(dones)

    def compute_returns(self, obs: TensorDict) -> None:
        self.check_reward_sum()
        st = self.storage
        hidden = self.critic.get_hidden_state()
        last_values = self.critic(obs).detach()
        self.critic.reset(hidden_state=hidden)
        returns, advantages = generalized_advantages(st.rewards, st.values, st.dones, last_values,
                                                     self.gamma, self.lam)
        st.returns.copy_(returns)
        st.advantages = advantages.sum(dim=-1, keepdim=True)
        self._record_rollout_stats()
        if not self.normalize_advantage_per_mini_batch:
            st.advantages = normalize_advantages(st.advantages)

    def _record_rollout_stats(self) -> None:
        """Mean V_total = Σ V_i and the summed return, then per head, over the rollout."""
        st = self.storage
        values = st.values.mean(dim=(0, 1))
        returns = st.returns.mean(dim=(0, 1))
        flat = torch.cat([values.sum()[None], returns.sum()[None], values, returns]).tolist()
        k = self.num_heads
        stats = {"Value/total": flat[0], "Return/total": flat[1]}
        if self.value_heads == "vector":
            for i, name in enumerate(self.reward_names):
                stats[f"Value/{name}"] = flat[2 + i]
                stats[f"Return/{name}"] = flat[2 + k + i]
        self.rollout_stats = stats

    # ------------------------------------------------------------------ update
    def update(self) -> dict[str, float]:
        if self.symmetry is not None:
            self.symmetry.reset_stats()
        losses = super().update()
        losses["value"] *= self.num_heads  # report the sum of per-head losses, as optimized
        losses["kl"] = self.policy_kl()
        if self.symmetry is not None:
            losses.update(self.symmetry.stats())
        return losses

    @torch.no_grad()
    def policy_kl(self, max_samples: int = 4096) -> float:
        """Mean KL(old || new) of the policy over (up to `max_samples` of) the rollout just
        used: how far this update moved it (rsl-rl computes it per mini-batch for the adaptive
        lr and returns none). The storage still holds the rollout after `update()`."""
        st = self.storage
        obs = st.observations.flatten(0, 1)[:max_samples]
        old = tuple(p.flatten(0, 1)[:max_samples] for p in st.distribution_params)
        self.actor(obs, stochastic_output=True)
        kl = self.actor.get_kl_divergence(old, self.actor.output_distribution_params)
        return float(kl.mean())

    def compile(self, mode: str | None = None) -> None:
        super().compile(mode)
        if self.symmetry is not None:
            self.symmetry.critic = self.critic

    # ------------------------------------------------------------------ checkpoints
    def save(self) -> dict:
        saved = super().save()
        saved["value_heads"] = self.value_heads
        saved["reward_names"] = list(self.reward_names)
        return saved

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool,
             regrow_heads: bool = False) -> bool:
        """rsl-rl's load; with `regrow_heads` (a fork whose reward terms changed) the critic's
        output rows and their Adam moments are matched by term name: a kept term keeps its
        head, an added one starts at V = 0 with fresh moments, a dropped one goes."""
        names = loaded_dict.get("reward_names")
        loads_critic = load_cfg is None or load_cfg.get("critic")
        if loads_critic and names is not None and tuple(names) != self.reward_names:
            if not regrow_heads or self.value_heads != "vector":
                raise DbhlError(f"the checkpoint's value heads {names} differ from this run's "
                                f"{list(self.reward_names)}")
            return self._load_regrown(loaded_dict, load_cfg, strict, tuple(names))
        return super().load(loaded_dict, load_cfg, strict)

    def _output_layer(self) -> tuple[str, torch.nn.Linear]:
        """The critic's last Linear (its K value outputs), with its state_dict prefix."""
        named = [(k, m) for k, m in self._raw_critic.named_modules()
                 if isinstance(m, torch.nn.Linear)]
        if not named or named[-1][1].out_features != self.num_heads:
            raise DbhlError("the critic's last layer is not a Linear with one output per head; "
                            "its heads cannot be matched by name")
        return named[-1]

    def _load_regrown(self, loaded_dict: dict, load_cfg: dict | None, strict: bool,
                      names: tuple[str, ...]) -> bool:
        prefix, layer = self._output_layer()
        kept = [(i, names.index(k)) for i, k in enumerate(self.reward_names) if k in names]
        new_rows = torch.tensor([i for i, _ in kept], dtype=torch.long)
        old_rows = torch.tensor([j for _, j in kept], dtype=torch.long)

        def regrown(saved: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
            out = torch.zeros_like(like)
            out[new_rows] = saved.to(like)[old_rows]
            return out

        params = {"weight": layer.weight, "bias": layer.bias}
        critic = dict(loaded_dict["critic_state_dict"])
        for name, param in params.items():
            key = f"{prefix}.{name}"
            if key not in critic or critic[key].shape[0] != len(names):
                raise DbhlError(f"the checkpoint's critic has no {key} with {len(names)} rows")
            critic[key] = regrown(critic[key], param.detach())
        result = super().load({**loaded_dict, "critic_state_dict": critic}, load_cfg, strict)
        self.regrown_heads = ([k for k in self.reward_names if k not in names],
                              [k for k in names if k not in self.reward_names])
        if load_cfg is None or load_cfg.get("optimizer"):
            for param in params.values():  # Adam's moments were loaded with the old rows
                state = self.optimizer.state.get(param, {})
                for moment in ("exp_avg", "exp_avg_sq"):
                    if moment in state and state[moment].shape[0] == len(names):
                        state[moment] = regrown(state[moment], param.detach())
        return result

    # ------------------------------------------------------------------ construction
    @staticmethod
    def construct_algorithm(obs: TensorDict, env: VecEnv, cfg: dict, device: str) -> VectorPPO:
        """Build actor, K-head critic, vector storage and the algorithm from an OnPolicyRunner
        `train_cfg` (`LearnerConfig.to_rsl_rl()`)."""
        alg_class, alg_cfg = resolve_class(cfg["algorithm"])
        actor_class, actor_cfg = resolve_class(cfg["actor"])
        critic_class, critic_cfg = resolve_class(cfg["critic"])
        cfg["obs_groups"] = resolve_obs_groups(obs, cfg["obs_groups"], ["actor", "critic"])
        names = value_head_names(env, alg_cfg.get("value_heads", "vector"))
        if alg_cfg.get("symmetry_cfg"):
            alg_cfg["symmetry_cfg"] = {**alg_cfg["symmetry_cfg"], "env": env}
        actor = actor_class(obs, cfg["obs_groups"], "actor", env.num_actions, **actor_cfg)
        critic = critic_class(obs, cfg["obs_groups"], "critic", len(names), **critic_cfg)
        storage = VectorRolloutStorage(env.num_envs, cfg["num_steps_per_env"], obs,
                                       [env.num_actions], len(names), device)
        alg = alg_class(actor.to(device), critic.to(device), storage, device=device,
                        reward_names=names, multi_gpu_cfg=cfg.get("multi_gpu"), **alg_cfg)
        alg.compile(cfg.get("torch_compile_mode"))
        return alg
