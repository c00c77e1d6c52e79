"""Sub-terrain generators, one per kind, registered by name; and difficulty -> parameters.

Every generator has the signature (params, tile_config, tile_origin_xy) -> TileGeometry, where
tile_origin_xy is the tile's lower-left corner (min x, min y) in world coordinates.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from dbhl.errors import check_choice, check_range
from dbhl.terrain.config import KINDS, GridConfig, SubTerrainParams, TileConfig
from dbhl.terrain.dumbbell import dumbbell_tile
from dbhl.terrain.geometry import TileGeometry, column, piece, rect_outline
from dbhl.terrain.narrow import Flat, NarrowPart, NarrowSection, Ramp, Stairs

SubTerrainFn = Callable[[SubTerrainParams, TileConfig, tuple[float, float]], TileGeometry]


def flat(params: SubTerrainParams, tile: TileConfig,
         tile_origin_xy: tuple[float, float]) -> TileGeometry:
    """A narrow flat strip at z = 0 between the platforms."""
    parts = (Flat(params.resolved_narrow_length(tile)),)
    return _dumbbell(parts, params, tile, tile_origin_xy)


def slope(params: SubTerrainParams, tile: TileConfig,
          tile_origin_xy: tuple[float, float]) -> TileGeometry:
    """Up at `slope` for half the narrow section, down at -`slope` for the other half."""
    half = 0.5 * params.resolved_narrow_length(tile)
    parts = (Ramp(half, params.slope), Ramp(half, -params.slope))
    return _dumbbell(parts, params, tile, tile_origin_xy)


def stairs_parts(half: float, rise: float, tread: float) -> tuple[NarrowPart, ...]:
    """Stairs up over `half` metres and their mirror image down over the next `half`.

    n = floor(half / tread) whole treads fit each half, leaving r = half - n * tread. The treads
    are at rise, 2 rise, ..., n rise; the top landing at n rise joins the last tread up, the
    2 r left over and the first tread down (2 tread + 2 r long); then n - 1 treads go down to
    `rise`, and the last drop is onto the end platform at z = 0. With no whole tread (n = 0)
    the section is flat.
    """
    n = math.floor(half / tread + 1e-9)
    if n == 0:
        return (Flat(2.0 * half),)
    landing = tread + 2.0 * (half - n * tread)
    parts: list[NarrowPart] = [Stairs(n, rise, tread, "up"), Flat(landing)]
    if n > 1:
        parts.append(Stairs(n - 1, rise, tread, "down"))
    return tuple(parts)


def stairs(params: SubTerrainParams, tile: TileConfig,
           tile_origin_xy: tuple[float, float]) -> TileGeometry:
    """Narrow stairs up then symmetrically down (see `stairs_parts` for the rounding)."""
    half = 0.5 * params.resolved_narrow_length(tile)
    parts = stairs_parts(half, params.step_height, params.step_tread)
    return _dumbbell(parts, params, tile, tile_origin_xy)


def planar(params: SubTerrainParams, tile: TileConfig,
           tile_origin_xy: tuple[float, float]) -> TileGeometry:
    """Flat ground at z = 0 over the whole tile: no pit, no narrow path."""
    params.check_fits(tile)
    ox, oy = float(tile_origin_xy[0]), float(tile_origin_xy[1])
    x1, y1 = ox + tile.tile_length, oy + tile.tile_width
    sx, sy, sz = tile.spawn_local
    return TileGeometry(
        boxes=(column(ox, x1, oy, y1, 0.0, -tile.pit_depth, "ground"),),
        pieces=piece(ox, x1, oy, y1, 0.0)[None], segments=rect_outline(ox, x1, oy, y1),
        origin=np.array([ox + sx, oy + sy, sz]), kind="planar", bounds=(ox, x1, oy, y1),
        params=params)


def _dumbbell(parts: tuple[NarrowPart, ...], params: SubTerrainParams, tile: TileConfig,
              tile_origin_xy: tuple[float, float]) -> TileGeometry:
    section = NarrowSection(params.width, parts, name=params.kind)
    return dumbbell_tile(section, tile, tile_origin_xy, kind=params.kind, params=params)


SUBTERRAINS: dict[str, SubTerrainFn] = {
    "flat": flat, "slope": slope, "stairs": stairs, "planar": planar}


def lerp(easy_hard: tuple[float, float], difficulty: float) -> float:
    """The value `difficulty` of the way from the easy end to the hard end."""
    easy, hard = easy_hard
    return easy + (hard - easy) * difficulty


def make_params(kind: str, difficulty: float, grid: GridConfig | None = None) -> SubTerrainParams:
    """The curriculum's parameters for `kind` at `difficulty` in [0, 1] (ranges from `grid`).

    All kinds get the same width, slope and step height at a given difficulty; each generator
    reads only what it uses.
    """
    check_choice("kind", kind, KINDS)
    check_range("difficulty", difficulty, 0.0, 1.0)
    grid = GridConfig() if grid is None else grid
    return SubTerrainParams(kind=kind, width=lerp(grid.width_range, difficulty),
                            slope=lerp(grid.slope_range, difficulty),
                            step_height=lerp(grid.step_height_range, difficulty),
                            step_tread=grid.step_tread)


def make_tile(params: SubTerrainParams, tile: TileConfig,
              tile_origin_xy: tuple[float, float]) -> TileGeometry:
    """Run the generator registered for params.kind."""
    return SUBTERRAINS[check_choice("kind", params.kind, tuple(SUBTERRAINS))](
        params, tile, tile_origin_xy)
