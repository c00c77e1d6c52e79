"""CPU backend: native MuJoCo through `mujoco.batch.Batch`, on all cores.

State tensors are zero-copy torch views of the batch's state rows (float64); derived fields are
views of the arrays the batch refreshes after every call. A world that goes unstable (NaN/Inf,
MuJoCo's bad qpos/qvel/qacc warnings, a MuJoCo error) is reported in the step's StepReport for
the task to reset; stepping never raises for it.
"""

from __future__ import annotations

import warnings

import mujoco
import numpy as np
import torch
from mujoco.batch import Batch, SimulationError

from dbhl.sim.backend import (
    SimBackend,
    StepReport,
    check_num_worlds,
    check_randomizable,
    ctrl_history_columns,
    needs_setconst,
)

_BAD_STATE_WARNINGS = [int(w) for w in (mujoco.mjtWarning.mjWARN_BADQPOS,
                                        mujoco.mjtWarning.mjWARN_BADQVEL,
                                        mujoco.mjtWarning.mjWARN_BADQACC)]
_STAGES = {"none": mujoco.mjtStage.mjSTAGE_NONE, "vel": mujoco.mjtStage.mjSTAGE_VEL}


def _view(array: np.ndarray) -> torch.Tensor:
    # Derived fields are read-only numpy arrays the batch refreshes in place; torch warns
    # about sharing non-writable memory, which is exactly what we want here.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return torch.from_numpy(array)


class CpuBackend(SimBackend):
    """num_worlds worlds of `model` on `mujoco.batch` (nthread 0 = all cores).

    stage="vel" (default) makes position- and velocity-dependent sensors current at the new
    state after each step (acceleration/force sensors describe the last substep, as on a
    robot); with persistent=True this costs nothing extra. max_qvel flags blow-ups that are
    still finite.
    """

    def __init__(self, model: mujoco.MjModel, num_worlds: int, *, nthread: int = 0,
                 persistent: bool = True, stage: str = "vel", max_qvel: float = 1e3) -> None:
        self.model = model
        self.num_worlds = check_num_worlds(num_worlds)
        self.device = torch.device("cpu")
        self.dtype = torch.float64
        self.batch = Batch(model, self.num_worlds, nthread=nthread, persistent=persistent)
        self._stage = int(_STAGES[stage])
        self._max_qvel = max_qvel
        b = self.batch
        self._np_qvel = b.bind("qvel")
        self._qpos, self._qvel = torch.from_numpy(b.bind("qpos")), torch.from_numpy(self._np_qvel)
        self._ctrl = torch.from_numpy(b.bind("ctrl"))
        self._xfrc = torch.from_numpy(b.bind("xfrc_applied"))
        self._np_warmstart = b.bind("qacc_warmstart")
        self._qfrc = torch.from_numpy(b.bind("qfrc_applied"))
        self._sensordata = _view(b.bind("sensordata"))
        self._history, self._history_cols, self._history_act = _ctrl_history(model, b)
        self._fields: dict[str, torch.Tensor] = {}
        self._model_fields: dict[str, torch.Tensor] = {}
        self._warn_seen = b.warning[:, _BAD_STATE_WARNINGS, 1].copy()
        self._total_unstable = 0
        b.reset()  # default state, derived fields computed

    # ---- derived fields (the state tensors: SimBackend) ----
    def data_field(self, name: str) -> torch.Tensor:
        if name not in self._fields:
            # bound once; refreshed by every later call (a first read after binding needs one)
            self._fields[name] = _view(self.batch.bind(name))
            self.batch.forward(stage=self._stage or int(mujoco.mjtStage.mjSTAGE_VEL))
        return self._fields[name]

    # ---- stepping ----
    def step(self, substeps: int = 1) -> StepReport:
        failed = None
        try:
            self.batch.step(nstep=substeps, stage=self._stage)
        except SimulationError as err:  # those worlds kept their state; the rest stepped
            failed = err.ids
        return self._health(failed)

    def _health(self, failed: np.ndarray | None) -> StepReport:
        seen = self.batch.warning[:, _BAD_STATE_WARNINGS, 1]
        bad = (seen > self._warn_seen).any(axis=1)  # MuJoCo reset these worlds itself
        self._warn_seen[:] = seen
        qvel = self._np_qvel
        with np.errstate(invalid="ignore"):
            bad |= ~(np.abs(qvel) <= self._max_qvel).all(axis=1)  # catches NaN too
        if failed is not None:
            bad[failed] = True
        n = int(bad.sum())
        self._total_unstable += n
        return StepReport(unstable=torch.from_numpy(bad), num_unstable=n)

    def forward(self, ids: torch.Tensor | None = None) -> None:
        self.batch.forward(None if ids is None else _np_ids(ids))

    def reset(self, ids: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor,
              ctrl: torch.Tensor | None = None) -> None:
        idx = _np_ids(ids)
        if idx.size == 0:
            return
        self.batch.reset(idx, stage=int(mujoco.mjtStage.mjSTAGE_NONE))
        self._qpos[idx] = qpos.to(self.dtype).cpu()
        self._qvel[idx] = qvel.to(self.dtype).cpu()
        if ctrl is not None:
            self._ctrl[idx] = ctrl.to(self.dtype).cpu()
            if self._history is not None:  # the held ctrl, not zeros, in every past sample
                self._history[np.ix_(idx, self._history_cols)] = (
                    self._ctrl[idx][:, self._history_act].numpy())
        self._xfrc[idx] = 0.0
        self._np_warmstart[idx] = 0.0
        self._qfrc[idx] = 0.0
        self.batch.forward(idx)
        self._warn_seen[idx] = self.batch.warning[idx][:, _BAD_STATE_WARNINGS, 1]

    # ---- per-world model fields ----
    def model_field(self, name: str) -> torch.Tensor:
        check_randomizable(name)
        if name not in self._model_fields:
            self._model_fields[name] = torch.from_numpy(self.batch.expand(name))
        return self._model_fields[name]

    def commit_model_fields(self, ids: torch.Tensor | None = None) -> None:
        if needs_setconst(set(self._model_fields)):
            self.batch.set_const(None if ids is None else _np_ids(ids))



def _ctrl_history(model: mujoco.MjModel, batch: Batch
                  ) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
    """The batch's history rows and the delay samples' columns / actuators."""
    cols, acts = ctrl_history_columns(model)
    return (batch.bind("history") if len(cols) else None), cols, acts


def _np_ids(ids: torch.Tensor | np.ndarray) -> np.ndarray:
    if isinstance(ids, torch.Tensor):
        ids = ids.detach().cpu().numpy()
    ids = np.asarray(ids)
    if ids.dtype == bool:
        ids = np.flatnonzero(ids)
    return ids.astype(np.int64, copy=False)
