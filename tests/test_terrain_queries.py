"""Batched height / edge-distance queries against MuJoCo ray casts and hand computations."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from dbhl.errors import DbhlError
from dbhl.terrain import TerrainQueries, make_grid, make_track, terrain_only_model

AMBIGUOUS = 2e-3  # m; see _near_piece_boundary


@pytest.fixture(scope="module")
def grid():
    return make_grid()


@pytest.fixture(scope="module")
def grid_queries(grid):
    return TerrainQueries(grid)  # float32, as the RL task will use it


def _ray_heights(terrain, xy: np.ndarray) -> np.ndarray:
    """Height of the first surface hit by a ray cast straight down from z = 10."""
    model = terrain_only_model(terrain)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geom = np.zeros(1, np.int32)
    down = np.array([0.0, 0.0, -1.0])
    out = np.empty(len(xy))
    for i, (x, y) in enumerate(xy):
        out[i] = 10.0 - mujoco.mj_ray(model, data, np.array([x, y, 10.0]), down, None, 1, -1,
                                      geom)
    return out


def _near_piece_boundary(terrain, xy: np.ndarray) -> np.ndarray:
    """Points within AMBIGUOUS of a piece's side: at a riser or a path edge, a ray that grazes
    the wall and the analytic max over closed pieces may pick different sides, so skip them."""
    pieces = np.concatenate([t.pieces for row in terrain.tiles for t in row])
    x, y = xy[:, :1], xy[:, 1:]
    x0, x1, y0, y1 = (pieces[None, :, i] for i in range(4))
    in_y = (y > y0 - AMBIGUOUS) & (y < y1 + AMBIGUOUS)
    in_x = (x > x0 - AMBIGUOUS) & (x < x1 + AMBIGUOUS)
    near_x = (np.minimum(np.abs(x - x0), np.abs(x - x1)) < AMBIGUOUS) & in_y
    near_y = (np.minimum(np.abs(y - y0), np.abs(y - y1)) < AMBIGUOUS) & in_x
    return (near_x | near_y).any(axis=1)


def _strip_points(terrain, per_tile: int, rng, inside: bool = True) -> tuple[np.ndarray, ...]:
    """Random points on (or just beside) each dumbbell tile's narrow section, mid-section in x.

    Returns xy (N, 2), the tile's centreline y and its path width for each point.
    """
    xy, yc, width = [], [], []
    for row in terrain.tiles:
        for t in row:
            if t.kind == "planar":
                continue
            x0 = t.bounds[0]
            w = t.params.width
            x = rng.uniform(x0 + 2.0, x0 + 8.0, per_tile)  # 1 m clear of both platforms
            off = rng.uniform(-0.5 * w, 0.5 * w, per_tile) if inside else \
                rng.choice([-1, 1], per_tile) * rng.uniform(0.5 * w, 0.5 * w + 0.5, per_tile)
            xy.append(np.stack([x, t.origin[1] + off], -1))
            yc.append(np.full(per_tile, t.origin[1]))
            width.append(np.full(per_tile, w))
    return np.concatenate(xy), np.concatenate(yc), np.concatenate(width)


# ---------------------------------------------------------------- heights vs MuJoCo


def test_heights_match_ray_casts_on_grid(grid, grid_queries):
    rng = np.random.default_rng(0)
    x0, x1, y0, y1 = grid.bounds
    uniform = np.stack([rng.uniform(x0, x1, 2000), rng.uniform(y0, y1, 2000)], -1)
    on_path, _, _ = _strip_points(grid, 30, rng)  # every kind and level, slopes and stairs
    xy = np.concatenate([uniform, on_path])
    keep = ~_near_piece_boundary(grid, xy)
    assert keep.sum() > 3000
    xy = xy[keep]
    ray = _ray_heights(grid, xy)
    ours = grid_queries.height(torch.as_tensor(xy, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(ours, ray, atol=1e-3)
    assert (ray > grid.pit_floor_z + 0.5).sum() > 500  # plenty of hits high on slopes/stairs


def test_heights_match_ray_casts_on_realworld():
    track = make_track("realworld")
    rng = np.random.default_rng(1)
    x0, x1, y0, y1 = track.bounds
    xy = np.stack([rng.uniform(x0, x1, 3000), rng.uniform(-0.2, 0.2, 3000)], -1)
    xy = xy[~_near_piece_boundary(track, xy)]
    ours = TerrainQueries(track).height(torch.as_tensor(xy, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(ours, _ray_heights(track, xy), atol=1e-3)


def test_binned_height_equals_exhaustive(grid, grid_queries):
    rng = np.random.default_rng(2)
    x0, x1, y0, y1 = grid.bounds
    xy = torch.as_tensor(np.stack([rng.uniform(x0 - 5, x1 + 5, 200_000),
                                   rng.uniform(y0 - 2, y1 + 2, 200_000)], -1))
    torch.testing.assert_close(grid_queries.height(xy), grid_queries.height_reference(xy),
                               rtol=0, atol=0)


def test_coordinate_queries_equal_the_xy_ones(grid, grid_queries):
    """height_xy / height_and_edge_xy (separate x and y, the task's probe) give exactly what
    height / height_and_edge_distance give for the same points, NaN and far points included."""
    rng = np.random.default_rng(5)
    x0, x1, y0, y1 = grid.bounds
    xy = torch.as_tensor(np.stack([rng.uniform(x0 - 5, x1 + 5, (300, 40)),
                                   rng.uniform(y0 - 2, y1 + 2, (300, 40))], -1),
                         dtype=torch.float32)
    xy[0, :3] = torch.tensor([[float("nan"), 0.0], [0.0, float("nan")], [1e12, -1e12]])
    x, y = xy[..., 0], xy[..., 1]
    height, edge = grid_queries.height_and_edge_distance(xy)
    h, e = grid_queries.height_and_edge_xy(x, y, edge_cols=7)
    assert torch.equal(h, height) and torch.equal(grid_queries.height_xy(x, y), height)
    torch.testing.assert_close(e, edge[:, :7], rtol=0, atol=0, equal_nan=True)
    with pytest.raises(DbhlError, match="edge_cols"):
        grid_queries.height_and_edge_xy(x, y, edge_cols=41)
    with pytest.raises(DbhlError, match="same shape"):
        grid_queries.height_xy(x, y[:, :3])


def test_outside_the_grid_is_pit_floor(grid, grid_queries):
    far = torch.tensor([[-150.0, 0.0], [150.0, 0.0], [0.0, -30.0], [0.0, 30.0]])
    assert (grid_queries.height(far) == grid.pit_floor_z).all()
    assert (grid_queries.edge_distance(far) < 0).all()


# ---------------------------------------------------------------- edge distance


def test_edge_distance_on_the_path(grid, grid_queries):
    rng = np.random.default_rng(3)
    xy, yc, w = _strip_points(grid, 20, rng)
    ed = grid_queries.edge_distance(torch.as_tensor(xy, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(ed, 0.5 * w - np.abs(xy[:, 1] - yc), atol=1e-5)


def test_edge_distance_beside_the_path(grid, grid_queries):
    rng = np.random.default_rng(4)
    xy, yc, w = _strip_points(grid, 20, rng, inside=False)
    ed = grid_queries.edge_distance(torch.as_tensor(xy, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(ed, -(np.abs(xy[:, 1] - yc) - 0.5 * w), atol=1e-5)


def _polygon_signed_distance(poly: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Signed distance to a closed polygon (positive inside), by general point-segment distance
    and even-odd ray crossing: independent of the terrain's pieces and axis-aligned segments."""
    a, b = poly, np.roll(poly, -1, axis=0)
    p = xy[:, None, :]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / (ab * ab).sum(-1), 0.0, 1.0)
    dist = np.linalg.norm(p - (a + t[..., None] * ab), axis=-1).min(axis=1)
    ya, yb = a[:, 1], b[:, 1]
    crosses = (ya > p[..., 1]) != (yb > p[..., 1])
    x_at = a[:, 0] + (p[..., 1] - ya) / np.where(yb == ya, 1.0, yb - ya) * ab[:, 0]
    inside = (crosses & (p[..., 0] < x_at)).sum(axis=1) % 2 == 1
    return np.where(inside, dist, -dist)


@pytest.mark.parametrize("name,half_w", [("flat_0.30", 0.15), ("realworld", 0.125)])
def test_edge_distance_matches_polygon(name, half_w):
    track = make_track(name)
    # The dumbbell outline written out by hand: platforms 1.6 wide on x in [-0.5, 0.5] and
    # [8.5, 39.5] (the evaluation tile's long end platform), the path between them.
    poly = np.array([(-0.5, -0.8), (0.5, -0.8), (0.5, -half_w), (8.5, -half_w), (8.5, -0.8),
                     (39.5, -0.8), (39.5, 0.8), (8.5, 0.8), (8.5, half_w), (0.5, half_w),
                     (0.5, 0.8), (-0.5, 0.8)])
    rng = np.random.default_rng(5)
    xy = np.stack([rng.uniform(-1.0, 40.0, 20_000), rng.uniform(-1.2, 1.2, 20_000)], -1)
    xy = np.concatenate([xy, np.stack([rng.uniform(-0.5, 9.5, 5000),
                                       rng.uniform(-0.3, 0.3, 5000)], -1)])
    ed = TerrainQueries(track, dtype=torch.float64).edge_distance(torch.as_tensor(xy)).numpy()
    np.testing.assert_allclose(ed, _polygon_signed_distance(poly, xy), atol=1e-9)


def test_edge_distance_sign_is_walkway(grid, grid_queries):
    rng = np.random.default_rng(6)
    x0, x1, y0, y1 = grid.bounds
    xy = torch.as_tensor(np.stack([rng.uniform(x0, x1, 300_000), rng.uniform(y0, y1, 300_000)],
                                  -1), dtype=torch.float32)
    h, ed = grid_queries.height_and_edge_distance(xy)
    clear = ed.abs() > 1e-4
    assert torch.equal((ed > 0)[clear], (h > grid.pit_floor_z)[clear])
    torch.testing.assert_close(grid_queries.edge_distance(xy), ed)


def test_no_edge_where_rows_meet(grid, grid_queries):
    """The end platform runs on into the next row's start platform: no edge across x = seam."""
    t0, t1 = grid.tile(3, 1), grid.tile(4, 1)
    seam, yc = t0.bounds[1], t0.origin[1]
    xy = torch.tensor([[seam - 0.01, yc], [seam + 0.01, yc], [seam - 0.01, yc + 0.7]])
    ed = grid_queries.edge_distance(xy)
    torch.testing.assert_close(ed, torch.tensor([0.8, 0.8, 0.1]), atol=1e-5, rtol=0)
    assert t1.origin[0] > seam
    # The grid's far ends keep their back edges.
    first = grid.tile(0, 1)
    xy0 = torch.tensor([[first.bounds[0] + 0.05, first.origin[1]]])
    torch.testing.assert_close(grid_queries.edge_distance(xy0), torch.tensor([0.05]),
                               atol=1e-5, rtol=0)


# ---------------------------------------------------------------- shapes and inputs


def test_shapes_and_large_batch(grid_queries):
    xy = torch.zeros(4096, 187, 2)
    xy[..., 0] = torch.linspace(-100, 100, 187)
    h, ed = grid_queries.height_and_edge_distance(xy)
    assert h.shape == ed.shape == (4096, 187) and h.dtype == torch.float32
    assert grid_queries.height(torch.zeros(2)).shape == ()
    assert grid_queries.height(torch.zeros(3, 4, 5, 2, dtype=torch.float64)).shape == (3, 4, 5)


@pytest.mark.parametrize("shape", [(10, 3), (2,) * 0, (5, 1)])
def test_wrong_last_dim(grid_queries, shape):
    with pytest.raises(DbhlError, match="xy"):
        grid_queries.height(torch.zeros(shape))
    with pytest.raises(DbhlError, match="last dimension of 2"):
        grid_queries.edge_distance(torch.zeros(shape))
