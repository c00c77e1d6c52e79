"""The simulator interface the task programs against: many worlds of one model, as tensors.

Everything is batched over worlds and device-agnostic: a CPU implementation on `mujoco.batch`
and a GPU one on MuJoCo Warp expose the same tensors and calls. Arrays are (num_worlds, ...).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import mujoco
import numpy as np
import torch

from dbhl.errors import DbhlError

# Model fields a backend randomizes per world (domain randomization); others stay shared.
RANDOMIZABLE_FIELDS = (
    "body_mass",  # (nbody,)
    "body_ipos",  # (nbody, 3) centre-of-mass offsets
    "body_inertia",  # (nbody, 3)
    "geom_friction",  # (ngeom, 3)
    "actuator_gainprm",  # (nu, 10): kp in [:, 0]
    "actuator_biasprm",  # (nu, 10): -kp in [:, 1], -kv in [:, 2]
    "dof_armature",  # (nv,)
    "dof_damping",  # (nv,)
    "actuator_delay",  # (nu,) s: MuJoCo's native ctrl delay (needs actuator history samples)
)
# Fields whose derived constants (subtree masses, inverse weights) must be recomputed.
_SETCONST_FIELDS = frozenset({"body_mass", "body_ipos", "body_inertia", "dof_armature"})


@dataclass
class StepReport:
    """Per-world health after a step: worlds to reset, never an exception."""

    unstable: torch.Tensor  # (num_worlds,) bool: NaN/Inf, MuJoCo's bad-qpos/qvel/qacc, an error
    num_unstable: int


class SimBackend(abc.ABC):
    """num_worlds copies of one MjModel stepped together.

    A backend binds its live state tensors once, at construction, to `_qpos`, `_qvel`,
    `_ctrl`, `_xfrc`, `_qfrc` and `_sensordata` (views of the engine's own arrays), keeps the
    per-world model fields it has made in `_model_fields` and counts unstable worlds in
    `_total_unstable`; the properties below read them.
    """

    model: mujoco.MjModel
    num_worlds: int
    device: torch.device
    dtype: torch.dtype
    _qpos: torch.Tensor
    _qvel: torch.Tensor
    _ctrl: torch.Tensor
    _xfrc: torch.Tensor
    _qfrc: torch.Tensor
    _sensordata: torch.Tensor
    _model_fields: dict[str, torch.Tensor]
    _total_unstable: int
    _total_overflow: int = 0  # only MuJoCo Warp preallocates (and can run out)

    # ---- batched state: live tensors, writes take effect at the next step ----
    @property
    def qpos(self) -> torch.Tensor:
        return self._qpos

    @property
    def qvel(self) -> torch.Tensor:
        return self._qvel

    @property
    def ctrl(self) -> torch.Tensor:
        return self._ctrl

    @property
    def xfrc_applied(self) -> torch.Tensor:
        """(N, nbody, 6) external wrench on each body's COM, world frame (pushes)."""
        return self._xfrc

    @property
    def qfrc_applied(self) -> torch.Tensor:
        """(N, nv) generalized forces added to every dof (torque disturbances)."""
        return self._qfrc

    # ---- derived quantities, current after step()/forward() ----
    @property
    def sensordata(self) -> torch.Tensor:
        return self._sensordata

    @abc.abstractmethod
    def data_field(self, name: str) -> torch.Tensor:
        """(N, ...) tensor of a derived MjData field (xpos, xquat, site_xpos, cvel, ...)."""

    def sensor(self, name: str) -> torch.Tensor:
        """(N, dim) slice of sensordata for the named sensor."""
        try:
            s = self.model.sensor(name)
        except KeyError:
            names = [self.model.sensor(i).name for i in range(self.model.nsensor)]
            raise DbhlError(f"unknown sensor {name!r}; allowed: {', '.join(names)}") from None
        adr, dim = int(s.adr[0]), int(s.dim[0])
        return self.sensordata[:, adr : adr + dim]

    def body_pos(self, names: list[str]) -> torch.Tensor:
        """(N, len(names), 3) world positions of the named bodies' frames."""
        return self.data_field("xpos")[:, self._ids(mujoco.mjtObj.mjOBJ_BODY, names)]

    def body_quat(self, names: list[str]) -> torch.Tensor:
        return self.data_field("xquat")[:, self._ids(mujoco.mjtObj.mjOBJ_BODY, names)]

    def site_pos(self, names: list[str]) -> torch.Tensor:
        return self.data_field("site_xpos")[:, self._ids(mujoco.mjtObj.mjOBJ_SITE, names)]

    def _ids(self, objtype: mujoco.mjtObj, names: list[str]) -> list[int]:
        ids = [mujoco.mj_name2id(self.model, objtype, n) for n in names]
        missing = [n for n, i in zip(names, ids, strict=True) if i < 0]
        if missing:
            raise DbhlError(f"unknown {objtype.name.removeprefix('mjOBJ_').lower()} {missing}")
        return ids

    # ---- stepping and resets ----
    @abc.abstractmethod
    def step(self, substeps: int = 1) -> StepReport:
        """Advance every world by `substeps` physics steps; report unstable worlds."""

    @abc.abstractmethod
    def forward(self, ids: torch.Tensor | None = None) -> None:
        """Recompute derived quantities from the current state (after writing it)."""

    @abc.abstractmethod
    def reset(self, ids: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor,
              ctrl: torch.Tensor | None = None) -> None:
        """Set worlds `ids` to the given state (warm-start and applied forces cleared; a delayed
        actuator's ctrl history filled with the new ctrl, as if it had been held)."""

    # ---- per-world model fields (domain randomization) ----
    @abc.abstractmethod
    def model_field(self, name: str) -> torch.Tensor:
        """Live (N, ...) per-world values of a model field in RANDOMIZABLE_FIELDS."""

    @property
    def per_world_fields(self) -> dict[str, torch.Tensor]:
        """The model fields made per-world so far (name -> live (N, ...) tensor)."""
        return dict(self._model_fields)

    @abc.abstractmethod
    def commit_model_fields(self, ids: torch.Tensor | None = None) -> None:
        """Make written model fields take effect (recompute derived constants)."""

    @property
    def total_unstable(self) -> int:
        """Unstable worlds reported since the backend was made."""
        return self._total_unstable

    @property
    def total_overflow(self) -> int:
        """Worlds that ran out of preallocated constraint rows or contacts (MuJoCo Warp; never
        on mujoco.batch, which grows them), counted among the unstable ones."""
        return self._total_overflow


def check_num_worlds(num_worlds: int) -> int:
    if int(num_worlds) < 1:
        raise DbhlError(f"num_worlds={num_worlds} is out of range; allowed: an integer >= 1")
    return int(num_worlds)


def check_randomizable(name: str) -> str:
    if name not in RANDOMIZABLE_FIELDS:
        raise DbhlError(f"model field {name!r} is not per-world; allowed: "
                        f"{', '.join(RANDOMIZABLE_FIELDS)}")
    return name


def needs_setconst(names: set[str]) -> bool:
    return bool(names & _SETCONST_FIELDS)


def actuator_delay_value(substeps: torch.Tensor, dt: float) -> torch.Tensor:
    """The `actuator_delay` (s) that makes every backend apply the ctrl of exactly `substeps`
    physics steps ago (0 = none).

    MuJoCo reads a delayed ctrl at time t - delay with a zero-order hold over samples taken at
    the steps' times. At a whole number of steps the read lands on a sample, and which side of
    it depends on rounding: MuJoCo Warp keeps time in float32 and, from t ~ 16 s on (at dt
    0.005), reads one sample further back — a 10 ms delay became 15 ms. Half a step less lands
    between two samples, 2.5 ms from either, so both engines read the same one at any time.
    """
    delay = (substeps.to(torch.float64) - 0.5) * dt
    return torch.where(substeps > 0, delay, torch.zeros_like(delay))


def ctrl_history_columns(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """For every actuator with delay samples: the columns of its sample values in the history
    buffer and its actuator index. An actuator's block is [user, head, nsample times, nsample
    values] (MuJoCo's layout)."""
    cols, acts = [], []
    for i in range(model.nu):
        nsample = int(model.actuator_history[i, 0])
        if nsample > 0:
            start = int(model.actuator_historyadr[i]) + 2 + nsample
            cols += range(start, start + nsample)
            acts += [i] * nsample
    return np.array(cols, dtype=np.int64), np.array(acts, dtype=np.int64)
