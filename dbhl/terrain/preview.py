"""A PNG preview of a terrain: top view coloured by height, and centreline height profiles.

A single track gets its top view and its profile. A grid gets the whole top view, a close-up of
the hardest row, each kind's tile profile at a few levels, and each kind's profile along its
whole column (the curriculum getting harder along x).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.collections import LineCollection, PolyCollection  # noqa: E402
from matplotlib.colors import Normalize  # noqa: E402

from dbhl.files import save_figure
from dbhl.terrain.queries import TerrainQueries  # noqa: E402
from dbhl.terrain.terrain import Terrain  # noqa: E402

SINGLE_VIEW_LENGTH = 12.0  # m of a single track drawn: the course and the platforms' starts

_PIT_COLOUR = "#2b2b30"
_BAND = 0.25  # sloped pieces are drawn as bands this long (m), each coloured by its height
_DX = 0.01  # profile sampling step (m)


def _rectangles(terrain: Terrain) -> tuple[list[np.ndarray], np.ndarray]:
    """Top-view polygons of all pieces (slopes cut into bands) and their mean heights."""
    polys, heights = [], []
    for row in terrain.tiles:
        for tile in row:
            for x0, x1, y0, y1, z0, gx in tile.pieces:
                n = 1 if gx == 0.0 else max(1, int(np.ceil((x1 - x0) / _BAND)))
                edges = np.linspace(x0, x1, n + 1)
                for a, b in zip(edges[:-1], edges[1:], strict=True):
                    polys.append(np.array([[a, y0], [b, y0], [b, y1], [a, y1]]))
                    heights.append(z0 + gx * (0.5 * (a + b) - x0))
    return polys, np.array(heights)


def _top_view(ax: Axes, terrain: Terrain, norm: Normalize,
              xlim: tuple[float, float] | None = None, edge_width: float = 0.6) -> PolyCollection:
    polys, heights = _rectangles(terrain)
    coll = PolyCollection(polys, array=heights, cmap="viridis", norm=norm, linewidths=0)
    ax.add_collection(coll)
    segs = [s.reshape(2, 2) for row in terrain.segments for s_tile in row for s in s_tile]
    ax.add_collection(LineCollection(segs, colors="white", linewidths=edge_width))
    o = terrain.origins.reshape(-1, 3)
    ax.plot(o[:, 0], o[:, 1], ">", color="red", ms=4, label="spawn (facing +x)")
    x0, x1, y0, y1 = terrain.bounds
    ax.set_xlim(*(xlim or (x0, x1)))
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_facecolor(_PIT_COLOUR)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return coll


def _profile(q: TerrainQueries, x0: float, x1: float, y: float) -> tuple[np.ndarray, np.ndarray]:
    # Stop just short of x1: x1 itself belongs to the next tile (or to the pit past the grid).
    xs = np.append(np.arange(x0, x1, _DX), x1 - 1e-6)
    xy = torch.as_tensor(np.stack([xs, np.full_like(xs, y)], axis=-1))
    return xs, q.height(xy).numpy()


def _draw_single(terrain: Terrain, q: TerrainQueries, norm: Normalize,
                 title: str) -> plt.Figure:
    fig, (ax_top, ax_side) = plt.subplots(2, 1, figsize=(12, 5.5), constrained_layout=True)
    x0, x1 = terrain.bounds[:2]
    x1 = min(x1, x0 + SINGLE_VIEW_LENGTH)  # an evaluation tile's long end platform: its start
    coll = _top_view(ax_top, terrain, norm, xlim=(x0, x1))
    fig.colorbar(coll, ax=[ax_top, ax_side], label="surface height (m)", shrink=0.6)
    ax_top.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), fontsize=8, frameon=False)
    ax_top.set_title(f"{title}: top view (white: walkway edges; dark: pit)")
    yc = terrain.origins[0, 0, 1]
    xs, zs = _profile(q, x0, x1, yc)
    ax_side.fill_between(xs, terrain.pit_floor_z, zs, color="tab:orange", alpha=0.5, lw=0)
    ax_side.plot(xs, zs, color="black", lw=1)
    ax_side.plot(*terrain.origins[0, 0, [0, 2]], ">", color="red", ms=7)
    ax_side.set_xlim(x0, x1)
    ax_side.set_xlabel("x (m)")
    ax_side.set_ylabel("z (m)")
    ax_side.set_title(f"side view along the centreline y = {yc:g}")
    ax_side.grid(alpha=0.3)
    return fig


def _representative_cols(terrain: Terrain) -> dict[str, int]:
    """The first column of each kind."""
    first: dict[str, int] = {}
    for c, kind in enumerate(terrain.kinds[0]):
        first.setdefault(str(kind), c)
    return first


def _draw_grid(terrain: Terrain, q: TerrainQueries, norm: Normalize, title: str) -> plt.Figure:
    fig = plt.figure(figsize=(18, 13), constrained_layout=True)
    gs = fig.add_gridspec(3, 2, height_ratios=[1.0, 1.3, 1.6], width_ratios=[1.0, 2.2])
    ax_all = fig.add_subplot(gs[0, :])
    coll = _top_view(ax_all, terrain, norm, edge_width=0.3)
    fig.colorbar(coll, ax=ax_all, label="surface height (m)", shrink=0.9, pad=0.01)
    ax_all.set_title(f"{title}: top view, rows = levels along x, columns = kinds along y")
    L, W = terrain.tile_size
    last = terrain.num_rows - 1
    x_last = terrain.tiles[last][0].bounds[0]
    ax_zoom = fig.add_subplot(gs[1, 0])
    _top_view(ax_zoom, terrain, norm, xlim=(x_last, x_last + L))
    for c, kind in enumerate(terrain.kinds[last]):
        ax_zoom.text(x_last + 0.1, terrain.grid_origin[1] + (c + 0.9) * W, str(kind),
                     color="white", fontsize=7, va="top")
    ax_zoom.set_title(f"close-up of the hardest row (level {last})")

    cols = _representative_cols(terrain)
    levels = sorted({0, terrain.num_rows // 2, last})
    styles = (":", "--", "-")[-len(levels):]  # the hardest level is drawn solid
    ax_tile = fig.add_subplot(gs[1, 1])
    for (kind, c), colour in zip(cols.items(), plt.cm.tab10.colors, strict=False):
        for j, r in enumerate(levels):
            t = terrain.tiles[r][c]
            xs, zs = _profile(q, t.bounds[0], t.bounds[1], t.origin[1])
            ax_tile.plot(xs - t.bounds[0], zs, color=colour, lw=1.2, ls=styles[j],
                         label=f"{kind}, level {r}")
    ax_tile.set_xlabel("x within the tile (m)")
    ax_tile.set_ylabel("z (m)")
    ax_tile.set_title("centreline profiles of one tile per kind")
    ax_tile.legend(fontsize=7, ncol=2)
    ax_tile.grid(alpha=0.3)

    sub = gs[2, :].subgridspec(len(cols), 1, hspace=0.05)
    x0, x1 = terrain.bounds[:2]
    for i, (kind, c) in enumerate(cols.items()):
        ax = fig.add_subplot(sub[i])
        xs, zs = _profile(q, x0, x1, terrain.tiles[0][c].origin[1])
        ax.fill_between(xs, terrain.pit_floor_z, zs, color="tab:orange", alpha=0.5, lw=0)
        ax.plot(xs, zs, color="black", lw=0.6)
        ax.set_xlim(x0, x1)
        ax.set_ylabel(f"{kind}\nz (m)", fontsize=8)
        ax.grid(alpha=0.3)
        if i == 0:
            ax.set_title(f"centreline profile along each kind's first column (level 0 at "
                         f"x = {x0:g} to level {last} at x = {x1:g})")
        if i < len(cols) - 1:
            ax.tick_params(labelbottom=False)
        else:
            ax.set_xlabel("x (m)")
    return fig


def draw_preview(terrain: Terrain, out_png: str | Path, title: str | None = None) -> Path:
    """Draw `terrain` to `out_png` (a single track or a whole grid); returns the path."""
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    q = TerrainQueries(terrain, dtype=torch.float64)
    tops = np.concatenate([t.pieces[:, 4] for row in terrain.tiles for t in row] +
                          [t.pieces[:, 4] + t.pieces[:, 5] * (t.pieces[:, 1] - t.pieces[:, 0])
                           for row in terrain.tiles for t in row])
    norm = Normalize(vmin=min(0.0, float(tops.min())), vmax=max(0.1, float(tops.max())))
    single = terrain.num_rows * terrain.num_cols == 1
    name = title or ("terrain" if single else "curriculum grid")
    fig = (_draw_single if single else _draw_grid)(terrain, q, norm, name)
    return save_figure(fig, out)
