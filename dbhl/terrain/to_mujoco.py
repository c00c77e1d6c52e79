"""Terrain boxes as static MuJoCo geoms (boxes, not a heightfield: exact edges, fast contacts)."""

from __future__ import annotations

import mujoco

from dbhl.terrain.geometry import Box
from dbhl.terrain.terrain import Terrain

TAG_RGBA: dict[str, tuple[float, float, float, float]] = {
    "platform": (0.55, 0.60, 0.68, 1.0),
    "path": (0.85, 0.62, 0.25, 1.0),
    "slope": (0.35, 0.65, 0.40, 1.0),
    "step": (0.30, 0.50, 0.80, 1.0),
    "ground": (0.60, 0.60, 0.55, 1.0),
    "pit": (0.20, 0.20, 0.22, 1.0),
}
_DEFAULT_RGBA = (0.7, 0.7, 0.7, 1.0)


def _add_box(spec: mujoco.MjSpec, name: str, box: Box, contype: int, conaffinity: int,
             friction: tuple[float, float, float]) -> None:
    spec.worldbody.add_geom(
        name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=box.center, size=box.half_size,
        quat=box.quat(), rgba=TAG_RGBA.get(box.tag, _DEFAULT_RGBA), contype=contype,
        conaffinity=conaffinity, friction=friction, group=0)


def add_terrain(spec: mujoco.MjSpec, terrain: Terrain, *, contype: int = 1,
                conaffinity: int = 2,
                friction: tuple[float, float, float] = (1.0, 0.005, 0.0001)) -> None:
    """Add every tile box (named terrain_r{r}_c{c}_{i}) and the pit floor (terrain_pit_floor)
    to spec.worldbody as static box geoms in geom group 0."""
    for r, row in enumerate(terrain.tiles):
        for c, tile in enumerate(row):
            for i, box in enumerate(tile.boxes):
                _add_box(spec, f"terrain_r{r}_c{c}_{i}", box, contype, conaffinity, friction)
    _add_box(spec, "terrain_pit_floor", terrain.pit_floor, contype, conaffinity, friction)


def terrain_only_model(terrain: Terrain) -> mujoco.MjModel:
    """A compiled model holding just the terrain (for tests and viewing)."""
    spec = mujoco.MjSpec()
    spec.modelname = "dbhl_terrain"
    add_terrain(spec, terrain)
    return spec.compile()
