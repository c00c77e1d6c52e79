"""Geometry of a tile: collision boxes, analytic surface pieces, walkway outline segments.

Two descriptions of the same terrain, built side by side by the generators:
- boxes: what MuJoCo collides with (solid columns down to the pit floor, tilted slabs for ramps);
- pieces and segments: what batched torch queries read (height, signed distance to the edge).

A piece is an axis-aligned rectangle [x0, x1] x [y0, y1] (closed) whose height is linear in x:
z = z0 + gx * (x - x0); a row of a (P, 6) array is (x0, x1, y0, y1, z0, gx). The surface height at
(x, y) is the max over the pieces containing the point, or the pit floor's height if none does.

A segment is an axis-aligned piece of the walkway's top-view outline; a row of an (S, 4) array is
(xa, ya, xb, yb) with xa <= xb and ya <= yb.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

PIECE_COLS = 6
SEGMENT_COLS = 4


@dataclass(frozen=True)
class Box:
    """A static box geom: centre, half sizes (in its own frame), and a pitch about +y.

    pitch is the rotation angle about +y in rad; a positive pitch tips +x down, so a ramp rising
    along +x with gradient g has pitch = -atan(g). `tag` picks the colour ("platform", "path",
    "step", "slope", "ground", "pit").
    """

    center: tuple[float, float, float]
    half_size: tuple[float, float, float]
    pitch: float = 0.0
    tag: str = "path"

    def quat(self) -> tuple[float, float, float, float]:
        """MuJoCo quaternion (w, x, y, z) of the rotation about +y by `pitch`."""
        return (math.cos(0.5 * self.pitch), 0.0, math.sin(0.5 * self.pitch), 0.0)

    def corners(self) -> np.ndarray:
        """The 8 corners in world coordinates, shape (8, 3)."""
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        c, s = math.cos(self.pitch), math.sin(self.pitch)
        rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        return np.asarray(self.center) + (signs * np.asarray(self.half_size)) @ rot.T


def column(x0: float, x1: float, y0: float, y1: float, top: float, bottom: float,
           tag: str) -> Box:
    """An axis-aligned solid column over [x0, x1] x [y0, y1] from `bottom` up to `top`."""
    return Box(center=(0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (top + bottom)),
               half_size=(0.5 * (x1 - x0), 0.5 * (y1 - y0), 0.5 * (top - bottom)), tag=tag)


def slab(x0: float, x1: float, y0: float, y1: float, z0: float, gradient: float,
         thickness: float, tag: str) -> Box:
    """A tilted slab whose top face is exactly z = z0 + gradient * (x - x0) over [x0, x1].

    The slab hangs `thickness` below that plane (measured normal to it), so its lower corners
    stick out past x0 or x1 by thickness * sin(atan(gradient)); callers check that they stay
    below the neighbouring surface.
    """
    alpha = math.atan(gradient)
    half_len = 0.5 * (x1 - x0) * math.sqrt(1.0 + gradient * gradient)
    xm, zm = 0.5 * (x0 + x1), z0 + 0.5 * gradient * (x1 - x0)
    # Top face centre minus half the thickness along the face normal (-sin a, 0, cos a).
    center = (xm + 0.5 * thickness * math.sin(alpha), 0.5 * (y0 + y1),
              zm - 0.5 * thickness * math.cos(alpha))
    return Box(center=center, half_size=(half_len, 0.5 * (y1 - y0), 0.5 * thickness),
               pitch=-alpha, tag=tag)


def piece(x0: float, x1: float, y0: float, y1: float, z0: float, gx: float = 0.0) -> np.ndarray:
    """One surface piece as a (6,) row."""
    return np.array([x0, x1, y0, y1, z0, gx], dtype=np.float64)


def segment(xa: float, ya: float, xb: float, yb: float) -> np.ndarray:
    """One axis-aligned outline segment as a (4,) row, endpoints sorted."""
    return np.array([min(xa, xb), min(ya, yb), max(xa, xb), max(ya, yb)], dtype=np.float64)


def rect_outline(x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    """The four sides of a rectangle, shape (4, 4)."""
    return np.stack([segment(x0, y0, x1, y0), segment(x0, y1, x1, y1),
                     segment(x0, y0, x0, y1), segment(x1, y0, x1, y1)])


def height_np(pieces: np.ndarray, x: np.ndarray, y: np.ndarray, floor_z: float) -> np.ndarray:
    """Surface height at points (x, y) over one tile's pieces; numpy, for build-time checks."""
    x, y = np.asarray(x, dtype=np.float64)[..., None], np.asarray(y, dtype=np.float64)[..., None]
    x0, x1, y0, y1, z0, gx = (pieces[:, i] for i in range(PIECE_COLS))
    inside = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
    z = np.where(inside, z0 + gx * (x - x0), -np.inf)
    return np.maximum(z.max(axis=-1, initial=-np.inf), floor_z)


@dataclass(frozen=True, eq=False)
class TileGeometry:
    """Everything about one tile, in world coordinates.

    bounds = (x0, x1, y0, y1) of the tile; origin = the robot's spawn point (3,), facing +x.
    level and difficulty are set by the grid (level 0 and difficulty None for a single track).
    """

    boxes: tuple[Box, ...]
    pieces: np.ndarray  # (P, 6)
    segments: np.ndarray  # (S, 4)
    origin: np.ndarray  # (3,)
    kind: str
    bounds: tuple[float, float, float, float]
    params: Any = None  # SubTerrainParams or NarrowSection
    level: int = 0
    difficulty: float | None = None
