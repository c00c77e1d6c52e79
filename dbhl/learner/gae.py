"""Per-head TD(λ) targets for a reward-vector critic (paper Sec. III-C).

Every head i has its own reward r^i, value V^i and GAE with the same γ and λ:

    δ^i_t = r^i_t + γ (1 − d_t) V^i(s_{t+1}) − V^i(s_t)
    A^i_t = δ^i_t + γ λ (1 − d_t) A^i_{t+1},      R^i_t = A^i_t + V^i(s_t)

GAE is linear in (r, V): with Σ_i V^i = V, the summed per-head advantage Σ_i A^i equals the scalar
GAE of the summed reward, so the policy gradient sees the same advantage as a single critic that
predicted V exactly; what differs is how V is learned (K separate TD targets).
"""

from __future__ import annotations

import torch


def bootstrap_time_outs(rewards: torch.Tensor, values: torch.Tensor, time_outs: torch.Tensor,
                        gamma: float) -> torch.Tensor:
    """r + γ V(s_t) where the episode was cut by a time limit, per head (rsl-rl's rule: the value
    of the last state stands in for the truncated tail). rewards, values (N, K); time_outs (N,)."""
    return rewards + gamma * values * time_outs.reshape(-1, 1).to(values.dtype)


def generalized_advantages(rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor,
                           last_values: torch.Tensor, gamma: float, lam: float
                           ) -> tuple[torch.Tensor, torch.Tensor]:
    """(returns, advantages), both (T, N, K), from rewards and values (T, N, K), dones (T, N) or
    (T, N, 1) (time-outs already bootstrapped into the rewards) and the values of the
    observations after the last step, (N, K)."""
    steps = rewards.shape[0]
    not_done = 1.0 - dones.reshape(steps, -1, 1).to(values.dtype)
    advantages = torch.empty_like(values)
    advantage = torch.zeros_like(last_values)
    next_values = last_values
    for t in reversed(range(steps)):
        delta = rewards[t] + not_done[t] * gamma * next_values - values[t]
        advantage = delta + not_done[t] * gamma * lam * advantage
        advantages[t] = advantage
        next_values = values[t]
    return advantages + values, advantages


def normalize_advantages(advantages: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """(A − mean) / (std + eps) over all entries, as rsl-rl's PPO does."""
    return (advantages - advantages.mean()) / (advantages.std() + eps)
