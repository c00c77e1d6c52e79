"""Checkpoints: written atomically, read safely, found in a run directory.

A checkpoint is rsl-rl's saved dict (model, optimizer, normalizer states; `iter`; `infos`) plus
our value-head names. It is written to a temporary file in the same directory, flushed to disk
and renamed over the target, so a run killed at any moment leaves either the old file or the new
one, never half of one. It is read with `torch.load(weights_only=True)`: only tensors and plain
containers, no pickled code.
"""

from __future__ import annotations

import os
import pickle
import re
import zipfile
from pathlib import Path
from typing import Any

import torch

from dbhl.errors import DbhlError
from dbhl.files import atomic_path

CHECKPOINT_PATTERN = re.compile(r"^model_(\d+)\.pt$")


def checkpoint_name(iteration: int) -> str:
    return f"model_{iteration}.pt"


def save_checkpoint(state: dict[str, Any], path: str | os.PathLike) -> Path:
    """Write `state` to `path` atomically (temporary file + fsync + rename)."""
    with atomic_path(path) as tmp:
        torch.save(state, tmp)
    return Path(path)


def load_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu"
                    ) -> dict[str, Any]:
    """Read a checkpoint with `weights_only=True`; a missing, truncated or foreign file is one
    DbhlError naming it."""
    path = Path(path)
    if not path.is_file():
        raise DbhlError(f"checkpoint {str(path)!r} does not exist")
    try:
        state = torch.load(path, map_location=map_location, weights_only=True)
    except (RuntimeError, EOFError, pickle.UnpicklingError, zipfile.BadZipFile, OSError,
            ValueError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise DbhlError(f"checkpoint {str(path)!r} is corrupt or truncated ({first[:120]})") \
            from err
    required = ("actor_state_dict", "critic_state_dict", "iter")
    if not isinstance(state, dict) or any(k not in state for k in required):
        raise DbhlError(f"checkpoint {str(path)!r} is not a dbhl/rsl-rl checkpoint (needs keys "
                        f"{', '.join(required)})")
    return state


def list_checkpoints(run_dir: str | os.PathLike) -> list[Path]:
    """`model_<it>.pt` files of a run directory, by iteration."""
    run_dir = Path(run_dir)
    found = [(int(m.group(1)), p) for p in run_dir.glob("model_*.pt")
             if (m := CHECKPOINT_PATTERN.match(p.name))]
    return [p for _, p in sorted(found)]


def latest_checkpoint(run_dir: str | os.PathLike) -> Path | None:
    found = list_checkpoints(run_dir)
    return found[-1] if found else None


def resolve_checkpoint(run_or_checkpoint: str | os.PathLike) -> tuple[Path, Path]:
    """(run directory, checkpoint) from a run directory (its latest checkpoint) or a file."""
    path = Path(run_or_checkpoint)
    if path.is_dir():
        ckpt = latest_checkpoint(path)
        if ckpt is None:
            raise DbhlError(f"run directory {str(path)!r} holds no checkpoint (model_<it>.pt)")
        return path, ckpt
    if path.is_file():
        return path.parent, path
    raise DbhlError(f"{str(path)!r} is neither a run directory nor a checkpoint file")


def prune_checkpoints(run_dir: str | os.PathLike, keep: int) -> None:
    """Delete all but the newest `keep` checkpoints (keep <= 0: keep all)."""
    if keep <= 0:
        return
    for old in list_checkpoints(run_dir)[:-keep]:
        old.unlink(missing_ok=True)
