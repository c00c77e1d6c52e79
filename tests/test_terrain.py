"""Terrain construction: curriculum grid, tracks, geometry invariants, MuJoCo export, preview."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch

from dbhl.errors import DbhlError
from dbhl.terrain import (
    Flat,
    GridConfig,
    NarrowSection,
    Ramp,
    Stairs,
    SubTerrainParams,
    TerrainQueries,
    TileConfig,
    add_terrain,
    column_kinds,
    draw_preview,
    make_grid,
    make_params,
    make_single,
    make_track,
    terrain_only_model,
    track_names,
)
from dbhl.terrain.subterrains import stairs_parts


@pytest.fixture(scope="module")
def grid():
    return make_grid()


def _profile(terrain, y=0.0, dx=1e-3):
    """Centreline heights over the tile at 1 mm spacing (float64 queries)."""
    x0, x1 = terrain.bounds[:2]
    xs = np.arange(x0, x1 - 1e-6, dx)
    q = TerrainQueries(terrain, dtype=torch.float64)
    zs = q.height(torch.as_tensor(np.stack([xs, np.full_like(xs, y)], -1))).numpy()
    return xs, zs


def _jumps(xs, zs, threshold=0.01):
    """(x, dz) of every height jump in a 1 mm profile (a slope changes z by < 1 mm per sample)."""
    dz = np.diff(zs)
    idx = np.flatnonzero(np.abs(dz) > threshold)
    return xs[idx + 1], dz[idx]


# ---------------------------------------------------------------- curriculum


def test_grid_levels_and_parameters(grid):
    cfg = GridConfig()
    assert (grid.num_rows, grid.num_cols) == (20, 4)  # one column per kind by default
    assert (grid.levels == np.arange(20)[:, None]).all()
    assert grid.difficulties[0, 0] == 0.0 and grid.difficulties[19, 0] == 1.0
    hard, easy = grid.tile(19, 0).params, grid.tile(0, 0).params
    assert easy.width == pytest.approx(1.0) and hard.width == pytest.approx(0.2)
    assert hard.slope == pytest.approx(0.3) and hard.step_height == pytest.approx(0.12)
    assert easy.slope == 0.0 and easy.step_height == 0.0
    mid = make_params("slope", cfg.difficulty(10), cfg)
    d = 10 / 19
    assert mid.width == pytest.approx(1.0 - 0.8 * d) and mid.slope == pytest.approx(0.3 * d)
    assert grid.boxes[-1] is grid.pit_floor and grid.bounds == (-100.0, 100.0, -4.0, 4.0)


def test_grid_column_kinds(grid):
    assert (grid.kinds == np.array(["flat", "slope", "stairs", "planar"])[None, :]).all()
    # the mix 30/30/30/10 is the share of worlds per column
    np.testing.assert_allclose(grid.column_weights, [0.3, 0.3, 0.3, 0.1])
    ten = make_grid(GridConfig(num_levels=2, num_cols=10))
    expected = ["flat"] * 3 + ["slope"] * 3 + ["stairs"] * 3 + ["planar"]
    assert (ten.kinds == np.array(expected)[None, :]).all()
    np.testing.assert_allclose(ten.column_weights, [0.1] * 10)
    # Largest remainder: 7 columns at 0.3/0.3/0.3/0.1 -> quotas 2.1/2.1/2.1/0.7 -> 2/2/2/1.
    assert column_kinds(GridConfig(num_cols=7)) == ["flat"] * 2 + ["slope"] * 2 + \
        ["stairs"] * 2 + ["planar"]
    # Ties go to the kind listed first: 3 columns at 0.5/0.5 -> 2/1.
    two = GridConfig(num_cols=3, proportions=(("slope", 0.5), ("stairs", 0.5)))
    assert column_kinds(two) == ["slope", "slope", "stairs"]


def test_grid_origins_are_spawn_points(grid):
    tile = TileConfig()
    q = TerrainQueries(grid, dtype=torch.float64)
    o = grid.origins
    assert o.shape == (20, 4, 3)
    for r in range(20):
        for c in range(4):
            x0, _, y0, _ = grid.tile(r, c).bounds
            assert o[r, c, 0] - x0 == pytest.approx(tile.start_platform_length - 0.5)
            assert o[r, c, 1] - y0 == pytest.approx(tile.tile_width / 2)
    h = q.height(torch.as_tensor(o[..., :2])).numpy()
    np.testing.assert_allclose(h, o[..., 2], atol=1e-12)
    # Facing +x: the narrow section starts 0.5 m ahead of the spawn point.
    ahead = q.height(torch.as_tensor(o[..., :2] + [0.6, 0.0])).numpy()
    assert (ahead > grid.pit_floor_z).all()


def test_stairs_rounding():
    parts = stairs_parts(4.0, 0.1, 0.3)  # 13 whole treads per half, 0.1 m left over
    assert parts[0] == Stairs(13, 0.1, 0.3, "up")
    assert isinstance(parts[1], Flat) and parts[1].length == pytest.approx(0.3 + 0.2)
    assert parts[2] == Stairs(12, 0.1, 0.3, "down")
    assert sum(p.length for p in parts) == pytest.approx(8.0)
    assert stairs_parts(4.0, 0.1, 4.5) == (Flat(8.0),)
    xs, zs = _profile(make_single(SubTerrainParams("stairs", 0.5, step_height=0.1)))
    assert zs.max() == pytest.approx(1.3)
    x_jump, dz = _jumps(xs, zs)
    assert len(dz) == 26
    np.testing.assert_allclose(dz, np.repeat([0.1, -0.1], 13), atol=1e-9)
    # Mirror image: a 0.8 m landing centred on the narrow section's middle (x = 4.5).
    assert x_jump[13] - x_jump[12] == pytest.approx(0.8, abs=2e-3)
    assert 0.5 * (x_jump[12] + x_jump[13]) == pytest.approx(4.5, abs=2e-3)


# ---------------------------------------------------------------- tracks


def test_track_names_and_spawn():
    names = track_names()
    for kind in ("flat", "slope", "stairs"):
        for w in ("0.25", "0.30", "0.35"):
            assert f"{kind}_{w}" in names
    assert "realworld" in names
    for name in names:
        t = make_track(name)
        assert (t.num_rows, t.num_cols) == (1, 1)
        np.testing.assert_array_equal(t.origins[0, 0], [0.0, 0.0, 0.0])


@pytest.mark.parametrize("name", ["flat_0.35", "stairs_0.25", "realworld", "planar"])
def test_evaluation_tiles_end_in_ground_a_fast_walker_does_not_leave(name):
    from dbhl.eval.evaluate import setting_terrain
    from dbhl.eval.settings import EvalConfig

    t = setting_terrain("planar", 1.0, EvalConfig()) if name == "planar" else make_track(name)
    q = TerrainQueries(t, dtype=torch.float64)
    # 25 s at 1.2 m/s from the spawn (x = 0) is 30 m: solid ground at z = 0 all the way
    xs = torch.arange(8.6, 30.0, 0.1, dtype=torch.float64)
    h = q.height(torch.stack([xs, torch.zeros_like(xs)], -1)).numpy()
    np.testing.assert_allclose(h, 0.0, atol=1e-12)
    assert h.min() > t.pit_floor_z


@pytest.mark.parametrize("name,width", [("flat_0.25", 0.25), ("slope_0.30", 0.30),
                                        ("stairs_0.35", 0.35), ("realworld", 0.25)])
def test_track_width(name, width):
    t = make_track(name)
    q = TerrainQueries(t, dtype=torch.float64)
    ys = np.arange(-1.0, 1.0, 1e-4) + 5e-5
    for x in (1.0, 3.0, 6.0, 8.0):
        h = q.height(torch.as_tensor(np.stack([np.full_like(ys, x), ys], -1))).numpy()
        assert np.sum(h > t.pit_floor_z) * 1e-4 == pytest.approx(width, abs=2e-4)
        assert ys[h > t.pit_floor_z].mean() == pytest.approx(0.0, abs=1e-4)


def test_slope_track_gradient():
    xs, zs = _profile(make_track("slope_0.25"))
    g = np.diff(zs) / np.diff(xs)
    up, down = (xs[1:] > 0.51) & (xs[1:] < 4.49), (xs[1:] > 4.51) & (xs[1:] < 8.49)
    np.testing.assert_allclose(g[up], 0.2, atol=1e-6)
    np.testing.assert_allclose(g[down], -0.2, atol=1e-6)
    assert zs.max() == pytest.approx(0.8, abs=1e-3)
    assert len(_jumps(xs, zs)[0]) == 0  # no steps anywhere
    assert np.abs(zs[(xs < 0.5) | (xs > 8.5)]).max() < 1e-12


def test_stairs_track_rise_and_tread():
    xs, zs = _profile(make_track("stairs_0.30"))
    x_jump, dz = _jumps(xs, zs)
    up, down = x_jump[dz > 0], x_jump[dz < 0]
    np.testing.assert_allclose(dz, np.where(dz > 0, 0.08, -0.08), atol=1e-9)
    assert len(up) == len(down) == 13  # 4 m halves hold 13 treads of 0.30
    np.testing.assert_allclose(np.diff(up), 0.30, atol=2e-3)
    np.testing.assert_allclose(np.diff(down), 0.30, atol=2e-3)
    assert up[0] == pytest.approx(0.5, abs=2e-3) and down[-1] == pytest.approx(8.5, abs=2e-3)


def test_realworld_geometry():
    xs, zs = _profile(make_track("realworld"))
    g, mid = np.diff(zs) / np.diff(xs), 0.5 * (xs[1:] + xs[:-1])
    ramp = (mid > 0.501) & (mid < 2.099)
    np.testing.assert_allclose(g[ramp], 0.2, atol=1e-6)  # ramp: 1.6 m at 0.2 from x = 0.5
    level = (mid < 0.499) | (mid > 2.101)
    assert np.abs(g[level & (np.abs(g) < 1)]).max() < 1e-6  # flat everywhere else
    bridge = zs[(xs > 2.101) & (xs < 3.699)]
    np.testing.assert_allclose(bridge, 0.32, atol=1e-12)  # 1.6 m bridge at 0.32
    x_jump, dz = _jumps(xs, zs)
    np.testing.assert_allclose(dz, -0.08, atol=1e-9)  # 4 steps down of 0.08
    np.testing.assert_allclose(x_jump, [3.7, 4.1, 4.5, 4.9], atol=2e-3)  # treads of 0.40
    assert np.abs(zs[xs > 4.901]).max() < 1e-12  # back to z = 0 till the end


def test_segment_list_narrow_section():
    section = NarrowSection(0.4, (Flat(1.0), Ramp(2.0, 0.1), Stairs(2, 0.05, 0.5, "up"),
                                  Flat(1.0), Stairs(5, 0.05, 0.4, "down"), Ramp(1.0, -0.1)),
                            name="mixed")
    t = make_single(section)
    assert t.kinds[0, 0] == "mixed"
    q = TerrainQueries(t, dtype=torch.float64)
    # The narrow section starts at x = 0.5; (x, height) checkpoints worked out by hand.
    expected = [(1.0, 0.0), (2.5, 0.1), (3.7, 0.25), (4.2, 0.3), (5.0, 0.3), (5.7, 0.25),
                (7.3, 0.05), (8.0, 0.0), (8.4, -0.04), (9.0, 0.0)]
    xy = torch.tensor([[x, 0.1] for x, _ in expected], dtype=torch.float64)
    np.testing.assert_allclose(q.height(xy).numpy(), [z for _, z in expected], atol=1e-12)


# ---------------------------------------------------------------- geometry invariants


@pytest.mark.parametrize("name", ["grid", "realworld", "slope_0.25"])
def test_boxes_stay_under_the_surface(grid, name):
    """No box corner sticks out above the analytic surface (slab ends stay under neighbours)."""
    terrain = grid if name == "grid" else make_track(name)
    q = TerrainQueries(terrain, dtype=torch.float64)
    corners = np.concatenate([b.corners() for b in terrain.boxes[:-1]])
    # Nudge corners 0.1 mm towards their box's centre in x/y so ties at edges are not ambiguous.
    centres = np.repeat([b.center for b in terrain.boxes[:-1]], 8, axis=0)
    xy = corners[:, :2] + 1e-4 * np.sign(centres[:, :2] - corners[:, :2])
    h = q.height(torch.as_tensor(xy)).numpy()
    assert (corners[:, 2] <= h + 0.3 * 1e-4 + 1e-9).all()  # the nudge moves 0.03 mm on a slope
    tilted = [b for b in terrain.boxes if b.pitch != 0.0]
    assert name == "grid" or tilted


def test_ramp_into_a_drop_is_refused():
    with pytest.raises(DbhlError, match="ramp slab"):
        make_single(NarrowSection(0.3, (Ramp(2.0, 0.2), Stairs(2, 0.1, 0.4, "down"),
                                        Flat(1.0))))


def test_walls_reach_the_pit_floor(grid):
    for box in grid.boxes[:-1]:
        if box.pitch == 0.0 and box.tag != "slope":
            assert box.center[2] - box.half_size[2] == pytest.approx(grid.pit_floor_z)


# ---------------------------------------------------------------- MuJoCo


def test_mujoco_export(grid):
    model = terrain_only_model(grid)
    assert model.ngeom == len(grid.boxes)
    names = {model.geom(i).name for i in range(model.ngeom)}
    assert {"terrain_r0_c0_0", "terrain_r19_c3_0", "terrain_pit_floor"} <= names
    assert (model.geom_type == mujoco.mjtGeom.mjGEOM_BOX).all()
    assert (model.geom_group == 0).all() and (model.geom_bodyid == 0).all()
    assert (model.geom_contype == 1).all() and (model.geom_conaffinity == 2).all()
    np.testing.assert_allclose(model.geom_friction[0], [1.0, 0.005, 0.0001])

    spec = mujoco.MjSpec()
    add_terrain(spec, make_track("slope_0.25"), contype=4, conaffinity=8, friction=(0.8, 0, 0))
    m = spec.compile()
    slab = m.geom("terrain_r0_c0_1")
    assert slab.quat[2] == pytest.approx(math.sin(-0.5 * math.atan(0.2)))
    assert m.geom_contype[0] == 4 and m.geom_conaffinity[0] == 8


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize("build,param", [
    (lambda: SubTerrainParams("flat", width=0.0), "width"),
    (lambda: SubTerrainParams("flat", width=-0.1), "width"),
    (lambda: make_single(SubTerrainParams("flat", width=1.7)), "wider than the tile"),
    (lambda: make_single(NarrowSection(2.0, (Flat(8.0),))), "wider than the tile"),
    (lambda: make_params("flat", 1.5), "difficulty"),
    (lambda: make_params("flat", -0.1), "difficulty"),
    (lambda: make_params("ice", 0.5), "kind"),
    (lambda: SubTerrainParams("ice"), "kind"),
    (lambda: make_track("moon"), "track"),
    (lambda: SubTerrainParams("slope", slope=-0.1), "slope"),
    (lambda: SubTerrainParams("stairs", step_height=-0.1), "step_height"),
    (lambda: SubTerrainParams("stairs", step_tread=0.0), "step_tread"),
    (lambda: make_single(SubTerrainParams("flat", narrow_length=8.5)), "narrow_length"),
    (lambda: make_single(NarrowSection(0.3, (Flat(9.0),))), "narrow section length"),
    (lambda: GridConfig(num_levels=0), "num_levels"),
    (lambda: GridConfig(num_cols=0), "num_cols"),
    (lambda: GridConfig(proportions=(("flat", 0.5), ("slope", 0.4))), "proportions"),
    (lambda: GridConfig(width_range=(1.0, 0.0)), "width_range"),
    (lambda: TileConfig(platform_width=2.5), "platform_width"),
    (lambda: Stairs(2, 0.1, 0.3, "sideways"), "direction"),
])
def test_bad_input(build, param):
    with pytest.raises(DbhlError, match=param) as err:
        build()
    assert "\n" not in str(err.value) and "allowed" in str(err.value)


def test_unknown_track_lists_names():
    with pytest.raises(DbhlError, match="realworld"):
        make_track("moon")


# ---------------------------------------------------------------- preview


def test_preview_writes_png(tmp_path, grid):
    for terrain, name in ((make_track("realworld"), "rw.png"), (grid, "grid.png")):
        out = draw_preview(terrain, tmp_path / name, title=name)
        data = out.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
