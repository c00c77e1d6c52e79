"""The dumbbell tile: start platform, narrow section, end platform, over the pit.

Top view (tile-local x right, y up), platforms platform_width wide and the path `width` wide,
both centred on y = tile_width / 2:

    +-------+                          +-------+
    | start +--------------------------+  end  |
    |       |      narrow section      |       |
    |       +--------------------------+       |
    +-------+                          +-------+
    0      Ls                     Ls + narrow   L

The end platform fills whatever the narrow section leaves, so the tile always ends at x = L
with a platform at z = 0 that meets the next row's start platform.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dbhl.errors import DbhlError
from dbhl.terrain.config import TileConfig
from dbhl.terrain.geometry import Box, TileGeometry, column, height_np, piece, segment
from dbhl.terrain.narrow import NarrowSection, build_narrow

_TOL = 1e-9


def dumbbell_tile(section: NarrowSection, tile: TileConfig, tile_origin_xy: tuple[float, float],
                  kind: str, params: Any = None) -> TileGeometry:
    """Build one dumbbell tile whose lower-left corner is at `tile_origin_xy`."""
    if section.width > tile.platform_width:
        raise DbhlError(f"width={section.width} is wider than the tile's platforms; allowed: "
                        f"(0, {tile.platform_width}]")
    if section.length > tile.max_narrow_length + _TOL:
        raise DbhlError(f"narrow section length={section.length:g} does not fit the tile; "
                        f"allowed: (0, {tile.max_narrow_length:g}]")
    ox, oy = float(tile_origin_xy[0]), float(tile_origin_xy[1])
    floor_z = -tile.pit_depth
    yc = oy + tile.centre_y
    p0, p1 = yc - 0.5 * tile.platform_width, yc + 0.5 * tile.platform_width
    xs = ox + tile.narrow_start
    x_end = ox + tile.tile_length

    boxes, pieces, xe = build_narrow(section, xs, yc, floor_z)
    boxes = [column(ox, xs, p0, p1, 0.0, floor_z, "platform"), *boxes,
             column(xe, x_end, p0, p1, 0.0, floor_z, "platform")]
    pieces = [piece(ox, xs, p0, p1, 0.0), *pieces, piece(xe, x_end, p0, p1, 0.0)]
    pieces_arr = np.stack(pieces)
    _check_slabs_below_surface(boxes, pieces_arr, floor_z)

    sx, sy, sz = tile.spawn_local
    return TileGeometry(
        boxes=tuple(boxes), pieces=pieces_arr,
        segments=_outline(ox, xs, xe, x_end, p0, p1, yc, 0.5 * section.width),
        origin=np.array([ox + sx, oy + sy, sz]), kind=kind,
        bounds=(ox, x_end, oy, oy + tile.tile_width), params=params)


def _outline(x0: float, xs: float, xe: float, x1: float, p0: float, p1: float, yc: float,
             half_w: float) -> np.ndarray:
    """The dumbbell's top-view outline as axis-aligned segments (zero-length ones dropped)."""
    s0, s1 = yc - half_w, yc + half_w
    segs = [
        segment(x0, p0, x0, p1), segment(x1, p0, x1, p1),  # back edges
        segment(x0, p0, xs, p0), segment(x0, p1, xs, p1),  # start platform sides
        segment(xe, p0, x1, p0), segment(xe, p1, x1, p1),  # end platform sides
        segment(xs, p0, xs, s0), segment(xs, s1, xs, p1),  # start platform inner edge
        segment(xe, p0, xe, s0), segment(xe, s1, xe, p1),  # end platform inner edge
        segment(xs, s0, xe, s0), segment(xs, s1, xe, s1),  # the path's lateral edges
    ]
    return np.stack([s for s in segs if (s[2] - s[0]) + (s[3] - s[1]) > _TOL])


def _check_slabs_below_surface(boxes: list[Box], pieces: np.ndarray, floor_z: float) -> None:
    """A tilted slab's end faces poke past its ramp; they must stay under the neighbours.

    Samples each end face (the segment from a top edge down to the bottom edge, in the x-z plane
    through the slab's centre) and compares it with the analytic surface there.
    """
    t = np.linspace(1.0 / 32, 1.0, 32)[:, None]
    for box in boxes:
        if box.pitch == 0.0:
            continue
        c, s = np.cos(box.pitch), np.sin(box.pitch)
        u, n = np.array([c, 0.0, -s]), np.array([s, 0.0, c])  # the slab's local x and z
        hx, _, hz = box.half_size
        for sign in (-1.0, 1.0):
            top = np.asarray(box.center) + sign * hx * u + hz * n
            face = top + t * (-2.0 * hz * n)
            surf = height_np(pieces, face[:, 0], face[:, 1], floor_z)
            if np.any(face[:, 2] > surf + 1e-9):
                raise DbhlError(f"the ramp slab ending at x={top[0]:.3f} would stick out above "
                                "the next part; allowed: a ramp next to a flat, a ramp, or "
                                "stairs that do not drop right at its end")
