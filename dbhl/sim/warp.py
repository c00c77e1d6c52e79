"""GPU backend: MuJoCo Warp (`mujoco_warp`), N worlds behind the same interface as `CpuBackend`.

State, controls, applied forces, sensors and the randomizable model fields are zero-copy torch
views (`wp.to_torch`) of the Warp arrays (float32), so the task writes and reads them in place on
the GPU. Every randomizable model field is batched per world at `put_model` (a leading nworld
dimension; a few KB per world). On CUDA the substep loop — `substeps` x `mjw.step`, then the
position and velocity stages and their sensors, as `CpuBackend`'s `stage="vel"` — is captured
once into a CUDA graph and replayed. Warp's CPU device runs the same code without graphs: the
parity test uses it.

Install with the extra: `pip install -e '.[gpu]'` (mujoco-warp, warp-lang).
"""

from __future__ import annotations

import importlib.util
import sys

import mujoco
import numpy as np
import torch

from dbhl.errors import DbhlError
from dbhl.sim.backend import (
    RANDOMIZABLE_FIELDS,
    SimBackend,
    StepReport,
    check_num_worlds,
    check_randomizable,
    ctrl_history_columns,
    needs_setconst,
)

_MISSING = ("backend 'warp' needs mujoco-warp and warp-lang: pip install -e '.[gpu]' "
            "(or use --backend cpu)")


# Warp allocates constraint rows and contacts per world up front (mujoco.batch grows them):
# standing takes 8 contacts / 32 rows, a robot lying on the terrain needed 112 rows; Warp's own
# guess for this model is 96 rows. A world that runs out is reported unstable (_health).
DEFAULT_NJMAX = 256
DEFAULT_NCONMAX = 64


def warp_available() -> bool:
    return all(importlib.util.find_spec(m) is not None for m in ("warp", "mujoco_warp"))


def require_warp() -> None:
    """A one-line error naming the extra where mujoco-warp or warp-lang is not installed."""
    if not warp_available():
        raise DbhlError(_MISSING)


def _import():
    require_warp()
    import warp as wp

    # before mujoco_warp's import initializes Warp: no banner, no line per kernel module loaded
    wp.config.quiet = True
    wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    import mujoco_warp as mjw

    return wp, mjw


def resolve_device(device: str | torch.device | None) -> str:
    """A Warp device name for a torch device ("cuda:0", "cpu"); a one-line error without one."""
    wp, _ = _import()
    name = str(device or "cuda")
    if name.startswith("cuda"):
        wp.init()
        if not wp.is_cuda_available():
            raise DbhlError("backend 'warp' on device 'cuda': no CUDA device is visible (no "
                            "NVIDIA driver/GPU here); use --device cpu --backend cpu, or Warp's "
                            "CPU device for tests (device='cpu')")
        return name if ":" in name else "cuda:0"
    if name != "cpu":
        raise DbhlError(f"unknown device {name!r} for backend 'warp'; allowed: cuda[:i], cpu")
    return "cpu"


class WarpBackend(SimBackend):
    """num_worlds worlds of `model` on MuJoCo Warp on `device` ("cuda[:i]" or "cpu")."""

    def __init__(self, model: mujoco.MjModel, num_worlds: int, *, device: str = "cuda",
                 graph: bool | None = None, max_qvel: float = 1e3,
                 nconmax: int = DEFAULT_NCONMAX, njmax: int = DEFAULT_NJMAX,
                 nthread: int = 0) -> None:
        wp, mjw = _import()
        self.wp, self.mjw = wp, mjw
        self.model = model
        self.num_worlds = n = check_num_worlds(num_worlds)
        self.wp_device = resolve_device(device)
        self.device = torch.device(self.wp_device)
        self.dtype = torch.float32
        self._max_qvel = max_qvel
        # no forward pass here: put_data would size against the contacts of qpos0 (the robot
        # sunk into the floor: 24 contacts); the first reset computes the state's own
        data = mujoco.MjData(model)
        with wp.ScopedDevice(self.wp_device):
            try:
                self.m = mjw.put_model(model, batch_sizes={f: n for f in RANDOMIZABLE_FIELDS})
            except NotImplementedError as err:
                raise DbhlError(f"MuJoCo Warp cannot simulate this model: {err}") from None
            try:
                self.d = mjw.put_data(model, data, nworld=n, nconmax=nconmax, njmax=njmax)
            except ValueError as err:  # e.g. "njmax overflow (njmax must be >= 32)"
                raise DbhlError(f"MuJoCo Warp cannot allocate the worlds: {err} "
                                "(--env.sim.njmax / --env.sim.nconmax)") from None
        # Warp would print from a kernel at every overflowing step; _health reports instead
        self.m.opt.warn_overflow = 0
        t = wp.to_torch
        d = self.d
        self._qpos, self._qvel, self._ctrl = t(d.qpos), t(d.qvel), t(d.ctrl)
        self._xfrc, self._qfrc = t(d.xfrc_applied), t(d.qfrc_applied)
        self._sensordata, self._warmstart = t(d.sensordata), t(d.qacc_warmstart)
        self._history = t(d.history) if model.nhistory else None
        self._overflow = t(d.overflow)  # per world, sticky until the world's reset
        self._history_cols, self._history_act = ctrl_history_columns(model)
        self._qpos0 = torch.as_tensor(model.qpos0, dtype=self.dtype, device=self.device)
        self._fields: dict[str, torch.Tensor] = {}
        self._model_fields: dict[str, torch.Tensor] = {}
        self._total_unstable = 0
        self._total_overflow = 0
        self._graph = None
        self._graph_substeps = None
        self._use_graph = self.wp_device.startswith("cuda") if graph is None else graph
        self._sync_forward()

    # ---- derived fields (the state tensors: SimBackend) ----
    def data_field(self, name: str) -> torch.Tensor:
        if name not in self._fields:
            arr = getattr(self.d, name, None)
            if arr is None:
                raise DbhlError(f"MuJoCo Warp's Data has no field {name!r}")
            self._fields[name] = self.wp.to_torch(arr)
        return self._fields[name]

    # ---- stepping ----
    def _substeps(self, substeps: int) -> None:
        mjw, m, d = self.mjw, self.m, self.d
        for _ in range(substeps):
            mjw.step(m, d)
        # stage "vel": position- and velocity-dependent sensors at the new state
        mjw.fwd_position(m, d)
        mjw.sensor_pos(m, d)
        mjw.fwd_velocity(m, d)
        mjw.sensor_vel(m, d)

    def step(self, substeps: int = 1) -> StepReport:
        wp = self.wp
        with wp.ScopedDevice(self.wp_device):
            if self._use_graph:
                if self._graph is None or self._graph_substeps != substeps:
                    with wp.ScopedCapture() as capture:
                        self._substeps(substeps)
                    self._graph, self._graph_substeps = capture.graph, substeps
                wp.capture_launch(self._graph)
            else:
                self._substeps(substeps)
        return self._health()

    def _health(self) -> StepReport:
        qvel = self._qvel
        bad = ~(qvel.abs() <= self._max_qvel).all(dim=1)  # catches NaN too
        bad |= ~torch.isfinite(self._qpos).all(dim=1)
        overflow = self._overflow != 0  # constraints or contacts dropped: wrong physics
        n_overflow = int(overflow.sum())
        if n_overflow:
            if not self._total_overflow:
                print(f"warning: MuJoCo Warp ran out of constraint rows (njmax={self.d.njmax}) "
                      f"or contacts (nconmax {self.d.naconmax // self.num_worlds}) in "
                      f"{n_overflow} world(s); they are reset as unstable (raise "
                      "--env.sim.njmax / --env.sim.nconmax if it repeats)", file=sys.stderr)
            self._total_overflow += n_overflow
            bad |= overflow
        n = int(bad.sum())
        self._total_unstable += n
        return StepReport(unstable=bad, num_unstable=n)

    def _sync_forward(self) -> None:
        with self.wp.ScopedDevice(self.wp_device):
            self.mjw.forward(self.m, self.d)
            self.mjw.fwd_position(self.m, self.d)
            self.mjw.sensor_pos(self.m, self.d)
            self.mjw.fwd_velocity(self.m, self.d)
            self.mjw.sensor_vel(self.m, self.d)

    def forward(self, ids: torch.Tensor | None = None) -> None:
        self._sync_forward()  # all worlds: cheaper on a GPU than selecting some

    def reset(self, ids: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor,
              ctrl: torch.Tensor | None = None) -> None:
        idx = _ids(ids, self.device)
        if idx.numel() == 0:
            return
        # MuJoCo's own reset of those worlds first (time, delay-history times, warm start), as
        # mujoco.batch's reset does; then the given state
        mask = torch.zeros(self.num_worlds, dtype=torch.bool, device=self.device)
        mask[idx] = True
        with self.wp.ScopedDevice(self.wp_device):
            self.mjw.reset_data(self.m, self.d, reset=self.wp.from_torch(mask))
        self._qpos[idx] = qpos.to(self.device, self.dtype)
        self._qvel[idx] = qvel.to(self.device, self.dtype)
        if ctrl is not None:
            self._ctrl[idx] = ctrl.to(self.device, self.dtype)
            if self._history is not None and len(self._history_cols):
                cols = torch.as_tensor(self._history_cols, device=self.device)
                acts = torch.as_tensor(self._history_act, device=self.device)
                self._history[idx[:, None], cols[None, :]] = self._ctrl[idx][:, acts]
        self._xfrc[idx] = 0.0
        self._qfrc[idx] = 0.0
        self._warmstart[idx] = 0.0
        self._sync_forward()

    # ---- per-world model fields ----
    def model_field(self, name: str) -> torch.Tensor:
        check_randomizable(name)
        if name not in self._model_fields:
            self._model_fields[name] = self.wp.to_torch(getattr(self.m, name))
        return self._model_fields[name]

    def commit_model_fields(self, ids: torch.Tensor | None = None) -> None:
        if needs_setconst(set(self._model_fields)):
            with self.wp.ScopedDevice(self.wp_device):
                self.mjw.set_const(self.m, self.d)
            self._graph = None  # captured launches hold the old constants' pointers



def _ids(ids: torch.Tensor | np.ndarray, device: torch.device) -> torch.Tensor:
    ids = torch.as_tensor(ids, device=device)
    if ids.dtype == torch.bool:
        ids = ids.nonzero(as_tuple=False).flatten()
    return ids.long()
