"""The training curriculum: one difficulty s in [0, 1] that follows the episode length.

A policy that has not learned to stand yet cannot learn to walk against the full Table II
randomization, the full command range and the full regularization penalties at once: with all of
them on from the first step PPO settles on standing still (docs/task.md). So, as holosoma does for
its penalties, one scalar s starts low and moves with the mean length of the episodes that ended
since the last update: up by `step` when they last longer than `raise_above` of the episode,
down when shorter than `lower_below`. s scales

- the regularization penalties (`penalty_terms`): weight x (penalty_floor + (1 - floor) s);
- the hard randomization rows (pushes, CoM offset, friction, torque RFI, payload): each range
  shrinks toward its nominal value, linearly in s (s = 1 is Table II exactly);
- the command ranges: from `command_vx_start` / `command_vy_start` to the task's ranges.

At s = 1 the task is the paper's; an evaluation env (training=False) always runs at s = 1.
"""

from __future__ import annotations

from dataclasses import dataclass

from dbhl.errors import DbhlError, check_range

# penalties that shape the motion's quality rather than whether it walks (Table III's
# regularization group, plus slippage); the posture terms (orientation, base height, feet
# height and separation, edge distance) stay at full weight from the start
REGULARIZATION_PENALTIES: tuple[str, ...] = (
    "base_acceleration", "action_smoothness", "action_closeness", "torque", "joint_velocity",
    "joint_position_limit", "collision", "feet_slippage")


@dataclass(frozen=True)
class TrainingCurriculumConfig:
    enabled: bool = True
    start: float = 0.0  # s of a new run
    step: float = 0.01  # change of s per update
    update_every: int = 24  # control steps between updates (one rollout of 24 steps)
    raise_above: float = 0.6  # fraction of the episode length
    lower_below: float = 0.4
    penalty_floor: float = 0.1  # regularization penalties' weight factor at s = 0
    penalty_terms: tuple[str, ...] = REGULARIZATION_PENALTIES
    randomization: bool = True  # scale the hard randomization rows with s
    command_vx_start: tuple[float, float] = (0.0, 1.0)  # forward only at s = 0
    command_vy_start: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        check_range("training_curriculum.start", self.start, 0.0, 1.0)
        check_range("training_curriculum.step", self.step, 0.0, 1.0)
        check_range("training_curriculum.update_every", self.update_every, 1, 10**9)
        check_range("training_curriculum.penalty_floor", self.penalty_floor, 0.0, 1.0)
        check_range("training_curriculum.raise_above", self.raise_above, 0.0, 1.0)
        check_range("training_curriculum.lower_below", self.lower_below, 0.0, self.raise_above)
        for name in ("command_vx_start", "command_vy_start"):
            pair = getattr(self, name)
            if len(pair) != 2 or pair[0] > pair[1]:
                raise DbhlError(f"training_curriculum.{name}={pair}; allowed: a pair (low, high) "
                                "with low <= high")


def lerp_pair(start: tuple[float, float], end: tuple[float, float], s: float
              ) -> tuple[float, float]:
    return (start[0] + s * (end[0] - start[0]), start[1] + s * (end[1] - start[1]))


class TrainingCurriculum:
    """The scalar s and its update rule; the env applies it (DbhlEnv._apply_curriculum)."""

    def __init__(self, cfg: TrainingCurriculumConfig, max_episode_length: int) -> None:
        self.cfg = cfg
        self.max_episode_length = max_episode_length
        self.level = cfg.start if cfg.enabled else 1.0
        self._steps = 0
        self._ended = 0
        self._ended_length = 0
        self._hold = 0

    def hold(self) -> None:
        """Keep s for one episode length. Every world starts an episode at once when an env is
        built; the first to end are the short ones, so their mean would pull a resumed run's s
        down before it climbs back (measured in docs/task.md)."""
        self._hold = self.max_episode_length
        self._steps = self._ended = self._ended_length = 0

    def episodes_ended(self, lengths_sum: int, count: int) -> None:
        self._ended_length += lengths_sum
        self._ended += count

    def step(self) -> bool:
        """Count one control step; at an update, move s. True when s changed."""
        if not self.cfg.enabled:
            return False
        if self._hold > 0:
            self._hold -= 1
            self._ended = self._ended_length = 0
            return False
        self._steps += 1
        if self._steps < self.cfg.update_every or self._ended == 0:
            return False
        mean = self._ended_length / self._ended / self.max_episode_length
        self._steps = self._ended = self._ended_length = 0
        old = self.level
        if mean > self.cfg.raise_above:
            self.level = min(1.0, self.level + self.cfg.step)
        elif mean < self.cfg.lower_below:
            self.level = max(0.0, self.level - self.cfg.step)
        return self.level != old

    def penalty_factor(self) -> float:
        floor = self.cfg.penalty_floor
        return floor + (1.0 - floor) * self.level
