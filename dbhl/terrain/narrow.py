"""A narrow section as a list of parts (flat, ramp, stairs), built into boxes and pieces.

The flat, slope and stairs sub-terrains and the named tracks (e.g. `realworld`) all describe their
narrow section this way; parts are laid end to end along +x, each starting at the height where
the previous one ended.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbhl.errors import DbhlError, check_choice, check_range
from dbhl.terrain.geometry import Box, column, piece, slab

SLAB_THICKNESS = 0.2
"""Thickness (normal to the surface) of a ramp's tilted slab: thick enough to be solid to the
contact solver, thin enough that its corners poke only ~6 cm past the ramp at gradient 0.3."""


@dataclass(frozen=True)
class Flat:
    """A level stretch of path at the current height."""

    length: float

    def __post_init__(self) -> None:
        check_range("flat length", self.length, 0.0, 1e3, low_open=True)


@dataclass(frozen=True)
class Ramp:
    """A straight ramp; gradient is signed rise over run (negative goes down)."""

    length: float
    gradient: float

    def __post_init__(self) -> None:
        check_range("ramp length", self.length, 0.0, 1e3, low_open=True)
        # Past |gradient| = 1 a slab's end face would rise above a mirrored neighbour ramp.
        check_range("ramp gradient", self.gradient, -1.0, 1.0)


@dataclass(frozen=True)
class Stairs:
    """num_steps steps; each step changes the height by `rise` at its start, then a tread.

    So "up" from z gives treads at z + rise, ..., z + n * rise, and "down" gives treads at
    z - rise, ..., z - n * rise: the first riser is at the part's start.
    """

    num_steps: int
    rise: float
    tread: float
    direction: str = "up"

    def __post_init__(self) -> None:
        check_range("num_steps", self.num_steps, 1, 10_000)
        if int(self.num_steps) != self.num_steps:
            raise DbhlError(f"num_steps={self.num_steps}; allowed: a whole number >= 1")
        check_range("step rise", self.rise, 0.0, 10.0)
        check_range("step tread", self.tread, 0.0, 1e3, low_open=True)
        check_choice("stairs direction", self.direction, ("up", "down"))

    @property
    def length(self) -> float:
        return self.num_steps * self.tread


NarrowPart = Flat | Ramp | Stairs


@dataclass(frozen=True)
class NarrowSection:
    """A narrow path of constant `width` made of `parts`; `name` labels the tile's kind."""

    width: float
    parts: tuple[NarrowPart, ...]
    name: str = "custom"

    def __post_init__(self) -> None:
        check_range("width", self.width, 0.0, 1e3, low_open=True)
        if not self.parts:
            raise DbhlError("parts is empty; allowed: at least one Flat, Ramp or Stairs")

    @property
    def length(self) -> float:
        return float(sum(p.length for p in self.parts))


def build_narrow(section: NarrowSection, x_start: float, y_centre: float,
                 floor_z: float) -> tuple[list[Box], list[np.ndarray], float]:
    """Boxes and pieces of `section` starting at (x_start, z = 0); returns them and the end x.

    Flat stretches and treads are solid columns down to the pit floor; ramps are tilted slabs.
    """
    y0, y1 = y_centre - 0.5 * section.width, y_centre + 0.5 * section.width
    boxes: list[Box] = []
    pieces: list[np.ndarray] = []
    x, z = x_start, 0.0

    def level(length: float, top: float, tag: str) -> None:
        if top <= floor_z:
            raise DbhlError(f"narrow section reaches z={top:g} at x={x:g}; allowed: above the "
                            f"pit floor z={floor_z:g}")
        boxes.append(column(x, x + length, y0, y1, top, floor_z, tag))
        pieces.append(piece(x, x + length, y0, y1, top))

    for part in section.parts:
        if isinstance(part, Flat):
            level(part.length, z, "path")
            x += part.length
        elif isinstance(part, Ramp):
            z_end = z + part.gradient * part.length
            if min(z, z_end) - SLAB_THICKNESS <= floor_z:
                raise DbhlError(f"ramp at x={x:g} goes down to z={z_end:g}; allowed: a slab "
                                f"top above z={floor_z + SLAB_THICKNESS:g}")
            boxes.append(slab(x, x + part.length, y0, y1, z, part.gradient, SLAB_THICKNESS,
                              "slope"))
            pieces.append(piece(x, x + part.length, y0, y1, z, part.gradient))
            x, z = x + part.length, z_end
        else:
            sign = 1.0 if part.direction == "up" else -1.0
            for _ in range(int(part.num_steps)):
                z += sign * part.rise
                level(part.tread, z, "step")
                x += part.tread
    return boxes, pieces, x
