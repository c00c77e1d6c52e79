"""Simulator backends: many worlds of one MjModel as batched torch tensors."""

from __future__ import annotations

import mujoco

from dbhl.errors import check_choice
from dbhl.sim.backend import RANDOMIZABLE_FIELDS, SimBackend, StepReport

BACKENDS = ("cpu", "warp")


def make_backend(name: str, model: mujoco.MjModel, num_worlds: int, **kwargs) -> SimBackend:
    """A backend by name: 'cpu' (mujoco.batch) or 'warp' (MuJoCo Warp; `device=` cuda[:i] or
    cpu; needs the `gpu` extra)."""
    check_choice("backend", name, BACKENDS)
    if name == "cpu":
        from dbhl.sim.cpu import CpuBackend

        kwargs.pop("device", None)
        return CpuBackend(model, num_worlds, **kwargs)
    from dbhl.sim.warp import WarpBackend

    return WarpBackend(model, num_worlds, **kwargs)


__all__ = ["BACKENDS", "RANDOMIZABLE_FIELDS", "SimBackend", "StepReport", "make_backend"]
