"""A toy rsl-rl VecEnv whose per-term values are known in closed form (tests of the critic).

Every world runs episodes of `episode_length` steps and gets the same per-step reward vector
`rewards` (e.g. r1 = 1, r2 = 0.01) whatever the action. Even worlds end an episode by a
termination, odd worlds by a time-out. The state is (t, kind), kind 0: terminating, 1: timed-out;
actor and critic observe it one-hot (2 L entries, index kind * L + t), so any critic can
represent the values exactly and a test measures the targets, not function approximation.
Under rsl-rl's time-out bootstrap (r + γ V(s_t) at the time-out step) the value of term i is

    terminating worlds:  V^i(t) = r_i (1 − γ^(L − t)) / (1 − γ)
    timed-out worlds:    V^i(t) = r_i / (1 − γ)

(`true_values`). The mirror G reverses the action components and leaves the observation
unchanged, so `symmetry_augmentation` gives the symmetry loss something to act on.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from dbhl.errors import DbhlError
from dbhl.robot.mirror import MirrorMap
from dbhl.task.symmetry import ObsMirror, SymmetryAugmentation


class ToyVecEnv(VecEnv):
    """Constant per-term rewards, fixed-length episodes, terminations and time-outs."""

    def __init__(self, num_envs: int = 64, episode_length: int = 10,
                 rewards: Sequence[float] = (1.0, 0.01),
                 reward_names: Sequence[str] = ("big", "small"), num_actions: int = 2,
                 device: str | torch.device = "cpu", seed: int = 0) -> None:
        if len(rewards) != len(reward_names) or not rewards:
            raise DbhlError("toy env: one name per reward term, at least one term")
        if num_envs < 1 or episode_length < 1 or num_actions < 1:
            raise DbhlError("toy env: num_envs, episode_length and num_actions must be >= 1")
        self.num_envs, self.num_actions = num_envs, num_actions
        self.max_episode_length = episode_length
        self.device = torch.device(device)
        self.cfg = {"num_envs": num_envs, "episode_length": episode_length,
                    "rewards": list(rewards), "reward_names": list(reward_names)}
        self.reward_names = list(reward_names)
        self.reward_vector = torch.tensor(rewards, dtype=torch.float32, device=self.device)
        gen = torch.Generator(device=self.device).manual_seed(seed)
        self.episode_length_buf = torch.randint(0, episode_length, (num_envs,), generator=gen,
                                                device=self.device)
        self.times_out = torch.arange(num_envs, device=self.device) % 2 == 1
        swap = MirrorMap(joints=tuple(f"a{i}" for i in range(num_actions)),
                         perm=tuple(reversed(range(num_actions))), sign=(1.0,) * num_actions)
        dim = 2 * episode_length
        identity = ObsMirror(tuple(range(dim)), (1.0,) * dim)
        self.symmetry_augmentation = SymmetryAugmentation(
            {"policy": identity, "critic": identity}, swap)

    def state_index(self) -> torch.Tensor:
        """(N,) index kind * L + t of each world's state."""
        return self.times_out.long() * self.max_episode_length + self.episode_length_buf

    def _state(self) -> torch.Tensor:
        return torch.nn.functional.one_hot(self.state_index(), 2 * self.max_episode_length).to(
            torch.float32)

    def get_observations(self) -> TensorDict:
        s = self._state()
        return TensorDict({"policy": s, "critic": s.clone()}, batch_size=[self.num_envs],
                          device=self.device)

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        if tuple(actions.shape) != (self.num_envs, self.num_actions):
            raise DbhlError(f"actions have shape {tuple(actions.shape)}; allowed: "
                            f"({self.num_envs}, {self.num_actions})")
        terms = self.reward_vector.expand(self.num_envs, -1).clone()
        self.episode_length_buf += 1
        done = self.episode_length_buf >= self.max_episode_length
        time_outs = done & self.times_out
        self.episode_length_buf[done] = 0
        extras = {"time_outs": time_outs.to(torch.float32), "reward_terms": terms,
                  "reward_names": self.reward_names, "log": {}}
        return self.get_observations(), terms.sum(dim=1), done.to(torch.float32), extras

    def true_values(self, obs: torch.Tensor, gamma: float) -> torch.Tensor:
        """(B, K) closed-form values of (B, 2 L) one-hot observations."""
        L = self.max_episode_length
        index = obs.argmax(dim=-1)
        t, timed_out = index % L, index >= L
        horizon = 1.0 - gamma ** (L - t).to(torch.float32)  # terminating worlds
        horizon = torch.where(timed_out, torch.ones_like(horizon), horizon)
        return horizon[:, None] * self.reward_vector / (1.0 - gamma)

    def all_states(self) -> TensorDict:
        """Every state's observations, batch 2 L (terminating t = 0..L-1, then timed-out)."""
        s = torch.eye(2 * self.max_episode_length, device=self.device)
        return TensorDict({"policy": s, "critic": s.clone()}, batch_size=[len(s)],
                          device=self.device)
