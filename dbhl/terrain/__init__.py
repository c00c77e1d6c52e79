"""Narrow terrain: raised walkways over a pit, as MuJoCo boxes plus analytic torch queries.

Names are imported lazily (PEP 562), so `dbhl.terrain.to_mujoco` or the builders do not pull in
torch and matplotlib; only the queries and the preview need them.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from dbhl.terrain.config import KINDS, GridConfig, SubTerrainParams, TileConfig
    from dbhl.terrain.geometry import Box, TileGeometry
    from dbhl.terrain.narrow import Flat, NarrowPart, NarrowSection, Ramp, Stairs
    from dbhl.terrain.preview import draw_preview
    from dbhl.terrain.queries import TerrainQueries
    from dbhl.terrain.subterrains import SUBTERRAINS, make_params, make_tile
    from dbhl.terrain.tables import TerrainTables, padded_tables
    from dbhl.terrain.terrain import Terrain, column_kinds, make_grid, make_single
    from dbhl.terrain.to_mujoco import add_terrain, terrain_only_model
    from dbhl.terrain.tracks import TRACKS, make_track, track_names

_MODULE_OF = {
    "KINDS": "config", "GridConfig": "config", "SubTerrainParams": "config",
    "TileConfig": "config",
    "Box": "geometry", "TileGeometry": "geometry",
    "Flat": "narrow", "NarrowPart": "narrow", "NarrowSection": "narrow", "Ramp": "narrow",
    "Stairs": "narrow",
    "draw_preview": "preview",
    "TerrainQueries": "queries",
    "SUBTERRAINS": "subterrains", "make_params": "subterrains", "make_tile": "subterrains",
    "TerrainTables": "tables", "padded_tables": "tables",
    "Terrain": "terrain", "column_kinds": "terrain", "make_grid": "terrain",
    "make_single": "terrain",
    "add_terrain": "to_mujoco", "terrain_only_model": "to_mujoco",
    "TRACKS": "tracks", "make_track": "tracks", "track_names": "tracks",
}

__all__ = [
    "KINDS", "SUBTERRAINS", "TRACKS", "Box", "Flat", "GridConfig", "NarrowPart", "NarrowSection",
    "Ramp", "Stairs", "SubTerrainParams", "Terrain", "TerrainQueries", "TerrainTables",
    "TileConfig", "TileGeometry", "add_terrain", "column_kinds", "draw_preview", "make_grid",
    "make_params", "make_single", "make_tile", "make_track", "padded_tables",
    "terrain_only_model", "track_names",
]


def __getattr__(name: str) -> Any:
    if name not in _MODULE_OF:
        raise AttributeError(f"module 'dbhl.terrain' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"dbhl.terrain.{_MODULE_OF[name]}"), name)
    globals()[name] = value  # later look-ups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
