"""Typed learner configs: PPO with a reward-vector critic and the symmetry loss (paper Eq. 12).

The defaults are legged_gym's / rsl_rl's PPO (legged_gym's `LeggedRobotCfgPPO`): 24 steps
per env, 5 epochs, 4 minibatches, lr 1e-3 adaptive on KL 0.01, entropy 0.01, gamma 0.99,
lambda 0.95, clip 0.2, max grad norm 1, MLP 512-256-128 ELU, observation normalization,
Gaussian policy. `LearnerConfig.to_rsl_rl()` gives the dict rsl-rl-lib 5.5.1's
`OnPolicyRunner` reads (`train_cfg`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from dbhl.errors import DbhlError, check_choice, check_range

VALUE_HEADS: tuple[str, ...] = ("vector", "single")
SCHEDULES: tuple[str, ...] = ("adaptive", "fixed")
OPTIMIZERS: tuple[str, ...] = ("adam", "adamw", "sgd", "rmsprop")
ACTIVATIONS: tuple[str, ...] = ("elu", "selu", "relu", "crelu", "lrelu", "tanh", "sigmoid",
                                "softplus", "gelu", "swish", "mish", "identity")
STD_TYPES: tuple[str, ...] = ("scalar", "log")

ALGORITHM_CLASS = "dbhl.learner.ppo:VectorPPO"
MODEL_CLASS = "rsl_rl.models:MLPModel"
DISTRIBUTION_CLASS = "rsl_rl.modules:GaussianDistribution"


def _check_dims(what: str, dims: tuple[int, ...]) -> None:
    if not dims or any(int(d) < 1 for d in dims):
        raise DbhlError(f"{what}={dims}; allowed: a non-empty tuple of positive layer widths")


@dataclass(frozen=True)
class ActorConfig:
    """The Gaussian policy on the `actor` observation set (rsl-rl's MLPModel)."""

    hidden_dims: tuple[int, ...] = (512, 256, 128)
    activation: str = "elu"
    obs_normalization: bool = True
    # initial action noise std: Unitree RL Gym's 0.8 for the H1-2 at action scale 0.25
    # (legged_gym's 1.0 makes the action-rate penalties of the first iterations 1.6x larger)
    init_std: float = 0.8
    std_type: str = "scalar"  # "scalar": std is the parameter; "log": log-std is

    def __post_init__(self) -> None:
        _check_dims("actor.hidden_dims", self.hidden_dims)
        check_choice("actor.activation", self.activation, ACTIVATIONS)
        check_choice("actor.std_type", self.std_type, STD_TYPES)
        check_range("actor.init_std", self.init_std, 0.0, 1e3, low_open=True)

    def to_rsl_rl(self) -> dict[str, Any]:
        return {"class_name": MODEL_CLASS, "hidden_dims": list(self.hidden_dims),
                "activation": self.activation, "obs_normalization": self.obs_normalization,
                "distribution_cfg": {"class_name": DISTRIBUTION_CLASS, "init_std": self.init_std,
                                     "std_type": self.std_type}}


@dataclass(frozen=True)
class CriticConfig:
    """The critic on the `critic` observation set: one shared MLP trunk whose last layer has one
    output per value head (K reward terms, or 1 for `value_heads="single"`)."""

    hidden_dims: tuple[int, ...] = (512, 256, 128)
    activation: str = "elu"
    obs_normalization: bool = True

    def __post_init__(self) -> None:
        _check_dims("critic.hidden_dims", self.hidden_dims)
        check_choice("critic.activation", self.activation, ACTIVATIONS)

    def to_rsl_rl(self) -> dict[str, Any]:
        return {"class_name": MODEL_CLASS, "hidden_dims": list(self.hidden_dims),
                "activation": self.activation, "obs_normalization": self.obs_normalization}


@dataclass(frozen=True)
class SymmetryConfig:
    """L_symm (paper Eq. 12) = E ||V(G(s)) − V(s)||² + E ||π(G(o)) − G(π(o))||², added to the PPO
    loss times `coef`. Both norms are squared L2 over components (actions; value heads), averaged
    over the batch. The value term is taken on every head (each reward term is mirror-invariant,
    so each V_i is). `data_augmentation` also appends the mirrored samples to every minibatch
    (rsl-rl's augmentation) — off by default: it doubles the update cost."""

    enabled: bool = True
    coef: float = 0.1  # weight of L_symm in the total loss (untuned; the paper gives none)
    value_term: bool = True  # include ||V(G(s)) − V(s)||²
    data_augmentation: bool = False
    # None: the env's own mirror (`dbhl.learner.symmetry.env_augmentation`); or "module:function"
    augmentation_func: str | None = None

    def __post_init__(self) -> None:
        check_range("symmetry.coef", self.coef, 0.0, 1e6)

    def to_rsl_rl(self) -> dict[str, Any] | None:
        if not self.enabled:
            return None
        return {"use_data_augmentation": self.data_augmentation,
                "use_mirror_loss": self.coef > 0.0, "mirror_loss_coeff": self.coef,
                "value_term": self.value_term,
                "data_augmentation_func": self.augmentation_func}


@dataclass(frozen=True)
class PpoConfig:
    """PPO hyper-parameters (rsl-rl's `PPO` arguments) and the value-head switch."""

    value_heads: str = "vector"  # "vector": one head per reward term; "single": the ablation
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    clip_param: float = 0.2
    gamma: float = 0.99
    lam: float = 0.95
    value_loss_coef: float = 1.0  # on the SUM of the per-head value losses
    entropy_coef: float = 0.01
    learning_rate: float = 1e-3
    max_grad_norm: float = 1.0
    optimizer: str = "adam"
    use_clipped_value_loss: bool = True
    schedule: str = "adaptive"
    desired_kl: float = 0.01
    normalize_advantage_per_mini_batch: bool = False

    def __post_init__(self) -> None:
        check_choice("algorithm.value_heads", self.value_heads, VALUE_HEADS)
        check_choice("algorithm.schedule", self.schedule, SCHEDULES)
        check_choice("algorithm.optimizer", self.optimizer, OPTIMIZERS)
        for name in ("num_learning_epochs", "num_mini_batches"):
            check_range(f"algorithm.{name}", getattr(self, name), 1, 10_000)
        for name in ("gamma", "lam"):
            check_range(f"algorithm.{name}", getattr(self, name), 0.0, 1.0)
        for name in ("clip_param", "learning_rate", "max_grad_norm", "desired_kl"):
            check_range(f"algorithm.{name}", getattr(self, name), 0.0, 1e6, low_open=True)
        for name in ("value_loss_coef", "entropy_coef"):
            check_range(f"algorithm.{name}", getattr(self, name), 0.0, 1e6)

    def to_rsl_rl(self) -> dict[str, Any]:
        return {"class_name": ALGORITHM_CLASS, **{k: getattr(self, k) for k in (
            "value_heads", "num_learning_epochs", "num_mini_batches", "clip_param", "gamma", "lam",
            "value_loss_coef", "entropy_coef", "learning_rate", "max_grad_norm", "optimizer",
            "use_clipped_value_loss", "schedule", "desired_kl",
            "normalize_advantage_per_mini_batch")}}


@dataclass(frozen=True)
class LearnerConfig:
    """Everything the learner needs; `to_rsl_rl()` is OnPolicyRunner's `train_cfg`."""

    num_steps_per_env: int = 24
    algorithm: PpoConfig = field(default_factory=PpoConfig)
    actor: ActorConfig = field(default_factory=ActorConfig)
    critic: CriticConfig = field(default_factory=CriticConfig)
    symmetry: SymmetryConfig = field(default_factory=SymmetryConfig)
    actor_obs: tuple[str, ...] = ("policy",)  # observation groups the actor reads
    critic_obs: tuple[str, ...] = ("critic",)  # ... and the critic
    save_interval: int = 50
    check_for_nan: bool = True

    def __post_init__(self) -> None:
        check_range("num_steps_per_env", self.num_steps_per_env, 1, 100_000)
        check_range("save_interval", self.save_interval, 1, 10**9)
        if not self.actor_obs or not self.critic_obs:
            raise DbhlError("actor_obs and critic_obs need at least one observation group")

    def to_rsl_rl(self) -> dict[str, Any]:
        alg = self.algorithm.to_rsl_rl()
        alg["symmetry_cfg"] = self.symmetry.to_rsl_rl()
        return {
            "num_steps_per_env": self.num_steps_per_env,
            "save_interval": self.save_interval,
            "check_for_nan": self.check_for_nan,
            "obs_groups": {"actor": list(self.actor_obs), "critic": list(self.critic_obs)},
            "algorithm": alg,
            "actor": self.actor.to_rsl_rl(),
            "critic": self.critic.to_rsl_rl(),
            "logger": "tensorboard",
        }


def gpu_learner_config() -> LearnerConfig:
    """legged_gym's / rsl_rl's PPO defaults (`LeggedRobotCfgPPO`), for thousands of worlds on a
    GPU."""
    return LearnerConfig()


def cpu_learner_config() -> LearnerConfig:
    """For a few hundred worlds on a 2-core CPU: 256-128-64 networks, 2 epochs of 2
    mini-batches, 12 steps per env per iteration, entropy coefficient 0.005.

    - The GPU defaults' update (512-256-128, 5 x 4) costs ~4.7x more per iteration than this one
      and ~1.4x the physics; side by side on the dbhl task (512 worlds) this one learned at least
      as much per env step over the first 135k steps.
    - With the adaptive learning rate, how far the policy moves per iteration is set by the KL
      target (0.01), not by the number of gradient steps: 5 epochs ran at KL 0.025-0.03 with the
      rate cut to 3e-4, 2 epochs at KL 0.02 with 2e-3 (docs/results.md). So an iteration of
      6k samples (512 worlds x 12 steps) gets the same policy change as one of 12k: twice the
      updates per env step at the same cost per sample.
    - Entropy 0.01 (legged_gym's) drove the policy's std up from 0.80 to 0.98 in 1.5M env steps
      of the dbhl task; at 0.005 it holds ~0.80.
    Every field stays overridable."""
    small = (256, 128, 64)
    cfg = LearnerConfig()
    return replace(cfg, num_steps_per_env=12, actor=replace(cfg.actor, hidden_dims=small),
                   critic=replace(cfg.critic, hidden_dims=small),
                   algorithm=replace(cfg.algorithm, num_learning_epochs=2, num_mini_batches=2,
                                     entropy_coef=0.005))


LEARNER_PRESETS = {"gpu": gpu_learner_config, "cpu": cpu_learner_config}


def default_learner_config(device: str = "cpu") -> LearnerConfig:
    """The preset for a torch device string: "cpu" -> `cpu_learner_config`, else the GPU one."""
    return cpu_learner_config() if str(device).startswith("cpu") else gpu_learner_config()
