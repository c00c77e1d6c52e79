"""Whole-robot momentum (dbhl.task.momentum) against per-link sums computed from MuJoCo's links."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch

from dbhl.scene import HOME_KEY, build_scene
from dbhl.task.momentum import (
    angular_momentum_about_base,
    angular_momentum_about_origin,
    angular_momentum_about_point,
    angular_momentum_reward,
    linear_momentum,
    momentum_rate,
)

T = torch.float64


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return build_scene()


def _random_states(model: mujoco.MjModel, n: int, seed: int = 0) -> list[mujoco.MjData]:
    """Random pelvis pose and velocity, joint angles around home, joint velocities ~ N(0, 1)."""
    rng = np.random.default_rng(seed)
    states = []
    for _ in range(n):
        d = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, d, model.key(HOME_KEY).id)
        d.qpos[:3] += rng.uniform(-1.0, 1.0, 3)
        quat = rng.normal(size=4)
        d.qpos[3:7] = quat / np.linalg.norm(quat)
        d.qpos[7:] += rng.uniform(-0.4, 0.4, model.nq - 7)
        d.qvel[:] = rng.normal(0.0, 1.0, model.nv)
        mujoco.mj_forward(model, d)
        states.append(d)
    return states


def _links(model: mujoco.MjModel, d: mujoco.MjData):
    """Per link: mass, COM position, COM linear and angular velocity (world), world inertia."""
    bodies = range(1, model.nbody)
    vel = np.zeros((model.nbody - 1, 6))
    for i, b in enumerate(bodies):
        mujoco.mj_objectVelocity(model, d, mujoco.mjtObj.mjOBJ_BODY, b, vel[i], 0)
    inertia = []
    for b in bodies:
        R = d.ximat[b].reshape(3, 3)
        inertia.append(R @ np.diag(model.body_inertia[b]) @ R.T)
    return model.body_mass[1:], d.xipos[1:], vel[:, 3:], vel[:, :3], np.array(inertia)


def _per_link_about(model, d, point: np.ndarray, point_vel: np.ndarray) -> np.ndarray:
    """Eq. (9): sum_i p_i x m_i v_i + I_i w_i with p, v relative to a moving point."""
    mass, pos, lin, ang, inertia = _links(model, d)
    rel_p, rel_v = pos - point, lin - point_vel
    spin = np.einsum("nij,nj->ni", inertia, ang)
    return (np.cross(rel_p, mass[:, None] * rel_v) + spin).sum(0)


def _pelvis_origin_velocity(model, d) -> np.ndarray:
    v = np.zeros(6)
    mujoco.mj_objectVelocity(model, d, mujoco.mjtObj.mjOBJ_XBODY, model.body("pelvis").id, v, 0)
    return v[3:]


def _sensors(model, states, *names: str) -> list[torch.Tensor]:
    return [torch.tensor(np.array([d.sensor(n).data for d in states]), dtype=T) for n in names]


def _mass(model, n: int) -> torch.Tensor:
    return torch.full((n,), model.body_subtreemass[model.body("pelvis").id], dtype=T)


def _rel_err(got: torch.Tensor, want: np.ndarray) -> np.ndarray:
    return np.linalg.norm(got.numpy() - want, axis=1) / np.linalg.norm(want, axis=1)


def test_angular_momentum_about_base_matches_per_link_sum(model):
    """L_base from the root subtree sensors, the pelvis_pos sensor and the free joint's
    qvel[0:3], batched over random states, against the per-link sum of Eq. (9) about the
    pelvis origin with velocities relative to it (from mj_objectVelocity, mjOBJ_XBODY)."""
    states = _random_states(model, 8)
    l_com, p_com, v_com, p_base = _sensors(model, states, "root_angmom", "root_com",
                                           "root_linvel", "pelvis_pos")
    v_base = torch.tensor(np.array([d.qvel[:3] for d in states]), dtype=T)
    got = angular_momentum_about_base(l_com, _mass(model, len(states)), p_com, v_com, p_base,
                                      v_base)
    want = []
    for d in states:
        origin = d.xpos[model.body("pelvis").id]
        origin_vel = _pelvis_origin_velocity(model, d)
        np.testing.assert_allclose(d.qvel[:3], origin_vel, atol=1e-12)  # qvel[0:3] is world
        np.testing.assert_allclose(d.sensor("pelvis_pos").data, origin, atol=1e-12)
        want.append(_per_link_about(model, d, origin, origin_vel))
    want = np.array(want)
    assert np.linalg.norm(want, axis=1).min() > 1.0  # a real test: not ~0
    assert _rel_err(got, want).max() < 1e-6


def test_angular_momentum_about_origin_matches_per_link_sum(model):
    states = _random_states(model, 6, seed=1)
    l_com, p_com, v_com = _sensors(model, states, "root_angmom", "root_com", "root_linvel")
    got = angular_momentum_about_origin(l_com, _mass(model, len(states)), p_com, v_com)
    want = np.array([_per_link_about(model, d, np.zeros(3), np.zeros(3)) for d in states])
    assert _rel_err(got, want).max() < 1e-6


def test_about_base_is_about_a_moving_point():
    """The COM theorem: about the COM itself (moving with it) L is L_com; a base moving with the
    COM's velocity sees only L_com plus the position term times zero relative velocity."""
    g = torch.Generator().manual_seed(0)
    l_com, p_com, v_com, p_base = (torch.randn(5, 3, generator=g, dtype=T) for _ in range(4))
    mass = torch.full((5,), 67.0, dtype=T)
    torch.testing.assert_close(angular_momentum_about_point(l_com, mass, p_com, v_com, p_com,
                                                            v_com), l_com)
    torch.testing.assert_close(angular_momentum_about_base(l_com, mass, p_com, v_com, p_base,
                                                           v_com), l_com)
    zero = torch.zeros(5, 3, dtype=T)
    torch.testing.assert_close(angular_momentum_about_base(l_com, mass, p_com, v_com, zero, zero),
                               angular_momentum_about_origin(l_com, mass, p_com, v_com))


def test_linear_momentum_and_rate():
    mass = torch.tensor([2.0, 3.0], dtype=T)
    v = torch.tensor([[1.0, 0.0, 0.0], [0.0, -1.0, 2.0]], dtype=T)
    P = linear_momentum(mass, v)
    torch.testing.assert_close(P, torch.tensor([[2.0, 0, 0], [0, -3.0, 6.0]], dtype=T))
    torch.testing.assert_close(momentum_rate(P, 2 * P, 0.5), 2 * P)


def test_angular_momentum_reward_is_eq8():
    L = torch.tensor([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0], [0.0, 0.0, -10.0]], dtype=T)
    r = angular_momentum_reward(L)
    torch.testing.assert_close(r, torch.tensor([1.0, math.exp(-1.0), math.exp(-2.0)], dtype=T))
    torch.testing.assert_close(angular_momentum_reward(L, scale=10.0)[1],
                               torch.tensor(math.exp(-0.5), dtype=T))


def test_batched_on_any_device():
    for device in ("meta", "cpu"):
        x = torch.zeros(4, 3, device=device)
        m = torch.ones(4, device=device)
        out = angular_momentum_about_base(x, m, x, x, x, x)
        assert out.shape == (4, 3) and out.device.type == device
        assert angular_momentum_reward(out).shape == (4,)
