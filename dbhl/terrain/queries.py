"""Batched terrain queries in torch: surface height and signed distance to the walkway edge.

Each point looks up its tile by floor division (clamped to the grid) and is compared with that
tile's pieces and segments only: for the height, just the K pieces listed for its x bin (see
tables.py); for the edge distance, every padded segment of the tile. The Python loops run over
those few slots, never over points, so memory stays O(number of points) whatever the tile count.
"""

from __future__ import annotations

import torch

from dbhl.errors import DbhlError
from dbhl.terrain.tables import padded_tables
from dbhl.terrain.terrain import Terrain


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
        # Field-major copies: one index_select gathers all fields of a piece or segment.
        self._flat_pieces = tables.flat_pieces.T.contiguous()  # (6, T*Pmax + 1)
        self._pieces = tables.pieces.permute(1, 2, 0).contiguous()  # (Pmax, 6, T)
        self._segments = tables.segments.permute(1, 2, 0).contiguous()  # (Smax, 4, T)

    def _flat(self, xy: torch.Tensor) -> torch.Tensor:
        if xy.ndim < 1 or xy.shape[-1] != 2:
            raise DbhlError(f"xy has shape {tuple(xy.shape)}; allowed: a last dimension of 2")
        return xy.to(device=self.device, dtype=self.dtype).reshape(-1, 2)

    def tile_index(self, xy: torch.Tensor) -> torch.Tensor:
        """Flat tile index row * num_cols + col of each point, clamped to the grid; shape [...]."""
        flat = self._flat(xy)
        return self._rows_cols(flat)[0].reshape(xy.shape[:-1])

    def _rows_cols(self, flat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(tile index, row) of flat (Q, 2) points."""
        rc = torch.floor((flat - self.grid_origin) / self.tile_size).long()
        r = rc[:, 0].clamp_(0, self.num_rows - 1)
        c = rc[:, 1].clamp_(0, self.num_cols - 1)
        return r * self.num_cols + c, r

    def _surface(self, flat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(height, on_walkway, tile index) of flat (Q, 2) points, via the x bins."""
        x, y = flat[:, 0], flat[:, 1]
        tile, row = self._rows_cols(flat)
        x_local = x - (self.grid_origin[0] + row * self.tile_size[0])
        b = torch.floor(x_local * self._inv_bin).long().clamp_(0, self._num_bins - 1)
        candidates = self.tables.bin_pieces.index_select(0, tile * self._num_bins + b)
        height = torch.full_like(x, self.pit_floor_z)
        covered = torch.zeros_like(x, dtype=torch.bool)
        for k in range(candidates.shape[1]):
            self._add_piece(self._flat_pieces.index_select(1, candidates[:, k]), x, y,
                            height, covered)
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
        flat = self._flat(xy)
        tile, _ = self._rows_cols(flat)
        x, y = flat[:, 0], flat[:, 1]
        height = torch.full_like(x, self.pit_floor_z)
        covered = torch.zeros_like(x, dtype=torch.bool)
        for slot in self._pieces:
            self._add_piece(slot.index_select(1, tile), x, y, height, covered)
        return height.reshape(xy.shape[:-1])

    def _edge(self, flat: torch.Tensor, tile: torch.Tensor) -> torch.Tensor:
        """Unsigned distance of flat (Q, 2) points to their tile's outline segments."""
        x, y = flat[:, 0], flat[:, 1]
        best = torch.full_like(x, float("inf"))
        for slot in self._segments:
            xa, ya, xb, yb = slot.index_select(1, tile)
            # An axis-aligned segment is a degenerate box: per axis, the gap to its interval.
            dx = x - torch.clamp(x, xa, xb)
            dy = y - torch.clamp(y, ya, yb)
            torch.minimum(best, torch.addcmul(dx * dx, dy, dy), out=best)
        return best.sqrt()

    def height(self, xy: torch.Tensor) -> torch.Tensor:
        """Surface height at xy [..., 2] -> [...]; the pit floor's height off the walkway."""
        height, _, _ = self._surface(self._flat(xy))
        return height.reshape(xy.shape[:-1])

    def edge_distance(self, xy: torch.Tensor) -> torch.Tensor:
        """Signed distance to the nearest walkway edge of the point's tile, xy [..., 2] -> [...].

        Positive on the walkway (where the height is above the pit floor), negative over the pit.
        """
        return self.height_and_edge_distance(xy)[1]

    def height_and_edge_distance(self, xy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Both queries at once (one tile lookup, one pass over the pieces)."""
        flat = self._flat(xy)
        height, covered, tile = self._surface(flat)
        dist = self._edge(flat, tile)
        signed = torch.where(covered, dist, -dist)
        shape = xy.shape[:-1]
        return height.reshape(shape), signed.reshape(shape)
