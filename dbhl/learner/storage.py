"""rsl-rl-lib's RolloutStorage with vector rewards, values and returns (one column per head)."""

from __future__ import annotations

import torch
from rsl_rl.storage import RolloutStorage
from tensordict import TensorDict

from dbhl.errors import DbhlError


class VectorRolloutStorage(RolloutStorage):
    """`rewards`, `values` and `returns` are (T, N, K); `advantages` stays (T, N, 1): the sum of
    the per-head advantages, which is what the policy loss reads. Everything else (observations,
    actions, log-probs, distribution parameters, the minibatch generators) is rsl-rl's, so batches
    carry (B, K) values and returns into PPO's value loss and the symmetry extension."""

    def __init__(self, num_envs: int, num_transitions_per_env: int, obs: TensorDict,
                 actions_shape: tuple[int, ...] | list[int], num_heads: int,
                 device: str | torch.device = "cpu") -> None:
        if num_heads < 1:
            raise DbhlError(f"num_heads={num_heads} is out of range; allowed: >= 1")
        super().__init__("rl", num_envs, num_transitions_per_env, obs, actions_shape, str(device))
        self.num_heads = num_heads
        shape = (num_transitions_per_env, num_envs, num_heads)
        self.rewards = torch.zeros(shape, device=self.device)
        self.values = torch.zeros(shape, device=self.device)
        self.returns = torch.zeros(shape, device=self.device)
        # the base copies `rewards.view(-1, 1)`: it gets this placeholder, then the vector
        # is written over it
        self._reward_placeholder = torch.zeros(num_envs, device=self.device)

    def add_transition(self, transition: RolloutStorage.Transition) -> None:
        rewards = transition.rewards
        expected = (self.num_envs, self.num_heads)
        if rewards is None or tuple(rewards.shape) != expected:
            got = None if rewards is None else tuple(rewards.shape)
            raise DbhlError(f"transition rewards have shape {got}; allowed: {expected}")
        if transition.values is None or tuple(transition.values.shape) != expected:
            got = None if transition.values is None else tuple(transition.values.shape)
            raise DbhlError(f"transition values have shape {got}; allowed: {expected} "
                            "(a critic with one output per value head)")
        transition.rewards = self._reward_placeholder
        try:
            super().add_transition(transition)
        finally:
            transition.rewards = rewards
        self.rewards[self.step - 1].copy_(rewards)
