"""`dbhl play`: the mp4 it writes, the ZMP overlay, and one-line errors for bad input."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch
from conftest import feet_collide

from dbhl.cli.main import main
from dbhl.errors import DbhlError
from dbhl.viz.gl import choose_gl_backend
from dbhl.viz.overlay import Markers, add_markers, zmp_markers
from dbhl.viz.play import PlayConfig, build_env, copy_world, num_steps
from dbhl.viz.policies import make_policy

ROOT = Path(__file__).resolve().parents[1]
# A tiny offscreen renderer, in a fresh interpreter: MuJoCo picks its GL backend (MUJOCO_GL)
# when first imported, and this test process imported it long before.
PROBE = ("import mujoco; m = mujoco.MjModel.from_xml_string('<mujoco/>'); "
         "mujoco.Renderer(m, 16, 16).close()")


def _cli_env() -> dict[str, str]:
    """The environment `dbhl play` runs with: MUJOCO_GL=egl by default without a display."""
    env = dict(os.environ)
    choose_gl_backend(env)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    return env


@pytest.fixture(scope="module")
def offscreen_gl() -> dict[str, str]:
    pytest.importorskip("imageio", reason="mp4 needs the viz extra (imageio)")
    pytest.importorskip("imageio_ffmpeg", reason="mp4 needs the viz extra (imageio-ffmpeg)")
    env = _cli_env()
    probe = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True,
                           text=True, timeout=60)
    if probe.returncode != 0:
        last = (probe.stderr.strip().splitlines() or ["?"])[-1]
        pytest.skip(f"offscreen GL unavailable (MUJOCO_GL={env.get('MUJOCO_GL', '')}): {last}")
    return env


def test_video_has_one_frame_per_control_step(offscreen_gl, tmp_path):
    import imageio.v2 as iio

    out = tmp_path / "out.mp4"
    cmd = [sys.executable, "-m", "dbhl.cli.main", "play", "--task", "dbhl", "--policy", "zero",
           "--track", "flat_0.35", "--seconds", "1", "--video", str(out)]
    run = subprocess.run(cmd, env=offscreen_gl, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert out.stat().st_size > 0
    assert "falls:" in run.stdout and str(out) in run.stdout
    frames = list(iio.get_reader(str(out)).iter_data())  # list(reader) needs a length
    assert len(frames) == num_steps(1.0, 0.02) == 50
    assert frames[0].shape == (480, 640, 3)
    assert all(f.reshape(-1, 3).std(axis=0).max() > 5.0 for f in frames[::10])  # not one colour


@pytest.fixture(scope="module")
def stepped():
    """One world on a flat track after one zero-action step (both feet on the ground)."""
    env = build_env(PlayConfig(track="flat_0.35", seed=0))
    env.step(make_policy("zero", env.num_actions)(env.get_observations()))
    model = env.model
    data = mujoco.MjData(model)
    copy_world(env, model, data)
    return env, model, data


def _played_env(monkeypatch, *flags: str):
    """The env `dbhl play --video x.mp4 FLAGS` would step, on the 0.35 m track (not stepped)."""
    seen = {}
    monkeypatch.setattr("dbhl.viz.play.run_play", lambda cfg: seen.setdefault("cfg", cfg))
    monkeypatch.setattr("dbhl.viz.play.summary", lambda result: "")
    assert main(["play", "--video", "x.mp4", *flags]) == 0
    return build_env(replace(seen["cfg"], track="flat_0.35"))


@pytest.mark.parametrize("on", [False, True])
def test_play_leg_collision_reaches_the_played_model(on, monkeypatch):
    m = _played_env(monkeypatch, *(["--leg-collision"] if on else [])).model
    assert feet_collide(m) == on


@pytest.mark.parametrize("on", [False, True])
def test_play_nominal_turns_the_pushes_and_randomization_off(on, monkeypatch):
    env = _played_env(monkeypatch, *(["--nominal"] if on else []))
    r = env.cfg.randomization
    assert r.push.enabled != on and r.link_mass.enabled != on and r.action_delay.enabled != on
    env.randomizer.step_pushes(60.0)  # a minute of pushes at once: every world is due
    kicked = bool(env.randomizer.pushes.last_push.abs().sum() > 0)
    assert kicked != on


def _model_scene(model: mujoco.MjModel, data: mujoco.MjData, extra: int) -> mujoco.MjvScene:
    """The model's geoms in a scene with room for `extra` more (no GL needed)."""
    scene = mujoco.MjvScene(model, maxgeom=model.ngeom + extra)
    cam = mujoco.MjvCamera()
    mujoco.mjv_defaultFreeCamera(model, cam)
    mujoco.mjv_updateScene(model, data, mujoco.MjvOption(), None, cam,
                           mujoco.mjtCatBit.mjCAT_ALL, scene)
    return scene


def test_overlay_adds_three_geoms(stepped):
    env, model, data = stepped
    markers = zmp_markers(env)
    assert markers.zmp is not None and markers.zml is not None
    scene = _model_scene(model, data, extra=10)
    before = scene.ngeom
    assert before > 0
    assert add_markers(scene, markers) == 3
    assert scene.ngeom == before + 3
    added = scene.geoms[before:scene.ngeom]
    assert [g.type for g in added] == [mujoco.mjtGeom.mjGEOM_CAPSULE,
                                       mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_SPHERE]
    np.testing.assert_allclose(added[1].pos, markers.p_csp, atol=1e-6)


def test_overlay_zml_passes_through_the_zmp(stepped):
    env, _, _ = stepped
    m = zmp_markers(env)
    low, high = m.zml
    assert high[2] - low[2] == pytest.approx(1.5)
    s = (m.zmp[2] - low[2]) / (high[2] - low[2])
    np.testing.assert_allclose(low + s * (high - low), m.zmp, atol=1e-4)


def test_overlay_without_support_and_in_a_full_scene(stepped):
    _, model, _ = stepped
    scene = mujoco.MjvScene(model, maxgeom=1)
    assert add_markers(scene, Markers(p_csp=np.zeros(3))) == 1  # no ZMP: p_csp only
    assert add_markers(scene, Markers(p_csp=np.zeros(3))) == 0  # full: nothing, no error
    assert scene.ngeom == scene.maxgeom


def test_policies_give_actions_of_the_right_shape(stepped):
    env, _, _ = stepped
    obs = env.get_observations()
    assert torch.equal(make_policy("zero", env.num_actions)(obs), torch.zeros(1, env.num_actions))
    a = make_policy("random", env.num_actions, seed=1)(obs)
    b = make_policy("random", env.num_actions, seed=1)(obs)
    assert a.shape == (1, env.num_actions) and torch.equal(a, b) and a.abs().sum() > 0


def test_gl_default_is_egl_only_without_a_display():
    headless: dict[str, str] = {}
    assert choose_gl_backend(headless) == "egl" and headless["MUJOCO_GL"] == "egl"
    if sys.platform.startswith("linux"):
        assert choose_gl_backend({"DISPLAY": ":0"}) == ""
    assert choose_gl_backend({"MUJOCO_GL": "osmesa"}) == "osmesa"
    with pytest.raises(DbhlError, match="MUJOCO_GL"):
        choose_gl_backend({"MUJOCO_GL": "vulkan"})


BAD = {
    "policy": (["--policy", "walk", "--video", "x.mp4"], "unknown policy 'walk'"),
    "task": (["--task", "nope", "--video", "x.mp4"], "unknown task 'nope'"),
    "track": (["--track", "moon", "--video", "x.mp4"], "unknown track 'moon'"),
    "seconds": (["--seconds", "0", "--video", "x.mp4"], "--seconds=0.0 is out of range"),
    "worlds": (["--worlds", "0", "--video", "x.mp4"], "--worlds 0 is out of range"),
    "width": (["--width", "641", "--video", "x.mp4"], "--width 641 is out of range"),
    "speed": (["--speed", "9", "--video", "x.mp4"], "--speed 9.0 is out of range"),
    "nan speed": (["--speed", "nan", "--video", "x.mp4"], "--speed nan is out of range"),
    "suffix": (["--video", "x.avi"], "must end in .mp4"),
    "no display": ([], "pass --video"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_is_one_line_exit_2(case, monkeypatch, capsys, tmp_path):
    if case == "no display" and not sys.platform.startswith("linux"):
        pytest.skip("a display is assumed outside Linux")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setenv("MUJOCO_GL", "egl")  # restored afterwards
    args, message = BAD[case]
    assert main(["play", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("dbhl play: error: "), err
    assert message in err
    assert not list(tmp_path.iterdir())  # failed before writing anything


def _edited_policy(tmp_path: Path, edit) -> Path:
    """The shipped policy with its contract edited by `edit` (in policy.json and inside the
    ONNX file alike, so only the contract's content is wrong)."""
    import json

    import onnx

    from dbhl.cli.demo import SHIPPED
    from dbhl.runtime.contract import METADATA_KEY, load_contract

    contract = load_contract(SHIPPED)
    edit(contract)
    model = onnx.load(str(SHIPPED / "policy.onnx"))
    del model.metadata_props[:]
    entry = model.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, json.dumps(contract, sort_keys=True)
    out = tmp_path / "policy"
    out.mkdir()
    onnx.save(model, str(out / "policy.onnx"))
    (out / "policy.json").write_text(json.dumps(contract))
    return out


def _drop_a_wrist(contract: dict) -> None:
    contract["joints"] = [j for j in contract["joints"] if j["name"] != "right_wrist_yaw_joint"]


def _rescale_joint_vel(contract: dict) -> None:
    next(t for t in contract["observations"]["policy"] if t["name"] == "joint_vel")["scale"] = 0.1


@pytest.mark.parametrize("edit, message", [
    (_drop_a_wrist, "the robot model has 27 actuators; the policy contract has 26 joints"),
    (_rescale_joint_vel, "'joint_vel'"),
], ids=["26 joints", "another observation layout"])
def test_play_checks_the_policy_contract_as_eval_does(edit, message, tmp_path, capsys,
                                                     monkeypatch):
    import dbhl.viz.play as play

    def opened(*_):
        raise AssertionError("play went on to show the policy: its contract was not checked")

    monkeypatch.setattr(play, "open_sink", opened)
    policy = _edited_policy(tmp_path, edit)
    video = tmp_path / "x.mp4"
    assert main(["play", "--policy", str(policy), "--track", "flat_0.35", "--seconds", "0.1",
                 "--video", str(video)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("dbhl play: error: "), err
    assert message in err
    assert not video.exists()
