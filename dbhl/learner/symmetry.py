"""The symmetry loss of paper Eq. 12 on top of rsl-rl-lib's `Symmetry` extension.

    L_symm = E ||V(G(s)) − V(s)||² + E ||π(G(o)) − G(π(o))||²

rsl-rl's extension gives the optional mirrored-sample augmentation and a policy term (a
per-component MSE). `MirrorSymmetry` computes Eq. 12 itself: the policy term as a squared norm,
the actor's mean on G(o) pulled toward G of its (detached) mean on o, and the value term the same
way round: V(G(s)) pulled toward the detached V(s) (what the TD targets train). The detached
halves are evaluated under no_grad, so only the mirrored pass builds a graph: rsl-rl's version
backpropagates through a [o; G(o)] batch and cost this project's CPU update 2.8x without
symmetry; this one ~1.5x. With a reward-vector critic the value term sums over every head: each
reward term is invariant under G, so each V^i is.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from rsl_rl.extensions import Symmetry
from rsl_rl.models import MLPModel
from rsl_rl.storage import RolloutStorage

from dbhl.errors import DbhlError
from dbhl.robot.mirror import mirror_map
from dbhl.task.symmetry import SymmetryAugmentation


def env_augmentation(env: Any) -> Callable:
    """The mirror G of an env's observation groups and actions, as rsl-rl's
    `data_augmentation_func(env=, obs=, actions=)`: `env.symmetry_augmentation` if it has one,
    else its observation builder's `symmetry()`, else a `SymmetryAugmentation` of its observation
    groups with the mirror map of its action joints."""
    for holder in (env, getattr(env, "unwrapped", None)):
        aug = getattr(holder, "symmetry_augmentation", None)
        if aug is not None:
            return aug
    observations = getattr(env, "observations", None)
    if callable(getattr(observations, "symmetry", None)):
        return observations.symmetry()
    groups = getattr(observations, "groups", None)
    joints = getattr(env, "action_joints", None)
    if groups and joints:
        return SymmetryAugmentation({g.name: g for g in groups}, mirror_map(joints))
    raise DbhlError("the environment has no mirror for the symmetry loss: give it a "
                    "`symmetry_augmentation` (dbhl.task.symmetry.SymmetryAugmentation), or "
                    "disable symmetry (symmetry.enabled=false)")


class MirrorSymmetry(Symmetry):
    """rsl-rl's `Symmetry` with Eq. 12's value term and squared-norm scaling.

    `compute_loss` returns the whole L_symm (PPO adds `mirror_loss_coeff` times it when
    `use_mirror_loss`); the two terms are kept for logging (`stats()`).
    """

    def __init__(self, env: Any, data_augmentation_func: str | Callable | None = None,
                 use_data_augmentation: bool = False, use_mirror_loss: bool = False,
                 mirror_loss_coeff: float = 0.0, critic: MLPModel | None = None,
                 value_term: bool = True) -> None:
        func = env_augmentation(env) if data_augmentation_func is None else data_augmentation_func
        super().__init__(env=env, data_augmentation_func=func,
                         use_data_augmentation=use_data_augmentation,
                         use_mirror_loss=use_mirror_loss, mirror_loss_coeff=mirror_loss_coeff)
        if value_term and critic is None:
            raise DbhlError("the symmetry value term needs the critic")
        self.critic = critic
        self.value_term = value_term
        self.reset_stats()

    def reset_stats(self) -> None:
        self._sums: dict[str, torch.Tensor | float] = {"policy": 0.0, "value": 0.0}
        self._count = 0

    def stats(self) -> dict[str, float]:
        """Mean policy and value terms since `reset_stats()`."""
        n = max(self._count, 1)
        return {f"symmetry_{k}": float(v) / n for k, v in self._sums.items()}

    def mirrored_observations(self, batch: RolloutStorage.Batch, n: int) -> Any:
        """G(o) of the batch's first n (original) samples: the augmented half when the batch
        was augmented, else mirrored here."""
        obs = batch.observations
        if obs.batch_size[0] > n:  # augment_batch appended [G(o)] already
            return obs[n:2 * n]
        return self.data_augmentation_func(env=self.env, obs=obs[:n], actions=None)[0][n:]

    def policy_loss(self, actor: MLPModel, obs: Any, mirrored: Any) -> torch.Tensor:
        """E ||π(G(o)) − G(π(o))||² with π(o) detached: only the mirrored pass builds a graph."""
        with torch.no_grad():
            target = self.data_augmentation_func(env=self.env, obs=None, actions=actor(obs))[1]
            target = target[target.shape[0] // 2:]
        return (actor(mirrored) - target).square().sum(-1).mean()

    def value_loss(self, obs: Any, mirrored: Any) -> torch.Tensor:
        """E Σ_i (V^i(G(s)) − V^i(s))², V(s) detached (the TD targets train it)."""
        with torch.no_grad():
            original = self.critic(obs)
        return (self.critic(mirrored) - original).square().sum(-1).mean()

    def compute_loss(self, actor: MLPModel, batch: RolloutStorage.Batch,
                     original_batch_size: int) -> torch.Tensor:
        n = original_batch_size
        obs = batch.observations[:n]
        mirrored = self.mirrored_observations(batch, n)
        policy = self.policy_loss(actor, obs, mirrored)
        loss = policy
        if self.value_term:
            value = self.value_loss(obs, mirrored)
            loss = loss + value
            self._sums["value"] += value.detach()
        self._sums["policy"] += policy.detach()
        self._count += 1
        return loss if self.use_mirror_loss else loss.detach()
