"""The symmetry loss of paper Eq. 12 with the DBHL task's mirror G: zero for an exactly
equivariant policy and invariant critic, positive otherwise, and differentiable."""

from __future__ import annotations

import pytest
import torch
from rsl_rl.models import MLPModel
from rsl_rl.storage import RolloutStorage
from tensordict import TensorDict

from dbhl.errors import DbhlError
from dbhl.learner.symmetry import MirrorSymmetry, env_augmentation
from dbhl.task.env import DbhlEnv
from dbhl.task.registry import make_task_config
from dbhl.task.symmetry import SymmetryAugmentation

OBS_GROUPS = {"actor": ["policy"], "critic": ["critic"]}
B = 32


class Symmetrized(MLPModel):
    """An MLP made exactly G-equivariant (actor: ½(f(o) + G f(G o))) or G-invariant (critic:
    ½(f(s) + f(G s))); G is a signed permutation and an involution, so both are exact."""

    def __init__(self, *args, aug: SymmetryAugmentation, invariant: bool, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.aug, self.invariant = aug, invariant

    def forward(self, obs, masks=None, hidden_state=None, stochastic_output=False):
        f = super().forward
        mirrored = f(self.aug.mirror_obs(obs))
        if not self.invariant:
            mirrored = self.aug.mirror_actions(mirrored)
        return 0.5 * (f(obs) + mirrored)


@pytest.fixture(scope="module")
def env() -> DbhlEnv:
    return DbhlEnv(make_task_config("dbhl", num_envs=2, track="flat_0.35"))


def _batch(env: DbhlEnv, seed: int = 0) -> RolloutStorage.Batch:
    gen = torch.Generator().manual_seed(seed)
    dims = {k: v.shape[1] for k, v in env.get_observations().items()}
    obs = TensorDict({k: torch.randn(B, d, generator=gen) for k, d in dims.items()},
                     batch_size=[B])
    return RolloutStorage.Batch(observations=obs, actions=torch.randn(B, env.num_actions,
                                                                      generator=gen))


def _models(env: DbhlEnv, symmetric: bool) -> tuple[MLPModel, MLPModel]:
    torch.manual_seed(0)
    obs = env.get_observations()
    aug = env_augmentation(env)
    k = len(env.reward_names)
    if symmetric:
        actor = Symmetrized(obs, OBS_GROUPS, "actor", env.num_actions, hidden_dims=(64, 32),
                            aug=aug, invariant=False)
        critic = Symmetrized(obs, OBS_GROUPS, "critic", k, hidden_dims=(64, 32), aug=aug,
                             invariant=True)
    else:
        actor = MLPModel(obs, OBS_GROUPS, "actor", env.num_actions, hidden_dims=(64, 32))
        critic = MLPModel(obs, OBS_GROUPS, "critic", k, hidden_dims=(64, 32))
    return actor, critic


def _loss(env: DbhlEnv, symmetric: bool, augmentation: bool = False):
    actor, critic = _models(env, symmetric)
    sym = MirrorSymmetry(env, use_data_augmentation=augmentation, use_mirror_loss=True,
                         mirror_loss_coeff=1.0, critic=critic)
    batch = _batch(env)
    if augmentation:
        batch.old_actions_log_prob = torch.zeros(B, 1)
        batch.values = torch.zeros(B, len(env.reward_names))
        batch.advantages, batch.returns = torch.zeros(B, 1), torch.zeros(B, 21)
        sym.augment_batch(batch, B)
    loss = sym.compute_loss(actor, batch, B)
    return loss, sym.stats(), actor, critic


@pytest.mark.parametrize("augmentation", [False, True])
def test_symmetry_loss_is_zero_for_an_equivariant_policy_and_invariant_critic(env, augmentation):
    loss, stats, _, critic = _loss(env, symmetric=True, augmentation=augmentation)
    assert critic(_batch(env).observations).shape == (B, 21)  # a head per reward term
    assert float(loss.detach()) < 1e-10
    assert stats["symmetry_policy"] < 1e-10 and stats["symmetry_value"] < 1e-10


def test_symmetry_loss_is_positive_for_an_asymmetric_policy_and_critic(env):
    loss, stats, actor, critic = _loss(env, symmetric=False)
    assert stats["symmetry_policy"] > 1e-3 and stats["symmetry_value"] > 1e-4
    assert float(loss.detach()) == pytest.approx(stats["symmetry_policy"] + stats["symmetry_value"])
    loss.backward()  # both terms reach their networks
    assert all(p.grad is not None for p in actor.mlp.parameters())
    assert all(p.grad is not None for p in critic.mlp.parameters())


def test_policy_term_is_the_squared_norm_of_eq_12(env):
    actor, critic = _models(env, symmetric=False)
    sym = MirrorSymmetry(env, use_mirror_loss=True, mirror_loss_coeff=1.0, critic=critic)
    batch = _batch(env)
    obs = batch.observations
    aug = env_augmentation(env)
    with torch.no_grad():
        expected_policy = (actor(aug.mirror_obs(obs)) - aug.mirror_actions(actor(obs))).square()
        expected_value = (critic(aug.mirror_obs(obs)) - critic(obs)).square()
        loss = sym.compute_loss(actor, batch, B)
    expected = expected_policy.sum(-1).mean() + expected_value.sum(-1).mean()
    torch.testing.assert_close(loss, expected, rtol=1e-5, atol=1e-7)


def test_without_mirror_loss_the_terms_are_detached_and_an_env_without_mirror_is_an_error(env):
    _, critic = _models(env, symmetric=False)
    actor, _ = _models(env, symmetric=False)
    sym = MirrorSymmetry(env, critic=critic)  # logging only
    assert not sym.compute_loss(actor, _batch(env), B).requires_grad

    class NoMirror:
        pass

    with pytest.raises(DbhlError, match="mirror"):
        env_augmentation(NoMirror())
    with pytest.raises(DbhlError, match="critic"):
        MirrorSymmetry(env, critic=None, value_term=True)
