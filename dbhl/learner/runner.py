"""rsl-rl-lib's OnPolicyRunner with the reward-vector critic's values logged beside the returns.

`OnPolicyRunner` builds the algorithm through `cfg["algorithm"]["class_name"]` (VectorPPO) and its
`construct_algorithm`, so the stock runner already trains with the vector critic; this subclass
only adds `Value/total`, `Return/total` and, per head, `Value/<term>` and `Return/<term>` to the
log writer each iteration (the stock logger only knows scalar losses and episode extras).
"""

from __future__ import annotations

from typing import Any

from rsl_rl.env import VecEnv
from rsl_rl.runners import OnPolicyRunner
from rsl_rl.utils.logger import Logger

from dbhl.learner.ppo import VectorPPO


class VectorLogger(Logger):
    """rsl-rl's Logger that also writes `alg.rollout_stats` at every `log()`."""

    def __init__(self, *args: Any, alg: VectorPPO, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.alg = alg

    def log(self, it: int, *args: Any, **kwargs: Any) -> None:
        super().log(it, *args, **kwargs)
        stats = getattr(self.alg, "rollout_stats", None)
        if self.writer is not None and stats:
            for key, value in stats.items():
                self.writer.add_scalar(key, value, it)


class VectorOnPolicyRunner(OnPolicyRunner):
    """OnPolicyRunner + `VectorLogger`; `train_cfg` is `LearnerConfig.to_rsl_rl()`."""

    alg: VectorPPO

    def __init__(self, env: VecEnv, train_cfg: dict, log_dir: str | None = None,
                 device: str = "cpu") -> None:
        super().__init__(env, train_cfg, log_dir=log_dir, device=device)
        self.logger = VectorLogger(
            log_dir=log_dir, cfg=self.cfg, env_cfg=self.env.cfg, num_envs=self.env.num_envs,
            is_distributed=self.is_distributed, gpu_world_size=self.gpu_world_size,
            gpu_global_rank=self.gpu_global_rank, device=self.device, alg=self.alg)
