"""Policies for `dbhl play`: a policy is any callable observations -> actions.

Observations are the env's TensorDict (group "policy" is the actor's (N, 279)); actions are
(N, num_actions) in the env's action units. The built-in ones need no training.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import torch
from tensordict import TensorDict

from dbhl.errors import check_choice

Policy = Callable[[TensorDict], torch.Tensor]

BUILTIN_POLICIES = ("zero", "random")
RANDOM_STD = 0.5


def _num_worlds(obs: TensorDict) -> int:
    return int(obs["policy"].shape[0])


def zero_policy(num_actions: int) -> Policy:
    """Zero actions: the PD targets stay at the default pose (the robot falls within ~1-2 s,
    the training PD gains cannot hold a stand)."""

    def act(obs: TensorDict) -> torch.Tensor:
        return torch.zeros(_num_worlds(obs), num_actions)

    return act


def random_policy(num_actions: int, *, std: float = RANDOM_STD, seed: int = 0) -> Policy:
    """Gaussian actions N(0, std^2), reproducible from `seed`."""
    gen = torch.Generator().manual_seed(seed)

    def act(obs: TensorDict) -> torch.Tensor:
        return std * torch.randn(_num_worlds(obs), num_actions, generator=gen)

    return act


def is_policy_path(name: str) -> bool:
    """An exported policy (a directory or policy.onnx / policy.json) rather than a built-in."""
    return name not in BUILTIN_POLICIES and (Path(name).exists() or name.endswith(
        (".onnx", ".json")) or "/" in name)


class OnnxActor:
    """An exported policy (policy.onnx + policy.json) on the task's `policy` observations; the
    evaluator's observation builder gives the same observations (tests/test_runtime_observer)."""

    def __init__(self, path: str) -> None:
        from dbhl.runtime.policy import OnnxPolicy

        self.policy = OnnxPolicy(path)
        self.task = self.policy.contract["task"]

    def __call__(self, obs: TensorDict) -> torch.Tensor:
        return torch.as_tensor(self.policy.act(obs["policy"].cpu().numpy()))


def check_policy(name: str) -> str:
    """`name` if `dbhl play` knows it, else a one-line DbhlError."""
    return check_choice("policy", name, BUILTIN_POLICIES)


def make_policy(name: str, num_actions: int, *, seed: int = 0) -> Policy:
    check_policy(name)
    if name == "zero":
        return zero_policy(num_actions)
    return random_policy(num_actions, seed=seed)
