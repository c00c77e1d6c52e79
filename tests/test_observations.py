"""Observation layout, history, noise/scale/clip, the manager and the height-scan grid."""

from __future__ import annotations

import json
import math

import pytest
import torch

from dbhl.errors import DbhlError
from dbhl.task.history import HistoryBuffer
from dbhl.task.math import yaw_of
from dbhl.task.observations import (
    BASE_ANG_VEL,
    COMMAND,
    HEIGHT_SCAN,
    JOINT_POS,
    JOINT_VEL,
    LAST_ACTION,
    PROJECTED_GRAVITY,
    ObservationConfig,
    ObservationManager,
    ObsGroup,
    ObsTerm,
    actor_group,
    critic_group,
    default_privileged_terms,
    height_scan_points,
    height_scan_values,
    height_scan_xy,
    make_tensordict,
    privileged_term,
    projected_gravity,
    quat_rotate_inverse,
)
from dbhl.task.symmetry import ObsMirror

PRIVILEGED = (
    ObsTerm("base_lin_vel", 3, "polar"),
    ObsTerm("base_height", 1, "scalar"),
    ObsTerm("foot_contact", 2, "pair"),
    ObsTerm("kp_scale", 21, "joint_swap"),
)


def _raw(group: ObsGroup, n: int, gen: torch.Generator | None = None) -> dict[str, torch.Tensor]:
    return {t.name: torch.randn(n, t.dim, generator=gen) for t in group.terms}


# ---------------------------------------------------------------- layout


def test_actor_layout_is_279_with_the_documented_slices():
    g = actor_group()
    assert g.dim == 279 == 3 + 4 * (21 + 21 + 3 + 3 + 21)
    s = g.slices()
    assert list(s) == [COMMAND, JOINT_POS, JOINT_VEL, BASE_ANG_VEL, PROJECTED_GRAVITY, LAST_ACTION]
    assert s[COMMAND] == slice(0, 3)
    assert s[JOINT_POS] == slice(3, 87)
    assert s[JOINT_VEL] == slice(87, 171)
    assert s[BASE_ANG_VEL] == slice(171, 183)
    assert s[PROJECTED_GRAVITY] == slice(183, 195)
    assert s[LAST_ACTION] == slice(195, 279)
    layout = g.layout()
    assert [(e["start"], e["stop"]) for e in layout] == [(v.start, v.stop) for v in s.values()]
    assert [e["history"] for e in layout] == [1, 4, 4, 4, 4, 4]
    assert all(e["history_order"] == "oldest_first" for e in layout)
    by_name = {e["name"]: e for e in layout}
    assert by_name[COMMAND]["scale"] == [2.0, 2.0, 0.25]
    assert by_name[JOINT_VEL]["scale"] == 0.05 and by_name[JOINT_VEL]["noise"] == 1.5
    assert by_name[BASE_ANG_VEL]["scale"] == 0.25 and by_name[BASE_ANG_VEL]["noise"] == 0.2
    assert by_name[JOINT_POS]["noise"] == 0.01 and by_name[PROJECTED_GRAVITY]["noise"] == 0.05


def test_critic_layout_adds_up_and_starts_with_the_actor_terms():
    a, c = actor_group(), critic_group(PRIVILEGED)
    assert c.dim == a.dim + 3 + 1 + 2 + 21 + 17 * 11
    assert not c.noise and a.noise
    assert [e["name"] for e in c.layout()][: len(a.terms)] == [t.name for t in a.terms]
    last = c.layout()[-1]
    assert last["name"] == HEIGHT_SCAN and last["shape"] == [17, 11]
    assert last["stop"] == c.dim and last["clip"] == [-1.0, 1.0]
    assert sum(e["stop"] - e["start"] for e in c.layout()) == c.dim
    assert critic_group(()).dim == 279 + 187
    default = critic_group()
    assert default.dim == 279 + 70 + 187 == 536
    assert [t.name for t in default_privileged_terms()] == [
        "base_lin_vel", "base_height", "foot_contact", "kp_scale", "kd_scale", "link_mass_ratio"]


def test_link_mass_ratio_mirror_swaps_twin_links():
    t = privileged_term("link_mass_ratio")
    assert t.dim == 22 and t.description.split(": ")[1].split(", ")[:2] == [
        "pelvis", "left_hip_yaw_link"]
    links = t.description.split(": ")[1].split(", ")
    for i, j in enumerate(t.perm):
        assert links[j] == links[i].replace("left_", "@").replace("right_", "left_").replace(
            "@", "right_")
    assert set(t.sign) == {1.0}
    with pytest.raises(DbhlError):
        privileged_term("wind")


def test_layout_round_trips_through_json():
    for g in (actor_group(), critic_group(PRIVILEGED), critic_group()):
        layout = g.layout()
        back = json.loads(json.dumps(layout))
        assert back == layout
        assert ObsMirror.from_layout(back).perm == ObsMirror.from_group(g).perm
        assert json.loads(json.dumps(g.contract()))["dim"] == g.dim


def test_config_changes_history_and_scales():
    cfg = ObservationConfig(history=2, joint_vel_scale=0.1, joint_vel_noise=0.0)
    g = actor_group(cfg)
    assert g.dim == 3 + 2 * 69
    assert g.term(JOINT_VEL).scale == 0.1 and g.term(JOINT_VEL).noise == 0.0


def test_term_validation():
    with pytest.raises(DbhlError):
        ObsTerm("v", 3, "polar", scale=(1.0, 2.0))  # wrong length
    with pytest.raises(DbhlError):
        ObsTerm("v", 3, "sideways")  # unknown kind
    with pytest.raises(DbhlError):
        ObsTerm("hf", 6, "heightfield")  # no grid shape
    with pytest.raises(DbhlError):
        ObsTerm("feet", 3, "pair")  # odd dim, no (2, k) shape
    with pytest.raises(DbhlError):  # scale differs between entries the mirror swaps
        ObsGroup("g", (ObsTerm("feet", 2, "pair", scale=(1.0, 2.0)),))
    with pytest.raises(DbhlError):  # the mirror negates v_y: the clip must be symmetric
        ObsGroup("g", (ObsTerm("v", 3, "polar", clip=(-1.0, 2.0)),))
    with pytest.raises(DbhlError):  # not an involution
        ObsGroup("g", (ObsTerm("c", 3, "custom", perm=(1, 2, 0), sign=(1, 1, 1)),))
    with pytest.raises(DbhlError):
        ObsGroup("g", (ObsTerm("a", 1, "scalar"), ObsTerm("a", 1, "scalar")))
    with pytest.raises(DbhlError):
        ObsGroup("g", (ObsTerm("q", 12, "joint"),))  # not the 21 mapped joints


# ---------------------------------------------------------------- history


def test_history_push_order_is_oldest_first():
    h = HistoryBuffer(2, 3, 2)
    for t in range(1, 5):
        h.push(torch.full((2, 2), float(t)))
    assert h.data[:, :, 0].tolist() == [[2.0, 3.0, 4.0]] * 2
    assert h.flat()[0].tolist() == [2.0, 2.0, 3.0, 3.0, 4.0, 4.0]


def test_history_first_push_and_reset_fill_the_whole_history():
    h = HistoryBuffer(3, 4, 1)
    h.push(torch.tensor([[1.0], [2.0], [3.0]]))  # fresh buffer: no zeros
    assert h.data[:, :, 0].tolist() == [[1.0] * 4, [2.0] * 4, [3.0] * 4]
    h.push(torch.tensor([[5.0], [6.0], [7.0]]))
    h.reset(torch.tensor([1]), fill=torch.tensor([[9.0]]))
    assert h.data[:, :, 0].tolist() == [[1, 1, 1, 5], [9, 9, 9, 9], [3, 3, 3, 7]]
    h.reset(torch.tensor([False, False, True]))  # deferred: the next push fills world 2
    h.push(torch.tensor([[8.0], [8.0], [8.0]]))
    assert h.data[:, :, 0].tolist() == [[1, 1, 5, 8], [9, 9, 9, 8], [8, 8, 8, 8]]
    h.reset(fill=torch.tensor([0.5]))
    assert torch.all(h.data == 0.5)
    with pytest.raises(DbhlError):
        h.push(torch.zeros(3, 2))


def test_manager_history_reset_leaves_other_worlds():
    g = ObsGroup("g", (ObsTerm("x", 1, "scalar", history=3), ObsTerm("c", 1, "scalar")))
    m = ObservationManager([g], num_envs=3)
    for t in range(3):
        out = m.compute({"x": torch.full((3, 1), float(t)), "c": torch.full((3, 1), -1.0)})
    assert out["g"].tolist() == [[0.0, 1.0, 2.0, -1.0]] * 3
    m.reset(torch.tensor([0, 2]))
    out = m.compute({"x": torch.tensor([[7.0], [3.0], [8.0]]), "c": torch.zeros(3, 1)})
    assert out["g"].tolist() == [[7, 7, 7, 0], [1, 2, 3, 0], [8, 8, 8, 0]]


def test_manager_output_matches_layout_per_term_history():
    g = actor_group()
    m = ObservationManager([g], num_envs=2).eval()
    raws = [_raw(g, 2) for _ in range(5)]
    for r in raws:
        out = m.compute(r)["policy"]
    s = g.slices()
    q = out[:, s[JOINT_POS]].reshape(2, 4, 21)
    for k in range(4):  # oldest first: steps t-3 .. t
        assert torch.allclose(q[:, k], raws[1 + k][JOINT_POS])
    w = out[:, s[BASE_ANG_VEL]].reshape(2, 4, 3)
    assert torch.allclose(w[:, -1], 0.25 * raws[-1][BASE_ANG_VEL])
    assert torch.allclose(out[:, s[COMMAND]], raws[-1][COMMAND] * torch.tensor([2.0, 2.0, 0.25]))
    with pytest.raises(DbhlError):
        m.compute({k: v for k, v in raws[0].items() if k != JOINT_VEL})


# ---------------------------------------------------------------- noise, clip, scale


def test_noise_zero_when_disabled_and_bounded_when_enabled():
    a, c = actor_group(), critic_group(PRIVILEGED)
    n = 1024
    m = ObservationManager([a, c], num_envs=n, seed=1)
    raw = _raw(c, n, torch.Generator().manual_seed(0))
    noisy = m.process("policy", JOINT_VEL, raw[JOINT_VEL])
    err = noisy - 0.05 * raw[JOINT_VEL]
    bound = 1.5 * 0.05
    assert err.abs().max() <= bound + 1e-6
    assert err.abs().max() > 0.9 * bound  # uniform over the whole half-width
    assert err.mean().abs() < 0.01 * bound
    for name, noise, scale in ((BASE_ANG_VEL, 0.2, 0.25), (PROJECTED_GRAVITY, 0.05, 1.0),
                               (JOINT_POS, 0.01, 1.0)):
        e = m.process("policy", name, raw[name]) - scale * raw[name]
        assert 0 < e.abs().max() <= noise * scale + 1e-6
    # the critic (noise=False) and eval mode are noise-free
    assert torch.equal(m.process("critic", JOINT_VEL, raw[JOINT_VEL]), 0.05 * raw[JOINT_VEL])
    out = m.compute(raw)
    assert not torch.allclose(out["policy"], out["critic"][:, :279])
    m.eval()
    assert torch.equal(m.process("policy", JOINT_VEL, raw[JOINT_VEL]), 0.05 * raw[JOINT_VEL])
    m2 = ObservationManager([a, c], num_envs=n).eval()
    out = m2.compute(raw)
    assert torch.equal(out["policy"], out["critic"][:, :279])


def test_noise_is_reproducible_from_the_seed():
    g = actor_group()
    raw = _raw(g, 8)
    o1 = ObservationManager([g], 8, seed=3).compute(raw)["policy"]
    o2 = ObservationManager([g], 8, seed=3).compute(raw)["policy"]
    o3 = ObservationManager([g], 8, seed=4).compute(raw)["policy"]
    assert torch.equal(o1, o2) and not torch.equal(o1, o3)


def test_clip_comes_before_scale():
    g = ObsGroup("g", (ObsTerm("h", 4, "heightfield", shape=(2, 2), clip=(-1.0, 1.0),
                               scale=5.0),), noise=False)
    m = ObservationManager([g], 1)
    out = m.compute({"h": torch.tensor([[-3.0, -0.5, 0.2, 2.0]])})["g"]
    assert out.tolist() == [[-5.0, -2.5, 1.0, 5.0]]


def test_make_tensordict():
    g, c = actor_group(), critic_group()
    m = ObservationManager([g, c], 6)
    td = m.compute_tensordict(_raw(c, 6))
    assert td.batch_size == torch.Size([6])
    assert td["policy"].shape == (6, 279) and td["critic"].shape == (6, 536)
    with pytest.raises(DbhlError):
        make_tensordict({"a": torch.zeros(2, 1), "b": torch.zeros(3, 1)})


# ---------------------------------------------------------------- frames and the height scan


def _quat(roll: float, pitch: float, yaw: float) -> torch.Tensor:
    """(w, x, y, z) of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return torch.tensor([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                         cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy],
                        dtype=torch.float64)


def test_height_scan_points_grid():
    p = height_scan_points()
    assert p.shape == (187, 2)
    assert torch.allclose(p[0], torch.tensor([-0.8, -0.5]))
    assert torch.allclose(p[1], torch.tensor([-0.8, -0.4]))  # x-major: y runs fastest
    assert torch.allclose(p[11], torch.tensor([-0.7, -0.5]))
    assert torch.allclose(p[-1], torch.tensor([0.8, 0.5]))
    assert torch.allclose(p.mean(0), torch.zeros(2), atol=1e-6)
    grid = p.reshape(17, 11, 2)
    assert torch.allclose(grid.flip(1)[..., 1], -grid[..., 1])  # symmetric about y = 0


def test_height_scan_xy_turns_with_yaw_only():
    p = height_scan_points(dtype=torch.float64)
    yaw = 0.7
    quat = torch.stack([_quat(0.0, 0.0, yaw), _quat(0.3, -0.2, yaw)])
    pos = torch.tensor([[1.0, 2.0, 0.9], [1.0, 2.0, 0.9]], dtype=torch.float64)
    xy = height_scan_xy(p, pos, quat)
    assert xy.shape == (2, 187, 2)
    assert torch.allclose(xy[0], xy[1])  # roll and pitch do not tilt the grid
    forward = xy[0, 16 * 11 + 5] - pos[0, :2]  # the point (0.8, 0)
    assert torch.allclose(forward, 0.8 * torch.tensor([math.cos(yaw), math.sin(yaw)],
                                                      dtype=torch.float64))
    assert torch.allclose(yaw_of(quat), torch.full((2,), yaw, dtype=torch.float64))
    z = height_scan_values(pos[:, 2], torch.zeros(2, 187, dtype=torch.float64), offset=1.0)
    assert torch.allclose(z, torch.full((2, 187), -0.1, dtype=torch.float64))


def test_projected_gravity_and_inverse_rotation():
    q = _quat(0.3, -0.2, 1.1)
    w, x, y, z = q.tolist()
    R = torch.tensor([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]],
                     dtype=torch.float64)
    v = torch.tensor([0.3, -1.2, 2.0], dtype=torch.float64)
    assert torch.allclose(quat_rotate_inverse(q[None], v[None])[0], R.T @ v)
    g = projected_gravity(q[None])[0]
    assert torch.allclose(g, R.T @ torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64))
    assert torch.allclose(projected_gravity(_quat(0, 0, 2.0)[None])[0],
                          torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64))
