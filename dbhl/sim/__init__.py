"""Simulator backends: many worlds of one MjModel as batched torch tensors."""

from __future__ import annotations

import mujoco
import torch

from dbhl.errors import DbhlError, check_choice
from dbhl.sim.backend import RANDOMIZABLE_FIELDS, SimBackend, StepReport

BACKENDS = ("cpu", "warp")


def make_backend(name: str, model: mujoco.MjModel, num_worlds: int, **kwargs) -> SimBackend:
    """A backend by name: 'cpu' (mujoco.batch) or 'warp' (MuJoCo Warp; `device=` cuda[:i] or
    cpu; needs the `gpu` extra)."""
    check_choice("backend", name, BACKENDS)
    if name == "cpu":
        from dbhl.sim.cpu import CpuBackend

        for warp_only in ("device", "njmax", "nconmax"):
            kwargs.pop(warp_only, None)
        return CpuBackend(model, num_worlds, **kwargs)
    from dbhl.sim.warp import WarpBackend

    return WarpBackend(model, num_worlds, **kwargs)


def check_device(device: str | torch.device, backend: str = "cpu") -> torch.device:
    """The torch device the task runs on, or a one-line error: the backend's packages missing
    (first: that is what to install), a device name torch does not know, a CUDA device torch
    cannot use here (a CPU build of torch, no NVIDIA driver/GPU, an index past the last GPU)."""
    check_choice("backend", backend, BACKENDS)
    if backend == "warp":
        from dbhl.sim.warp import require_warp

        require_warp()
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError):
        raise DbhlError(f"unknown device {str(device)!r}; allowed: cpu, cuda, cuda:i") from None
    if dev.type not in ("cpu", "cuda"):
        raise DbhlError(f"device {str(device)!r} is not supported; allowed: cpu, cuda, cuda:i")
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            build = "a CPU-only build" if torch.version.cuda is None else "no GPU visible"
            raise DbhlError(f"device {str(device)!r}: torch {torch.__version__} has no CUDA "
                            f"device here ({build}); use --device cpu, or on a GPU machine "
                            "install torch's CUDA build")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise DbhlError(f"device {str(device)!r}: only {torch.cuda.device_count()} CUDA "
                            "device(s) here")
    return dev


__all__ = ["BACKENDS", "RANDOMIZABLE_FIELDS", "SimBackend", "StepReport", "check_device",
           "make_backend"]
