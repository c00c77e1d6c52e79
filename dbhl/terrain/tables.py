"""Per-tile torch tables for batched queries: padded pieces and segments, and x-binned pieces.

Tile index t = row * num_cols + col.
- Padded tables: pieces (T, Pmax, 6) and segments (T, Smax, 4) with validity masks. Padding rows
  are inert, so the queries need no mask: a padded piece is an empty rectangle (x0 > x1) and a
  padded segment sits at infinity (distance inf).
- Binned pieces: each tile's x range is cut into bins of BIN_SIZE, and each bin lists the (at
  most K) pieces whose x interval touches it. A height query then tests K candidates per point
  instead of all Pmax pieces of the tile (K = 2 against Pmax = 28 on the default grid), with the
  same exact containment tests, so the answer is the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from dbhl.terrain.geometry import SEGMENT_COLS
from dbhl.terrain.terrain import Terrain

BIN_SIZE = 0.05
"""Bin length (m) along x for the piece lookup; only speed depends on it."""
_BIN_TOL = 1e-4  # a piece also goes into bins it misses by less than this (float32 rounding)

_EMPTY_PIECE = np.array([1.0, -1.0, 1.0, -1.0, 0.0, 0.0])
_FAR_SEGMENT = np.full(SEGMENT_COLS, np.inf)


@dataclass(frozen=True)
class TerrainTables:
    """pieces (T, Pmax, 6) with piece_mask (T, Pmax); segments (T, Smax, 4) with segment_mask.

    bin_pieces: (T * num_bins, K) rows of `pieces.reshape(-1, 6)`, or T * Pmax for none; the
    index one past the end points at an extra empty piece appended to flat_pieces (T*Pmax+1, 6).
    """

    pieces: torch.Tensor
    piece_mask: torch.Tensor
    segments: torch.Tensor
    segment_mask: torch.Tensor
    flat_pieces: torch.Tensor
    bin_pieces: torch.Tensor
    num_bins: int
    bin_size: float


def _pad(arrays: list[np.ndarray], filler: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = max(1, max(len(a) for a in arrays))
    out = np.tile(filler, (len(arrays), n, 1))
    mask = np.zeros((len(arrays), n), dtype=bool)
    for i, a in enumerate(arrays):
        out[i, : len(a)] = a
        mask[i, : len(a)] = True
    return out, mask


def _bins(pieces: np.ndarray, mask: np.ndarray, tile_x0: np.ndarray, tile_length: float,
          bin_size: float) -> tuple[np.ndarray, int]:
    """(T * num_bins, K) flat piece indices per bin; the empty piece's index pads."""
    num_tiles, pmax = mask.shape
    num_bins = max(1, math.ceil(tile_length / bin_size - 1e-9))
    lists: list[list[int]] = [[] for _ in range(num_tiles * num_bins)]
    for t in range(num_tiles):
        for p in np.flatnonzero(mask[t]):
            x0, x1 = pieces[t, p, 0] - tile_x0[t], pieces[t, p, 1] - tile_x0[t]
            b0 = max(0, math.floor((x0 - _BIN_TOL) / bin_size))
            b1 = min(num_bins - 1, math.floor((x1 + _BIN_TOL) / bin_size))
            for b in range(b0, b1 + 1):
                lists[t * num_bins + b].append(t * pmax + p)
    k = max(1, max(len(c) for c in lists))
    out = np.full((len(lists), k), num_tiles * pmax, dtype=np.int64)
    for i, c in enumerate(lists):
        out[i, : len(c)] = c
    return out, num_bins


def padded_tables(terrain: Terrain, device: str | torch.device = "cpu",
                  dtype: torch.dtype = torch.float32, bin_size: float = BIN_SIZE) -> TerrainTables:
    """The terrain's pieces and (seam-free) segments as padded and binned tables on `device`."""
    tiles = [t for row in terrain.tiles for t in row]
    pieces, pmask = _pad([t.pieces for t in tiles], _EMPTY_PIECE)
    segs, smask = _pad([s for row in terrain.segments for s in row], _FAR_SEGMENT)
    tile_x0 = np.array([t.bounds[0] for t in tiles])
    bins, num_bins = _bins(pieces, pmask, tile_x0, terrain.tile_size[0], bin_size)
    flat = np.concatenate([pieces.reshape(-1, pieces.shape[-1]), _EMPTY_PIECE[None]])

    def as_t(a: np.ndarray, dt: torch.dtype | None = dtype) -> torch.Tensor:
        return torch.as_tensor(a, dtype=dt, device=device)

    return TerrainTables(
        pieces=as_t(pieces), piece_mask=as_t(pmask, torch.bool),
        segments=as_t(segs), segment_mask=as_t(smask, torch.bool),
        flat_pieces=as_t(flat), bin_pieces=as_t(bins, torch.long), num_bins=num_bins,
        bin_size=bin_size)
