"""Typed, frozen configs for narrow terrain: one tile, one sub-terrain, the curriculum grid.

Coordinates: z up, x forward (every path runs along +x), y left. Inside a tile, x runs from 0 to
tile_length and y from 0 to tile_width; the start platform's top is z = 0 in every tile.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from dbhl.errors import DbhlError, check_choice, check_range

KINDS: tuple[str, ...] = ("flat", "slope", "stairs", "planar")
"""Sub-terrain kinds: a narrow flat strip, a narrow ramp up and down, narrow stairs up and down,
and plain flat ground over the whole tile (no pit)."""


@dataclass(frozen=True)
class TileConfig:
    """Size and layout of one tile: start platform, narrow section, end platform, over a pit."""

    tile_length: float = 10.0  # along x
    tile_width: float = 2.0  # along y
    start_platform_length: float = 1.0
    end_platform_length: float = 1.0
    platform_width: float = 1.6  # centred on the tile's centreline
    pit_depth: float = 1.0  # the pit floor's top is at z = -pit_depth
    spawn_offset: float = 0.5  # spawn this far before the narrow section starts

    def __post_init__(self) -> None:
        check_range("tile_length", self.tile_length, 0.0, 1e3, low_open=True)
        check_range("tile_width", self.tile_width, 0.0, 1e3, low_open=True)
        check_range("platform_width", self.platform_width, 0.0, self.tile_width, low_open=True)
        check_range("pit_depth", self.pit_depth, 0.0, 1e3, low_open=True)
        check_range("start_platform_length", self.start_platform_length, 0.0, self.tile_length,
                    low_open=True)
        check_range("end_platform_length", self.end_platform_length, 0.0, self.tile_length,
                    low_open=True)
        platforms = self.start_platform_length + self.end_platform_length
        if platforms >= self.tile_length:
            raise DbhlError(f"start_platform_length + end_platform_length={platforms} leaves no "
                            f"narrow section; allowed: < tile_length={self.tile_length}")
        check_range("spawn_offset", self.spawn_offset, 0.0, self.start_platform_length,
                    low_open=True)

    @property
    def narrow_start(self) -> float:
        """Tile-local x where the narrow section starts (the start platform's inner edge)."""
        return self.start_platform_length

    @property
    def max_narrow_length(self) -> float:
        """Longest narrow section that still leaves both platforms their configured length."""
        return self.tile_length - self.start_platform_length - self.end_platform_length

    @property
    def centre_y(self) -> float:
        """Tile-local y of the centreline."""
        return 0.5 * self.tile_width

    @property
    def spawn_local(self) -> tuple[float, float, float]:
        """Tile-local spawn point: on the start platform's surface, on the centreline."""
        return (self.start_platform_length - self.spawn_offset, self.centre_y, 0.0)


@dataclass(frozen=True)
class SubTerrainParams:
    """Parameters of one tile's sub-terrain.

    narrow_length=None means the longest section that fits (tile_length minus both platforms,
    8 m for the default tile); a shorter section makes the end platform longer, so the tile's
    far edge still meets the next tile's start platform.
    """

    kind: str = "flat"
    width: float = 1.0  # path width (m)
    slope: float = 0.0  # gradient, rise over run
    step_height: float = 0.0  # m
    step_tread: float = 0.30  # m
    narrow_length: float | None = None  # m

    def __post_init__(self) -> None:
        check_choice("kind", self.kind, KINDS)
        check_range("width", self.width, 0.0, 1e3, low_open=True)
        check_range("slope", self.slope, 0.0, 1.0)  # as Ramp: steeper slabs would poke out
        check_range("step_height", self.step_height, 0.0, 10.0)
        check_range("step_tread", self.step_tread, 0.0, 1e3, low_open=True)
        if self.narrow_length is not None:
            check_range("narrow_length", self.narrow_length, 0.0, 1e3, low_open=True)

    def check_fits(self, tile: TileConfig) -> None:
        """Raise a DbhlError if this path does not fit `tile` (too wide or too long)."""
        if self.width > tile.platform_width:
            raise DbhlError(f"width={self.width} is wider than the tile's platforms; allowed: "
                            f"(0, {tile.platform_width}]")
        if self.narrow_length is not None:
            check_range("narrow_length", self.narrow_length, 0.0, tile.max_narrow_length,
                        low_open=True)

    def resolved_narrow_length(self, tile: TileConfig) -> float:
        """The narrow section's length on `tile` (None resolves to the longest that fits)."""
        self.check_fits(tile)
        return tile.max_narrow_length if self.narrow_length is None else self.narrow_length


@dataclass(frozen=True)
class GridConfig:
    """The curriculum grid: rows are difficulty levels (along x), columns are kinds (along y).

    Level l has difficulty d = l / (num_levels - 1) (d = 0 when there is one level), and every
    parameter is linear in d from its easy end to its hard end: width = 1.0 + (0.2 - 1.0) d.

    Columns go to kinds in the order of `proportions`, as contiguous blocks, by the largest
    remainder method: each kind first gets floor(p * num_cols) columns, and the columns left over
    go one each to the kinds with the largest fractional parts p * num_cols - floor(...) (ties go
    to the kind listed first). 10 columns at 0.3/0.3/0.3/0.1 give exactly 3/3/3/1.

    The default is one column per kind: tiles are deterministic, so two columns of one kind would
    be the same geometry twice, and every static geom costs each world's collision and kinematics.
    The mix then lives in `Terrain.column_weights`: the share of worlds each column gets
    (proportion of its kind / its kind's column count), so 30/30/30/10 holds for any count.
    """

    num_levels: int = 20
    num_cols: int = 4
    proportions: tuple[tuple[str, float], ...] = (
        ("flat", 0.3), ("slope", 0.3), ("stairs", 0.3), ("planar", 0.1))
    width_range: tuple[float, float] = (1.0, 0.2)  # (easiest, hardest)
    slope_range: tuple[float, float] = (0.0, 0.3)
    step_height_range: tuple[float, float] = (0.0, 0.12)
    step_tread: float = 0.30
    tile: TileConfig = field(default_factory=TileConfig)

    def __post_init__(self) -> None:
        check_range("num_levels", self.num_levels, 1, 10_000)
        check_range("num_cols", self.num_cols, 1, 10_000)
        if int(self.num_levels) != self.num_levels or int(self.num_cols) != self.num_cols:
            raise DbhlError(f"num_levels={self.num_levels}, num_cols={self.num_cols}: "
                            "allowed: whole numbers >= 1")
        names = [k for k, _ in self.proportions]
        for k, p in self.proportions:
            check_choice("kind in proportions", k, KINDS)
            check_range(f"proportion of {k}", p, 0.0, 1.0)
        if len(set(names)) != len(names):
            raise DbhlError(f"proportions list a kind twice ({', '.join(names)}); allowed: "
                            "each kind at most once")
        total = sum(p for _, p in self.proportions)
        if abs(total - 1.0) > 1e-6:
            raise DbhlError(f"proportions sum to {total:g}; allowed: a sum of 1")
        for lo_hi, name in ((self.width_range, "width_range"),
                            (self.slope_range, "slope_range"),
                            (self.step_height_range, "step_height_range")):
            if len(lo_hi) != 2:
                raise DbhlError(f"{name}={lo_hi}; allowed: a pair (easiest, hardest)")
        for w in self.width_range:
            check_range("width_range", w, 0.0, self.tile.platform_width, low_open=True)
        for g in self.slope_range:
            check_range("slope_range", g, 0.0, 1.0)
        for h in self.step_height_range:
            check_range("step_height_range", h, 0.0, 10.0)
        check_range("step_tread", self.step_tread, 0.0, 1e3, low_open=True)

    def difficulty(self, level: int) -> float:
        """Difficulty in [0, 1] of `level` (0 = easiest row)."""
        check_range("level", level, 0, self.num_levels - 1)
        return 0.0 if self.num_levels == 1 else level / (self.num_levels - 1)
