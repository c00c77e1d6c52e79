"""Drop outline segments on seams where two tiles' walkways meet (no drop there).

Neighbouring rows of a column meet platform to platform (both at z = 0, same width), and two
planar tiles meet ground to ground; the back edges each tile's own outline has there are not
edges a foot can fall off. A segment on a tile's border loses the part that the neighbour's
outline also has on the same line. Every generator here is at z = 0 along the tile border, so
equal lines mean equal heights.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dbhl.terrain.geometry import TileGeometry

_TOL = 1e-9


def remove_seams(tiles: Sequence[Sequence[TileGeometry]]) -> list[list[np.ndarray]]:
    """Per tile (rows x cols), its outline segments minus those shared with a neighbour."""
    rows, cols = len(tiles), len(tiles[0])
    out: list[list[np.ndarray]] = []
    for r in range(rows):
        out.append([])
        for c in range(cols):
            tile = tiles[r][c]
            x0, x1, y0, y1 = tile.bounds
            # (axis the line is fixed in, its coordinate, neighbour) for the four borders.
            borders = [(0, x0, (r - 1, c)), (0, x1, (r + 1, c)),
                       (1, y0, (r, c - 1)), (1, y1, (r, c + 1))]
            kept: list[np.ndarray] = []
            for seg in tile.segments:
                pieces = [seg]
                for axis, line, (nr, nc) in borders:
                    if not (0 <= nr < rows and 0 <= nc < cols):
                        continue
                    cuts = _on_line(tiles[nr][nc].segments, axis, line)
                    pieces = [q for p in pieces for q in _subtract(p, axis, line, cuts)]
                kept.extend(pieces)
            out[r].append(np.stack(kept) if kept else np.zeros((0, 4)))
    return out


def _on_line(segments: np.ndarray, axis: int, line: float) -> list[tuple[float, float]]:
    """Intervals (along the line) of the segments that lie on x = line (axis 0) or y = line."""
    a, b = (0, 2) if axis == 0 else (1, 3)
    lo, hi = (1, 3) if axis == 0 else (0, 2)
    on = (np.abs(segments[:, a] - line) < _TOL) & (np.abs(segments[:, b] - line) < _TOL)
    return [(float(s[lo]), float(s[hi])) for s in segments[on]]


def _subtract(seg: np.ndarray, axis: int, line: float,
              cuts: list[tuple[float, float]]) -> list[np.ndarray]:
    """`seg` minus the intervals `cuts` on the same line; `seg` unchanged if it is not on it."""
    a, b = (0, 2) if axis == 0 else (1, 3)
    if not cuts or abs(seg[a] - line) > _TOL or abs(seg[b] - line) > _TOL:
        return [seg]
    lo, hi = (1, 3) if axis == 0 else (0, 2)
    spans = [(float(seg[lo]), float(seg[hi]))]
    for c0, c1 in cuts:
        spans = [s for p, q in spans
                 for s in ((p, min(q, c0)), (max(p, c1), q)) if s[1] - s[0] > _TOL]
    result = []
    for p, q in spans:
        new = seg.copy()
        new[lo], new[hi] = p, q
        result.append(new)
    return result
