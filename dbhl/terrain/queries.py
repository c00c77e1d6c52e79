"""Batched terrain queries in torch: surface height and signed distance to the walkway edge.

Each point looks up its tile by floor division (clamped to the grid) and is compared with that
tile's pieces and segments only: for the height, just the K pieces listed for its x bin (see
tables.py); for the edge distance, every padded segment of the tile. The Python loops run over
those few slots, never over points, so memory stays O(number of points) whatever the tile count.

Points travel as separate, contiguous x and y vectors: every elementwise op then runs on
contiguous memory (the strided columns of an (Q, 2) array cost ~2x), and a caller that already
has x and y (the task's terrain probe) needs no (Q, 2) array at all (`height_xy`,
`height_and_edge_xy`).
"""

from __future__ import annotations

import numpy as np
import torch

from dbhl.errors import DbhlError
from dbhl.terrain.tables import padded_tables
from dbhl.terrain.terrain import Terrain

_PIECE_FIELDS = 6  # x0, x1, y0, y1, z0, gx
_SEGMENT_FIELDS = 4  # xa, ya, xb, yb


def _floor_index(v: torch.Tensor, n: int) -> torch.Tensor:
    """floor(v) clamped to [0, n - 1], as int64. Truncating and then clamping is the same
    (they differ only below 0, which clamps to 0 either way) and saves a pass; clamping the
    integers, not the floats, sends NaN to a valid index too."""
    return v.long().clamp_(0, n - 1)


class TerrainQueries:
    """Height and edge distance of a Terrain at batches of (x, y) points, on any torch device."""

    def __init__(self, terrain: Terrain, device: str | torch.device = "cpu",
                 dtype: torch.dtype = torch.float32) -> None:
        tables = padded_tables(terrain, device, dtype)
        self.device, self.dtype = torch.device(device), dtype
        self.num_rows, self.num_cols = terrain.num_rows, terrain.num_cols
        self.pit_floor_z = float(terrain.pit_floor_z)
        self.grid_origin = torch.as_tensor(terrain.grid_origin, dtype=dtype, device=device)
        self.tile_size = torch.tensor(terrain.tile_size, dtype=dtype, device=device)
        self.tables = tables
        self._num_bins, self._inv_bin = tables.num_bins, 1.0 / tables.bin_size
        # Field-major tables, one column per bin / tile: a single index_select gathers every
        # field of every slot of a point as contiguous rows (candidate k: rows 6k .. 6k + 5).
        binned = tables.flat_pieces[tables.bin_pieces]  # (T * num_bins, K, 6)
        self._num_candidates = binned.shape[1]
        self._bin_fields = binned.permute(1, 2, 0).reshape(-1, binned.shape[0]).contiguous()
        self._num_segments = tables.segments.shape[1]
        self._segment_fields = tables.segments.permute(1, 2, 0).reshape(
            -1, tables.segments.shape[0]).contiguous()  # (Smax * 4, T)
        self._pieces = tables.pieces.permute(1, 2, 0).contiguous()  # (Pmax, 6, T), reference

    def _split(self, xy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Contiguous flat x and y of xy [..., 2]."""
        if xy.ndim < 1 or xy.shape[-1] != 2:
            raise DbhlError(f"xy has shape {tuple(xy.shape)}; allowed: a last dimension of 2")
        flat = xy.to(device=self.device, dtype=self.dtype).reshape(-1, 2)
        return flat[:, 0].contiguous(), flat[:, 1].contiguous()

    def _flat_xy(self, x: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if x.shape != y.shape:
            raise DbhlError(f"x has shape {tuple(x.shape)} and y {tuple(y.shape)}; "
                            "allowed: the same shape")

        def flat(v: torch.Tensor) -> torch.Tensor:
            return v.to(device=self.device, dtype=self.dtype).reshape(-1).contiguous()
        return flat(x), flat(y)

    def tile_index(self, xy: torch.Tensor) -> torch.Tensor:
        """Flat tile index row * num_cols + col of each point, clamped to the grid; shape [...]."""
        return self._rows_cols(*self._split(xy))[0].reshape(xy.shape[:-1])

    def _rows_cols(self, x: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(tile index, row) of flat points."""
        r = _floor_index((x - self.grid_origin[0]) / self.tile_size[0], self.num_rows)
        c = _floor_index((y - self.grid_origin[1]) / self.tile_size[1], self.num_cols)
        return torch.add(c, r, alpha=self.num_cols), r

    def _surface(self, x: torch.Tensor, y: torch.Tensor
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(height, on_walkway, tile index) of flat points, via the x bins."""
        tile, row = self._rows_cols(x, y)
        x_local = x - (self.grid_origin[0] + row * self.tile_size[0])
        b = _floor_index(x_local * self._inv_bin, self._num_bins)
        fields = self._bin_fields.index_select(1, torch.add(b, tile, alpha=self._num_bins))
        height = torch.full_like(x, self.pit_floor_z)
        covered = torch.zeros_like(x, dtype=torch.bool)
        for k in range(self._num_candidates):
            self._add_piece(fields[k * _PIECE_FIELDS:(k + 1) * _PIECE_FIELDS], x, y, height,
                            covered)
        return height, covered, tile

    @staticmethod
    def _add_piece(fields: torch.Tensor, x: torch.Tensor, y: torch.Tensor, height: torch.Tensor,
                   covered: torch.Tensor) -> None:
        """Raise `height` to the piece (6, Q) where it contains the point; mark `covered`."""
        x0, x1, y0, y1, z0, gx = fields
        inside = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
        z = torch.addcmul(z0, gx, x - x0)
        torch.where(inside, torch.maximum(height, z), height, out=height)
        covered |= inside

    def height_reference(self, xy: torch.Tensor) -> torch.Tensor:
        """Same as `height`, the slow way: every padded piece of the point's tile (for tests)."""
        x, y = self._split(xy)
        tile, _ = self._rows_cols(x, y)
        height = torch.full_like(x, self.pit_floor_z)
        covered = torch.zeros_like(x, dtype=torch.bool)
        for slot in self._pieces:
            self._add_piece(slot.index_select(1, tile), x, y, height, covered)
        return height.reshape(xy.shape[:-1])

    def _edge(self, x: torch.Tensor, y: torch.Tensor, tile: torch.Tensor) -> torch.Tensor:
        """Unsigned distance of flat points to their tile's outline segments."""
        fields = self._segment_fields.index_select(1, tile)  # (Smax * 4, Q)
        best = torch.full_like(x, float("inf"))
        for s in range(self._num_segments):
            xa, ya, xb, yb = fields[s * _SEGMENT_FIELDS:(s + 1) * _SEGMENT_FIELDS]
            # An axis-aligned segment is a degenerate box: per axis, the gap to its interval.
            dx = x - torch.clamp(x, xa, xb)
            dy = y - torch.clamp(y, ya, yb)
            torch.minimum(best, torch.addcmul(dx * dx, dy, dy), out=best)
        return best.sqrt()

    def height(self, xy: torch.Tensor) -> torch.Tensor:
        """Surface height at xy [..., 2] -> [...]; the pit floor's height off the walkway."""
        height, _, _ = self._surface(*self._split(xy))
        return height.reshape(xy.shape[:-1])

    def centreline_top(self, x: np.ndarray | float) -> np.ndarray:
        """The walkway's top along y = 0 (a named track's centreline) at x (array-like), as
        float64 numpy: what a fall is measured against (off the path a body ends far below)."""
        xs = torch.as_tensor(np.asarray(x, dtype=np.float64), dtype=torch.float32)
        return self.height_xy(xs, torch.zeros_like(xs)).cpu().numpy().astype(np.float64)

    def height_xy(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """`height` of points given as coordinate tensors x, y of one shape [...] -> [...]."""
        height, _, _ = self._surface(*self._flat_xy(x, y))
        return height.reshape(x.shape)

    def edge_distance(self, xy: torch.Tensor) -> torch.Tensor:
        """Signed distance to the nearest walkway edge of the point's tile, xy [..., 2] -> [...].

        Positive on the walkway (where the height is above the pit floor), negative over the pit.
        """
        return self.height_and_edge_distance(xy)[1]

    def _signed_edge(self, x: torch.Tensor, y: torch.Tensor, tile: torch.Tensor,
                     covered: torch.Tensor) -> torch.Tensor:
        dist = self._edge(x, y, tile)
        return torch.where(covered, dist, -dist)

    def height_and_edge_distance(self, xy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Both queries at once (one tile lookup, one pass over the pieces)."""
        x, y = self._split(xy)
        height, covered, tile = self._surface(x, y)
        shape = xy.shape[:-1]
        return height.reshape(shape), self._signed_edge(x, y, tile, covered).reshape(shape)

    def height_and_edge_xy(self, x: torch.Tensor, y: torch.Tensor, edge_cols: int
                           ) -> tuple[torch.Tensor, torch.Tensor]:
        """Height at every point of x, y (N, P), and the signed edge distance (N, edge_cols) of
        the first `edge_cols` points of each row only: one pass over the pieces for all."""
        if x.ndim != 2 or not 0 <= edge_cols <= x.shape[1]:
            raise DbhlError(f"x has shape {tuple(x.shape)} with edge_cols={edge_cols}; allowed: "
                            "(N, P) with 0 <= edge_cols <= P")
        height, covered, tile = self._surface(*self._flat_xy(x, y))
        n = x.shape[0]
        height, covered, tile = (v.reshape(n, -1) for v in (height, covered, tile))

        def cols(v: torch.Tensor) -> torch.Tensor:
            return v[:, :edge_cols].reshape(-1)

        x_e, y_e = (cols(v.to(device=self.device, dtype=self.dtype)) for v in (x, y))
        edge = self._signed_edge(x_e, y_e, cols(tile), cols(covered))
        return height, edge.reshape(n, edge_cols)
