"""Named evaluation tracks, each a single tile whose spawn point is the world origin.

flat/slope/stairs at the paper's hard setting (gradient 0.2; steps 0.08 high, 0.30 deep) and
widths 0.25/0.30/0.35 m, 8 m of narrow section; and `realworld`, a 0.25 m wide course of a ramp,
a bridge, stairs down and a flat run. Each ends in a long platform (EVAL_TILE): a policy that
crosses the course keeps walking on solid ground, so a fall is never the tile's end.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from functools import partial

from dbhl.errors import check_choice
from dbhl.terrain.config import SubTerrainParams, TileConfig
from dbhl.terrain.narrow import Flat, NarrowSection, Ramp, Stairs
from dbhl.terrain.terrain import Terrain, make_single

TRACK_WIDTHS: tuple[float, ...] = (0.25, 0.30, 0.35)
HARD_SLOPE = 0.2
HARD_STEP_HEIGHT = 0.08
HARD_STEP_TREAD = 0.30
NARROW_LENGTH = 8.0
# The training grid's tile with its end platform 30 m longer (10 -> 40 m of tile, more than 25 s
# at 1.2 m/s from the spawn). With the 1 m end platform a policy walking 0.5 m/s for 20 s
# stepped off the tile's end into the pit, and the evaluation counted a fall.
_TRAIN_TILE = TileConfig()
EVAL_TILE = replace(_TRAIN_TILE, tile_length=_TRAIN_TILE.tile_length + 30.0,
                    end_platform_length=_TRAIN_TILE.end_platform_length + 30.0)

REALWORLD = NarrowSection(
    width=0.25,
    parts=(
        Ramp(1.6, 0.2),  # up to 0.32 m
        Flat(1.6),  # the bridge, at 0.32 m
        Stairs(4, rise=0.08, tread=0.40, direction="down"),  # back to z = 0
        Flat(NARROW_LENGTH - 3 * 1.6),  # the rest of the 8 m
    ),
    name="realworld",
)


def narrow_track(kind: str, width: float, *, slope: float = HARD_SLOPE,
                 step_height: float = HARD_STEP_HEIGHT) -> Terrain:
    """One tile of `kind` at `width`: 8 m of narrow path; `slope` applies to a slope, `step_height`
    to stairs (0.30 m treads). The named tracks are these at the paper's hard setting."""
    return make_single(SubTerrainParams(
        kind=kind, width=width, slope=slope if kind == "slope" else 0.0,
        step_height=step_height if kind == "stairs" else 0.0, step_tread=HARD_STEP_TREAD,
        narrow_length=NARROW_LENGTH), EVAL_TILE)


TRACKS: dict[str, Callable[[], Terrain]] = {
    f"{kind}_{width:.2f}": partial(narrow_track, kind, width)
    for kind in ("flat", "slope", "stairs") for width in TRACK_WIDTHS
}
TRACKS["realworld"] = partial(make_single, REALWORLD, EVAL_TILE)


def track_names() -> list[str]:
    """All track names, in registry order."""
    return list(TRACKS)


def make_track(name: str) -> Terrain:
    """Build the named track (see `track_names`)."""
    return TRACKS[check_choice("track", name, track_names())]()
