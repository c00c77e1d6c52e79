"""The paper's metrics (Sec. IV): success = x-displacement >= 4 m; MXD = mean x-displacement.
Each with its standard deviation over episodes (success: of the 0/1 outcomes)."""

from __future__ import annotations

import numpy as np

from dbhl.errors import DbhlError
from dbhl.eval.settings import SUCCESS_DISTANCE


def summarize(x_displacement: np.ndarray, success_distance: float = SUCCESS_DISTANCE) -> dict:
    x = np.asarray(x_displacement, dtype=np.float64).reshape(-1)
    if x.size == 0:
        raise DbhlError("no episodes to summarize")
    if not np.isfinite(x).all():
        raise DbhlError("x-displacements must be finite")
    success = (x >= success_distance).astype(np.float64)
    return {"success_rate": float(success.mean()), "success_std": float(success.std()),
            "mxd": float(x.mean()), "mxd_std": float(x.std()), "episodes": int(x.size)}
