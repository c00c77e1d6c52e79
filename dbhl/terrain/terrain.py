"""Terrain: a regular grid of tiles; built as the curriculum grid or as one single track.

Tile (r, c) covers x in [x0 + r L, x0 + (r + 1) L] and y in [y0 + c W, y0 + (c + 1) W], where
(x0, y0) is the grid origin. make_grid centres the grid on the world origin; make_single puts
the one tile's spawn point at the world origin, so the path runs along +x from there on y = 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from dbhl.errors import DbhlError
from dbhl.terrain.config import GridConfig, SubTerrainParams, TileConfig
from dbhl.terrain.dumbbell import dumbbell_tile
from dbhl.terrain.geometry import Box, TileGeometry, column
from dbhl.terrain.narrow import NarrowSection
from dbhl.terrain.seams import remove_seams
from dbhl.terrain.subterrains import make_params, make_tile

PIT_MARGIN = 2.0
"""How far (m) the pit floor reaches past the grid on every side, so a falling robot lands."""
PIT_THICKNESS = 0.2


class Terrain:
    """A grid of tiles plus the pit floor under all of them.

    Attributes:
        tiles: tiles[r][c], rows along x (difficulty levels), columns along y.
        boxes: every collision box, tile by tile in row-major order, then the pit floor.
        origins: (num_rows, num_cols, 3) spawn points (robots face +x).
        kinds: (num_rows, num_cols) kind names; levels: (num_rows, num_cols) ints;
        difficulties: (num_rows, num_cols), NaN for a single track.
        segments: segments[r][c], the outline without seams between tiles (see seams.py).
        grid_origin: (2,) lower-left corner; tile_size: (L, W);
        bounds: (x_min, x_max, y_min, y_max) of the tiles; pit_floor_z: the pit floor's top.
        column_weights: (num_cols,) share of worlds per column, summing to 1 (the kind mix).
    """

    def __init__(self, tiles: Sequence[Sequence[TileGeometry]], tile_config: TileConfig,
                 grid_origin: tuple[float, float],
                 column_weights: Sequence[float] | None = None) -> None:
        if not tiles or not tiles[0] or any(len(row) != len(tiles[0]) for row in tiles):
            raise DbhlError("tiles must be a non-empty rectangular grid; allowed: rows of "
                            "equal length")
        self.tiles: tuple[tuple[TileGeometry, ...], ...] = tuple(tuple(row) for row in tiles)
        self.tile_config = tile_config
        self.num_rows, self.num_cols = len(self.tiles), len(self.tiles[0])
        self.grid_origin = np.array(grid_origin, dtype=np.float64)
        self.tile_size = (tile_config.tile_length, tile_config.tile_width)
        x0, y0 = self.grid_origin
        self.bounds = (x0, x0 + self.num_rows * tile_config.tile_length,
                       y0, y0 + self.num_cols * tile_config.tile_width)
        self.pit_floor_z = -tile_config.pit_depth

        self.origins = np.array([[t.origin for t in row] for row in self.tiles])
        # share of worlds that start in each column (the kind mix); uniform unless given
        weights = np.ones(self.num_cols) if column_weights is None else np.asarray(
            column_weights, dtype=np.float64)
        if weights.shape != (self.num_cols,) or (weights < 0).any() or weights.sum() <= 0:
            raise DbhlError(f"column_weights {weights.tolist()}; allowed: {self.num_cols} "
                            "non-negative numbers, not all 0")
        self.column_weights = weights / weights.sum()
        self.kinds = np.array([[t.kind for t in row] for row in self.tiles])
        self.levels = np.array([[t.level for t in row] for row in self.tiles], dtype=np.int64)
        self.difficulties = np.array(
            [[math.nan if t.difficulty is None else t.difficulty for t in row]
             for row in self.tiles], dtype=np.float64)
        self.segments = remove_seams(self.tiles)

        bx0, bx1, by0, by1 = self.bounds
        self.pit_floor: Box = column(bx0 - PIT_MARGIN, bx1 + PIT_MARGIN, by0 - PIT_MARGIN,
                                     by1 + PIT_MARGIN, self.pit_floor_z,
                                     self.pit_floor_z - PIT_THICKNESS, "pit")
        self.boxes: tuple[Box, ...] = (
            *(b for row in self.tiles for t in row for b in t.boxes), self.pit_floor)

    def tile(self, row: int, col: int) -> TileGeometry:
        """The tile at (row, col)."""
        return self.tiles[row][col]

    def __repr__(self) -> str:
        return (f"Terrain({self.num_rows}x{self.num_cols} tiles, {len(self.boxes)} boxes, "
                f"bounds={tuple(round(float(b), 3) for b in self.bounds)})")


def column_kinds(config: GridConfig) -> list[str]:
    """Kind of each column: contiguous blocks by the largest remainder method (see GridConfig)."""
    quotas = [(kind, p * config.num_cols) for kind, p in config.proportions]
    counts = {kind: math.floor(q + 1e-9) for kind, q in quotas}
    left = config.num_cols - sum(counts.values())
    # Stable sort: equal remainders keep the listed order.
    by_remainder = sorted(quotas, key=lambda kq: -(kq[1] - counts[kq[0]]))
    for kind, _ in by_remainder[:left]:
        counts[kind] += 1
    return [kind for kind, _ in config.proportions for _ in range(counts[kind])]


def make_grid(config: GridConfig | None = None) -> Terrain:
    """The curriculum: num_levels rows of rising difficulty, columns by kind, centred at 0."""
    config = GridConfig() if config is None else config
    tile = config.tile
    L, W = tile.tile_length, tile.tile_width
    origin = (-0.5 * config.num_levels * L, -0.5 * config.num_cols * W)
    kinds = column_kinds(config)
    rows = []
    for r in range(config.num_levels):
        d = config.difficulty(r)
        rows.append([
            replace(make_tile(make_params(kind, d, config), tile,
                              (origin[0] + r * L, origin[1] + c * W)), level=r, difficulty=d)
            for c, kind in enumerate(kinds)])
    share = dict(config.proportions)
    weights = [share[k] / kinds.count(k) for k in kinds]
    return Terrain(rows, tile, origin, column_weights=weights)


def make_single(params: SubTerrainParams | NarrowSection,
                tile_config: TileConfig | None = None) -> Terrain:
    """One tile whose spawn point is the world origin; the path runs along +x on y = 0.

    `params` is either a sub-terrain (any kind) or an explicit NarrowSection (for tracks such as
    `realworld`), laid between the two platforms.
    """
    tile = TileConfig() if tile_config is None else tile_config
    sx, sy, _ = tile.spawn_local
    origin = (-sx, -sy)
    if isinstance(params, NarrowSection):
        geom = dumbbell_tile(params, tile, origin, kind=params.name, params=params)
    else:
        geom = make_tile(params, tile, origin)
    return Terrain([[geom]], tile, origin)
