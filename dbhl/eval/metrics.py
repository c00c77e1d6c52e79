"""The paper's metrics (Sec. IV): success = x-displacement >= 4 m; MXD = mean x-displacement.
Each with its standard deviation over episodes (success: of the 0/1 outcomes).

The x-displacement of an episode is how far its rear foot got: the smaller of the two soles'
x at its last control step before the fall was detected, minus the same at the start. A walking
robot's rear foot follows the pelvis within half a stride, so this is the distance walked (at
most a half stride short, never long); a falling robot topples about its feet, so the pelvis'
forward swing (~0.8-0.9 m by the time the tilt passes 1 rad) is not counted, and neither is a
pelvis that leans forward while walking (a walking H1-2 pelvis is often pitched 0.3-0.4 rad).
"""

from __future__ import annotations

import numpy as np

from dbhl.errors import DbhlError
from dbhl.eval.settings import SUCCESS_DISTANCE


class RearFootDisplacement:
    """The rear foot's x-displacement at the last step before the fall, one control step at a
    time."""

    def __init__(self, x0: np.ndarray) -> None:
        self.x0 = np.array(x0, dtype=np.float64).reshape(-1)
        self.value = np.zeros_like(self.x0)

    def update(self, rear_x: np.ndarray, fallen: np.ndarray) -> None:
        """One control step: `fallen` worlds (this step included) keep their value."""
        rear_x = np.asarray(rear_x, dtype=np.float64)
        ok = ~np.asarray(fallen, dtype=bool) & np.isfinite(rear_x)
        self.value[ok] = rear_x[ok] - self.x0[ok]


def rear_foot_displacement(rear_x: np.ndarray, fallen: np.ndarray | None = None) -> np.ndarray:
    """(N,) x-displacements of trajectories of T control steps: `rear_x` and `fallen`
    (T + 1, N), row 0 the start (the smaller sole x, whether the world has fallen by then)."""
    x = np.asarray(rear_x, dtype=np.float64)
    fallen = np.zeros(x.shape, dtype=bool) if fallen is None else np.asarray(fallen, bool)
    if x.ndim != 2 or fallen.shape != x.shape:
        raise DbhlError("rear_x and fallen must be (steps + 1, episodes) arrays of one shape")
    tracker = RearFootDisplacement(x[0])
    for k in range(1, len(x)):
        tracker.update(x[k], fallen[k])
    return tracker.value


def summarize(x_displacement: np.ndarray, success_distance: float = SUCCESS_DISTANCE) -> dict:
    x = np.asarray(x_displacement, dtype=np.float64).reshape(-1)
    if x.size == 0:
        raise DbhlError("no episodes to summarize")
    if not np.isfinite(x).all():
        raise DbhlError("x-displacements must be finite")
    success = (x >= success_distance).astype(np.float64)
    return {"success_rate": float(success.mean()), "success_std": float(success.std()),
            "mxd": float(x.mean()), "mxd_std": float(x.std()), "episodes": int(x.size)}


def leg_gap_summary(least: np.ndarray, overlap_steps: np.ndarray,
                    upright_steps: np.ndarray) -> dict:
    """How close the two legs' collision shapes came in a setting's upright control steps
    (dbhl.eval.rollout.LegGap): the share of those steps with the shapes overlapping, pooled
    over the episodes; the episodes with any overlap; their deepest overlaps (m)."""
    least = np.asarray(least, dtype=np.float64)
    overlap = np.asarray(overlap_steps)
    counted = int(np.asarray(upright_steps).sum())
    deepest = -least[overlap > 0]
    return {"overlap_step_share": float(overlap.sum() / counted) if counted else 0.0,
            "upright_steps": counted,
            "episodes_overlapping": int((overlap > 0).sum()),
            "deepest_overlap_m": float(deepest.max()) if deepest.size else 0.0,
            "median_deepest_overlap_m": float(np.median(deepest)) if deepest.size else 0.0,
            "least_gap_m": float(least[np.isfinite(least)].min()) if np.isfinite(least).any()
            else None}
