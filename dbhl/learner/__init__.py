"""The learner: rsl-rl-lib's PPO with a reward-vector critic and the Eq. 12 symmetry loss."""

from dbhl.learner.config import (
    ActorConfig,
    CriticConfig,
    LearnerConfig,
    PpoConfig,
    SymmetryConfig,
    cpu_learner_config,
    default_learner_config,
    gpu_learner_config,
)
from dbhl.learner.ppo import VectorPPO
from dbhl.learner.runner import VectorOnPolicyRunner
from dbhl.learner.storage import VectorRolloutStorage
from dbhl.learner.symmetry import MirrorSymmetry, env_augmentation

__all__ = [
    "ActorConfig",
    "CriticConfig",
    "LearnerConfig",
    "MirrorSymmetry",
    "PpoConfig",
    "SymmetryConfig",
    "VectorOnPolicyRunner",
    "VectorPPO",
    "VectorRolloutStorage",
    "cpu_learner_config",
    "default_learner_config",
    "env_augmentation",
    "gpu_learner_config",
]
