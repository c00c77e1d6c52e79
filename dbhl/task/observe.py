"""The DBHL observation terms, computed from the robot state, the terrain and the randomizer,
and handed to the generic ObservationManager (observations.py) for noise, scale and history."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

import torch
from tensordict import TensorDict

from dbhl.task import observations as obs
from dbhl.task import zmp as zmp_lib
from dbhl.task.state import RobotState

if TYPE_CHECKING:
    from dbhl.task.config import TaskConfig
    from dbhl.task.randomization import Randomizer

STATE_PRIVILEGED = ("base_lin_vel", "base_height", "foot_contact")
# privileged term name -> Randomizer attribute holding its per-world values
_RANDOMIZER_ATTR = {"kp_scale": "kp_scale", "kd_scale": "kd_scale",
                    "link_mass_ratio": "link_mass_ratio", "load_mass": "load_mass",
                    "com_offset": "com_offset", "friction": "friction", "delay": "delay_s",
                    "rfi_scale": "rfi_scale"}


class ObservedEnv(Protocol):
    """What an observation set reads of the env (a `dbhl.task.env.DbhlEnv`)."""

    cfg: TaskConfig
    training: bool
    num_envs: int
    device: torch.device
    dtype: torch.dtype
    randomizer: Randomizer
    obs_joints: tuple[str, ...]  # the joints observed, in observation order
    action_joints: tuple[str, ...]
    obs_ids: torch.Tensor  # the observed joints' motor indices
    default_q: torch.Tensor  # (num_motors,)
    actions: torch.Tensor  # (N, num_actions), the last action
    command: torch.Tensor  # (N, 3)

    def probe(self, s: RobotState) -> Any:
        """The terrain around `s`: `base_ground` (N,) under the pelvis, `scan` (N, P)."""
        ...


class TaskObservations:
    """Groups `policy` (the actor's 279) and `critic` (actor + privileged + height field)."""

    def __init__(self, env: ObservedEnv) -> None:
        self.env = env
        self.cfg = cfg = env.cfg.observations
        self.dr_terms = tuple(env.randomizer.cfg.privileged_terms)
        privileged = obs.default_privileged_terms((*STATE_PRIVILEGED, *self.dr_terms))
        self.groups = (obs.actor_group(cfg), obs.critic_group(privileged, cfg))
        self.manager = obs.ObservationManager(self.groups, env.num_envs, env.device, env.dtype,
                                              seed=env.cfg.seed + 1)
        self.manager.train(env.training)
        # where each action lands among the 21 controlled joints (the last-action term)
        self.action_slots = torch.tensor([env.obs_joints.index(j) for j in env.action_joints],
                                         device=env.device)

    def layouts(self) -> dict[str, list[dict]]:
        return self.manager.layouts()

    def raw_terms(self, s: RobotState) -> dict[str, torch.Tensor]:
        env = self.env
        ids = env.obs_ids
        last = torch.zeros(env.num_envs, len(env.obs_joints), device=env.device, dtype=env.dtype)
        last[:, self.action_slots] = env.actions
        probe = env.probe(s)
        raw = {
            obs.COMMAND: env.command,
            obs.JOINT_POS: s.q[:, ids] - env.default_q[ids],
            obs.JOINT_VEL: s.qd[:, ids],
            obs.BASE_ANG_VEL: s.base_ang_vel,
            obs.PROJECTED_GRAVITY: s.projected_gravity,
            obs.LAST_ACTION: last,
            "base_lin_vel": s.base_lin_vel,
            "base_height": (s.base_pos[:, 2] - probe.base_ground)[:, None],
            "foot_contact": zmp_lib.foot_contact(s.foot_contacts).to(env.dtype),
            obs.HEIGHT_SCAN: obs.height_scan_values(s.base_pos[:, 2], probe.scan,
                                                    self.cfg.height_scan.offset),
        }
        rand = env.randomizer
        for name in self.dr_terms:
            raw[name] = getattr(rand, _RANDOMIZER_ATTR[name]).to(env.device, env.dtype)
        return raw

    def compute(self, s: RobotState, reset_ids: torch.Tensor | None = None) -> TensorDict:
        if reset_ids is not None and len(reset_ids):
            self.manager.reset(reset_ids)
        return obs.make_tensordict(self.manager.compute(self.raw_terms(s)))


class ObservationSet(Protocol):
    """What the env needs of an observation builder."""

    groups: tuple[obs.ObsGroup, ...]

    def compute(self, s: RobotState, reset_ids: torch.Tensor | None = None) -> TensorDict: ...

    def layouts(self) -> dict[str, list[dict]]: ...


# observation set name -> builder; baselines register theirs here (see dbhl.task.urg)
OBSERVATION_SETS: dict[str, Callable[[ObservedEnv], ObservationSet]] = {
    "dbhl": TaskObservations}


def make_observations(name: str, env: ObservedEnv) -> ObservationSet:
    from dbhl.errors import check_choice

    check_choice("observation set", name, tuple(OBSERVATION_SETS))
    return OBSERVATION_SETS[name](env)
