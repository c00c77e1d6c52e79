"""Scenes: robot + terrain + `home`, and the CLI that writes them."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from dbhl.cli.main import main
from dbhl.scene import HOME_KEY, build_scene, standing_base_height
from dbhl.terrain import make_track


def test_sleeping_static_terrain_leaves_the_physics_unchanged():
    """The sleep flag (skips static geoms' kinematics) must not change a single bit."""
    m = build_scene(make_track("stairs_0.25"))
    assert m.opt.enableflags & mujoco.mjtEnableBit.mjENBL_SLEEP
    awake = m.__copy__()
    awake.opt.enableflags &= ~int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    rng = np.random.default_rng(0)
    pair = [(mm, mujoco.MjData(mm)) for mm in (m, awake)]
    for mm, d in pair:
        mujoco.mj_resetDataKeyframe(mm, d, mm.key(HOME_KEY).id)
    for _ in range(600):  # 3 s of random targets: the robot falls onto the stairs
        u = m.key_ctrl[0] + rng.uniform(-0.3, 0.3, m.nu)
        for mm, d in pair:
            d.ctrl[:] = u
            mujoco.mj_step(mm, d)
    np.testing.assert_array_equal(pair[0][1].qpos, pair[1][1].qpos)


def test_track_scene_spawns_the_robot_at_the_track_start():
    track = make_track("realworld")
    m = build_scene(track)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(HOME_KEY).id)
    mujoco.mj_forward(m, d)
    assert d.qpos[:3] == pytest.approx([0.0, 0.0, standing_base_height()])
    assert abs(d.site("left_sole").xpos[2]) < 1e-6
    # both feet stand on the start platform: contact with the terrain, not with the pit
    pit = m.geom("terrain_pit_floor").id
    touching = {int(g) for c in d.contact[: d.ncon] for g in (c.geom1, c.geom2)}
    assert touching and pit not in touching


def test_model_command_writes_a_self_contained_mjcf(tmp_path):
    out = tmp_path / "h1_2.xml"
    assert main(["model", "--out", str(out)]) == 0
    text = out.read_text()
    assert "<mesh" not in text and 'name="home"' in text
    m = mujoco.MjModel.from_xml_path(str(out))  # loads on its own, no other files
    assert m.nu == 27 and m.nkey == 1
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    assert abs(d.site("right_sole").xpos[2]) < 1e-5  # soles on the floor (XML keeps ~7 digits)


def test_terrain_command_scene_and_preview(tmp_path):
    scene, png = tmp_path / "scene.xml", tmp_path / "grid.png"
    assert main(["terrain", "--track", "stairs_0.30", "--out", str(scene)]) == 0
    assert mujoco.MjModel.from_xml_path(str(scene)).nkey == 1
    assert main(["terrain", "--grid", "--preview", str(png)]) == 0
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize(("argv", "needle"), [
    (["terrain", "--track", "nowhere", "--out", "x.xml"], "track"),
    (["model", "--out", "x.xml", "--robot", "g1"], "robot"),
    (["model", "--out", "x.mjcf"], ".xml"),
    (["bench", "--worlds", "0"], "--worlds"),
    (["terrain", "--preview", "x.png"], "--track"),
])
def test_bad_input_is_one_line(argv, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err
