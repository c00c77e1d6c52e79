"""Domain randomization: each row changes the simulated worlds within its range, the privileged
observation reports what the physics uses, all rows off is the nominal model, bad input raises."""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest
import torch
from conftest import home_state

from dbhl.errors import DbhlError
from dbhl.scene import HOME_KEY
from dbhl.sim import make_backend
from dbhl.task.randomization import (
    ActionDelayConfig,
    ActionNoiseConfig,
    ComOffsetConfig,
    FrictionConfig,
    KdScaleConfig,
    KpScaleConfig,
    LinkMassConfig,
    LoadMassConfig,
    PushConfig,
    PushScheduler,
    RandomizationConfig,
    Randomizer,
    TorqueRfiConfig,
    delay_substeps,
    delayed_target,
    multiplicative_action_noise,
    sample_push_intervals,
)

N = 4
OFF = RandomizationConfig.off()
FIELDS = ("body_mass", "body_ipos", "body_inertia", "geom_friction", "actuator_gainprm",
          "actuator_biasprm", "dof_armature", "dof_damping")


def _home(model, n=N):
    return home_state(model, n)


def _randomized(model, cfg=None, n=N, seed=0):
    be = make_backend("cpu", model, n, nthread=2)
    r = Randomizer(be, cfg, seed=seed)
    r.reset()  # before the backend's reset: its forward pass sees the new model
    be.reset(torch.arange(n), *_home(model, n))
    return be, r


def _only(**rows) -> RandomizationConfig:
    """Every row off except the given ones."""
    return replace(OFF, **rows)


def _robot_bodies(model) -> np.ndarray:
    return np.arange(model.body("pelvis").id, model.nbody)


# ---- all off / bad input ----


def test_all_rows_off_is_the_nominal_model(model):
    be, r = _randomized(model, OFF)
    for w in range(N):
        mw = be.batch.get_model(w)
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(mw, name), getattr(model, name), err_msg=name)
    p = r.privileged()
    assert p.shape == (N, 64)
    torch.testing.assert_close(p, torch.ones_like(p))  # scales and ratios at 1
    assert r.privileged(torch.float32).dtype == torch.float32
    torch.testing.assert_close(r.total_mass, torch.full((N,), model.body_subtreemass[1],
                                                        dtype=torch.float32))
    for _ in range(200):
        assert r.step_pushes(0.02).numel() == 0
        r.apply_torque_rfi()
    assert (be.qfrc_applied == 0).all() and (be.qvel == 0).all()
    assert (r.delay == 0).all() and (r.load_mass == 0).all() and (r.com_offset == 0).all()
    a = torch.randn(N, 21, dtype=torch.float64)
    assert r.perturb_action(a) is a


def test_switching_every_row_off_returns_the_nominal_model(model):
    be, r = _randomized(model)  # the full Table II
    r.apply_torque_rfi()
    def differs():  # the fields not back at MuJoCo's values (written from float32 draws)
        return {name for name in FIELDS for w in range(N) if not np.allclose(
            getattr(be.batch.get_model(w), name), getattr(model, name), rtol=1e-6, atol=1e-7)}
    assert {"body_mass", "geom_friction", "actuator_gainprm", "body_ipos"} <= differs()
    assert (be.qfrc_applied != 0).any() and (r.delay > 0).any()
    r.switch_off(["kp"])  # one row: its gains are MuJoCo's again, the masses still drawn
    gain = np.stack([be.batch.get_model(w).actuator_gainprm for w in range(N)])
    np.testing.assert_allclose(gain, np.broadcast_to(model.actuator_gainprm, gain.shape),
                               rtol=1e-6)
    assert "body_mass" in differs()
    r.switch_off(["push", "action_delay", "kd", "friction", "link_mass", "load_mass",
                  "com_offset", "torque_rfi", "action_noise"])
    assert not differs()
    delay = np.stack([be.batch.get_model(w).actuator_delay for w in range(N)])
    np.testing.assert_array_equal(delay, np.broadcast_to(model.actuator_delay, delay.shape))
    assert (be.qfrc_applied == 0).all()
    torch.testing.assert_close(r.total_mass, torch.full((N,), model.body_subtreemass[1],
                                                        dtype=torch.float32))
    r.reset()  # a later episode draws none of them again
    for _ in range(200):
        assert r.step_pushes(0.02).numel() == 0
        r.apply_torque_rfi()
    assert not differs() and (be.qfrc_applied == 0).all()
    a = torch.randn(N, 21, dtype=torch.float64)
    assert r.perturb_action(a) is a
    with pytest.raises(DbhlError, match="randomization row"):
        r.switch_off(["gravity"])


@pytest.mark.parametrize("make", [
    lambda: PushConfig(lin_vel_xy=(0.6, -0.6)),
    lambda: PushConfig(ang_vel=(0.8, -0.8)),
    lambda: PushConfig(lin_vel_y=(0.9, -0.9)),
    lambda: PushConfig(interval_mean_s=0.0),
    lambda: ActionDelayConfig(delay_ms=(20.0, 4.0)),
    lambda: ActionDelayConfig(delay_ms=(-1.0, 4.0)),
    lambda: KpScaleConfig(scale=(1.2, 0.8)),
    lambda: KdScaleConfig(scale=(0.0, 1.2)),
    lambda: FrictionConfig(friction=(2.0, 0.1)),
    lambda: LinkMassConfig(scale=(1.2, 0.8)),
    lambda: LoadMassConfig(mass_kg=(3.0, -1.0)),
    lambda: ComOffsetConfig(z=(0.1, -0.1)),
    lambda: TorqueRfiConfig(episode_scale=(1.5, 0.5)),
    lambda: TorqueRfiConfig(step_fraction=-0.1),
    lambda: ActionNoiseConfig(sigma=-0.03),
    lambda: RandomizationConfig(privileged_terms=("kp_scale", "mass")),
])
def test_bad_config_is_a_clear_error(make):
    with pytest.raises(DbhlError) as err:
        make()
    msg = str(err.value)
    assert "\n" not in msg and ("=" in msg or "privileged" in msg)


def test_bad_config_names_the_parameter():
    with pytest.raises(DbhlError, match=r"^kp\.scale=\(1\.2, 0\.8\) is reversed"):
        KpScaleConfig(scale=(1.2, 0.8))
    with pytest.raises(DbhlError, match=r"^action_delay\.delay_ms"):
        ActionDelayConfig(delay_ms=(20.0, 4.0))
    with pytest.raises(DbhlError, match=r"^action_noise\.sigma"):
        ActionNoiseConfig(sigma=-1.0)
    with pytest.raises(DbhlError, match="sigma"):
        multiplicative_action_noise(torch.ones(2), -0.1)


def test_checks_against_the_model(model):
    be = make_backend("cpu", model, 1, nthread=2)
    with pytest.raises(DbhlError, match="load_mass.mass_kg"):  # torso 17.8 kg x 0.8 - 20 < 0
        Randomizer(be, replace(OFF, load_mass=LoadMassConfig(mass_kg=(-20.0, 0.0)),
                               link_mass=LinkMassConfig()))
    with pytest.raises(DbhlError, match="decimation"):  # 20 ms = 4 substeps > 2
        Randomizer(be, RandomizationConfig(), decimation=2)
    Randomizer(be, RandomizationConfig(), decimation=4)


# ---- model rows ----


def test_link_masses_and_load_within_range_and_reported(model):
    cfg = _only(link_mass=LinkMassConfig(), load_mass=LoadMassConfig())
    be, r = _randomized(model, cfg)
    bodies, torso = _robot_bodies(model), model.body("torso_link").id
    nominal = model.body_mass[bodies]
    for _ in range(3):  # samples are relative to the nominal model: they never compound
        r.reset()
    ratio_cols = [model.body(b).id for b in r.ratio_body_names]
    assert r.privileged().shape == (N, 64) and len(ratio_cols) == 22
    reported = r.privileged()[:, 42:].numpy()
    for w in range(N):
        mw = be.batch.get_model(w)
        scale = r.mass_scale[w].numpy()
        load = float(r.load_mass[w, 0])
        assert (scale >= 0.8).all() and (scale <= 1.2).all() and -1.0 <= load <= 3.0
        expected = nominal * scale
        expected[bodies.tolist().index(torso)] += load
        np.testing.assert_allclose(mw.body_mass[bodies], expected, rtol=1e-6)
        # inertia scaled with the link's own factor, not with the load (a point mass at the COM)
        np.testing.assert_allclose(mw.body_inertia[bodies],
                                   model.body_inertia[bodies] * scale[:, None], rtol=1e-6)
        assert mw.body_subtreemass[bodies[0]] == pytest.approx(expected.sum(), rel=1e-6)
        assert float(r.total_mass[w]) == pytest.approx(expected.sum(), rel=1e-6)
        np.testing.assert_allclose(reported[w], mw.body_mass[ratio_cols] /
                                   model.body_mass[ratio_cols], rtol=1e-6)
    assert not np.allclose(r.mass_scale.numpy(), 1.0)


def test_cached_total_mass_follows_every_reset(model):
    """total_mass is cached between resets: after each reset (some worlds, then all) it must
    equal the robot's mass summed from the backend's per-world model, recomputed here."""
    cfg = _only(link_mass=LinkMassConfig(), load_mass=LoadMassConfig())
    be, r = _randomized(model, cfg)
    bodies = _robot_bodies(model)
    for ids in (torch.tensor([1, 3]), torch.tensor([0]), None):
        before = r.total_mass.clone()
        r.reset(ids)
        masses = be.model_field("body_mass")[:, bodies].sum(dim=1)
        torch.testing.assert_close(r.total_mass.double(), masses, rtol=1e-6, atol=0.0)
        changed = torch.arange(N) if ids is None else ids
        assert (r.total_mass[changed] != before[changed]).all()  # new draws, not a stale copy
        kept = torch.ones(N, dtype=torch.bool)
        kept[changed] = False
        assert torch.equal(r.total_mass[kept], before[kept])


def test_com_offset_moves_body_ipos_and_the_root_com(model):
    cfg = _only(com_offset=ComOffsetConfig())
    be, r = _randomized(model, cfg)
    pelvis = model.body("pelvis").id
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, model.key(HOME_KEY).id)
    mujoco.mj_forward(model, d)
    nominal_com = d.subtree_com[pelvis].copy()
    total = model.body_subtreemass[pelvis]
    off = r.com_offset.numpy()
    assert (np.abs(off) <= 0.1).all() and (np.abs(off[:, 2]) > 0).all()
    com = be.sensor("root_com").numpy()
    for w in range(N):
        np.testing.assert_allclose(be.batch.get_model(w).body_ipos[pelvis],
                                   model.body_ipos[pelvis] + off[w], rtol=0, atol=1e-6)
        # the base's frame is the world's at home: the whole-body COM moves by m_pelvis off / M
        shift = model.body_mass[pelvis] * off[w] / total
        np.testing.assert_allclose(com[w], nominal_com + shift, atol=1e-6)
    names = r.privileged_names()
    assert "com_offset/x" not in names  # not in the paper's privileged vector by default


def test_pd_gains_change_the_actuator_force(model):
    cfg = _only(kp=KpScaleConfig(), kd=KdScaleConfig())
    be, r = _randomized(model, cfg)
    kp0, kv0 = model.actuator_gainprm[:, 0], -model.actuator_biasprm[:, 2]
    kps, kds = r.kp_scale_all.numpy(), r.kd_scale_all.numpy()
    assert ((kps >= 0.8) & (kps <= 1.2)).all() and ((kds >= 0.8) & (kds <= 1.2)).all()
    for w in range(N):
        mw = be.batch.get_model(w)
        np.testing.assert_allclose(mw.actuator_gainprm[:, 0], kp0 * kps[w], rtol=1e-6)
        np.testing.assert_allclose(mw.actuator_biasprm[:, 1], -kp0 * kps[w], rtol=1e-6)
        np.testing.assert_allclose(mw.actuator_biasprm[:, 2], -kv0 * kds[w], rtol=1e-6)
    # the privileged kp/kd columns are the controlled joints' factors, in action order
    act = [[model.actuator(i).name + "_joint" for i in range(model.nu)].index(j)
           for j in r.controlled_joints]
    np.testing.assert_array_equal(r.privileged()[:, :21].numpy(), kps[:, act])
    np.testing.assert_array_equal(r.privileged()[:, 21:42].numpy(), kds[:, act])
    # a known PD error and joint velocity: force = kp s_p (ctrl - q) - kv s_d qdot (unclipped)
    q, v, c = _home(model)
    v[:, 6:] = 0.1
    be.reset(torch.arange(N), q, v, c + 0.01)
    force = be.data_field("actuator_force").numpy()
    err = (c + 0.01 - q[:, 7:]).numpy()
    expected = kp0 * kps * err - kv0 * kds * 0.1
    assert (np.abs(expected) < model.actuator_forcerange[:, 1]).all()
    np.testing.assert_allclose(force, expected, rtol=1e-6, atol=1e-6)
    assert not np.allclose(force[0], force[1])


def test_reported_values_describe_each_world(model):
    """A single MjData of a model edited with the reported values follows world w exactly."""
    be, r = _randomized(model, RandomizationConfig(), seed=3)
    bodies = _robot_bodies(model)
    pelvis = model.body("pelvis").id
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] >= pelvis
             and model.geom_contype[g]]
    rng = np.random.default_rng(0)
    u = model.key_ctrl[0] + rng.uniform(-0.1, 0.1, model.nu)
    be.ctrl[:] = torch.from_numpy(u)
    for _ in range(30):
        be.step(1)
    for w in (0, 2):
        mw = model.__copy__()
        scale = r.mass_scale[w].numpy()
        mw.body_mass[bodies] *= scale
        mw.body_mass[model.body("torso_link").id] += float(r.load_mass[w, 0])
        mw.body_inertia[bodies] *= scale[:, None]
        mw.body_ipos[pelvis] += r.com_offset[w].numpy()
        mw.geom_friction[geoms, 0] = float(r.friction[w, 0])
        mw.actuator_gainprm[:, 0] *= r.kp_scale_all[w].numpy()
        mw.actuator_biasprm[:, 1] *= r.kp_scale_all[w].numpy()
        mw.actuator_biasprm[:, 2] *= r.kd_scale_all[w].numpy()
        mw.actuator_delay[:] = float(r.delay_s[w, 0])  # MuJoCo's own delay, in whole substeps
        d = mujoco.MjData(mw)
        mujoco.mj_setConst(mw, d)
        mujoco.mj_resetDataKeyframe(mw, d, model.key(HOME_KEY).id)
        for i in range(mw.nu):  # the ctrl held before the episode fills the delay's history
            n = int(mw.actuator_history[i, 0])
            mujoco.mj_initCtrlHistory(mw, d, i, None, np.full((n, 1), d.ctrl[i]))
        d.ctrl[:] = u
        for _ in range(30):
            mujoco.mj_step(mw, d)
        np.testing.assert_allclose(be.qpos[w].numpy(), d.qpos, atol=1e-6)


def test_friction_sets_every_robot_contact_and_changes_sliding(model):
    be, r = _randomized(model, _only(friction=FrictionConfig()))
    pelvis = model.body("pelvis").id
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] >= pelvis
             and model.geom_contype[g]]
    f = r.friction[:, 0].numpy()
    assert ((f >= 0.1) & (f <= 2.0)).all() and len(set(f.tolist())) == N
    for w in range(N):
        mw = be.batch.get_model(w)
        np.testing.assert_array_equal(mw.geom_friction[geoms, 0], f[w])
        np.testing.assert_array_equal(mw.geom_friction[geoms, 1:], model.geom_friction[geoms, 1:])
        d = mujoco.MjData(mw)
        mujoco.mj_resetDataKeyframe(mw, d, model.key(HOME_KEY).id)
        mujoco.mj_forward(mw, d)
        assert d.ncon > 0  # the robot geom's priority makes its friction the contact's
        np.testing.assert_allclose(d.contact.friction[: d.ncon, 0], f[w])
    # physically: two worlds slid forward at 1 m/s, one at friction 0.1, one at 2.0
    be2 = make_backend("cpu", model, 2, nthread=2)
    Randomizer(be2, _only(friction=FrictionConfig(friction=(0.1, 0.1)))).reset(torch.tensor([0]))
    Randomizer(be2, _only(friction=FrictionConfig(friction=(2.0, 2.0)))).reset(torch.tensor([1]))
    q, v, c = _home(model, 2)
    v[:, 0] = 1.0
    be2.reset(torch.arange(2), q, v, c)
    x0 = be2.sensor("left_sole_pos")[:, 0].clone()
    be2.step(20)
    slid = (be2.sensor("left_sole_pos")[:, 0] - x0).numpy()
    assert slid[0] > 3 * slid[1] and slid[0] > 0.02


# ---- per-step rows ----


def test_pushes_kick_the_base_at_their_times(model):
    be, r = _randomized(model, _only(push=PushConfig()))
    pelvis = model.body("pelvis").id
    # world 3's base is turned 90 deg about z: its push must still be the world-frame draw
    half = math.pi / 4
    be.qpos[3, 3:7] = torch.tensor([math.cos(half), 0.0, 0.0, math.sin(half)])
    be.forward()
    cvel0 = be.data_field("cvel")[:, pelvis, :3].clone()
    qvel0 = be.qvel.clone()
    p = r.pushes
    p.time_left[:] = torch.tensor([0.01, 1.0, 2.0, 0.015], dtype=torch.float64)
    ids = r.step_pushes(0.02)
    assert ids.tolist() == [0, 3] and p.count.tolist() == [1, 0, 0, 1]
    assert (p.time_left[ids] > -0.02).all() and (p.time_left[[1, 2]] < 2.0).all()
    be.forward()
    kick = p.last_push[ids]
    assert (kick[:, :2].abs() <= 0.6).all() and (kick[:, 2] == 0).all()
    assert (kick[:, 3:].abs() <= 0.8).all() and (kick.abs() > 0).any(dim=1).all()
    torch.testing.assert_close(be.qvel[ids, :3] - qvel0[ids, :3], kick[:, :3].double())
    # world angular velocity of the base changed by exactly the drawn Δω
    torch.testing.assert_close(be.data_field("cvel")[ids, pelvis, :3] - cvel0[ids],
                               kick[:, 3:].double())
    torch.testing.assert_close(be.qvel[[1, 2]], qvel0[[1, 2]])
    r.reset(torch.tensor([0]))
    assert (p.last_push[0] == 0).all() and p.time_left[0] > 0


def test_a_sideways_range_of_its_own_draws_the_y_kicks_alone(model):
    """lin_vel_y set: world y's Δv comes from it, x still from lin_vel_xy; MuJoCo's base
    velocity moves by exactly that."""
    cfg = PushConfig(lin_vel_xy=(-0.1, 0.1), lin_vel_y=(0.7, 0.9), ang_vel=(0.0, 0.0))
    be, r = _randomized(model, _only(push=cfg))
    qvel0 = be.qvel.clone()
    r.pushes.time_left[:] = 0.01
    ids = r.step_pushes(0.02)
    assert ids.tolist() == list(range(be.num_worlds))
    kick = r.pushes.last_push
    assert (kick[:, 0].abs() <= 0.1).all() and ((kick[:, 1] >= 0.7) & (kick[:, 1] <= 0.9)).all()
    torch.testing.assert_close(be.qvel[:, :3] - qvel0[:, :3], kick[:, :3].double())


def test_push_intervals_average_the_configured_mean(model):
    gen = torch.Generator().manual_seed(0)
    draws = sample_push_intervals(200_000, 6.0, generator=gen, device=torch.device("cpu"),
                                  dtype=torch.float64)
    assert draws.mean().item() == pytest.approx(6.0, rel=0.02)
    assert draws.std().item() == pytest.approx(6.0, rel=0.02)  # exponential: std = mean
    n, dt, steps = 1024, 0.02, 12_000  # 240 s per world, ~41k pushes: 0.5 % noise
    be = make_backend("cpu", model, n, nthread=2)
    p = PushScheduler(be, PushConfig(), generator=gen)
    for _ in range(steps):
        p.step(dt)
    mean_interval = n * steps * dt / p.count.sum().item()
    assert mean_interval == pytest.approx(6.0, rel=0.02)


def test_action_delay_sampling_and_target(model):
    dt = 0.005
    ms = torch.tensor([4.0, 7.4, 7.6, 12.4, 12.6, 17.4, 17.6, 20.0], dtype=torch.float64)
    assert delay_substeps(ms / 1e3, dt).tolist() == [1, 1, 2, 2, 3, 3, 4, 4]
    assert delay_substeps(torch.tensor([0.0075]), dt).item() == 2  # halves round up
    be = make_backend("cpu", model, 256, nthread=2)
    r = Randomizer(be, _only(action_delay=ActionDelayConfig()))
    r.reset()
    counts = torch.bincount(r.delay[:, 0], minlength=5).tolist()
    assert counts[0] == 0 and all(c > 0 for c in counts[1:])
    torch.testing.assert_close(r.delay_s, r.delay.float() * dt)
    # the previous target for the first `delay` substeps, then the new one
    old, new = torch.zeros(256, 27), torch.ones(256, 27)
    for k in range(4):
        t = r.delayed_target(old, new, k)
        torch.testing.assert_close(t, (k >= r.delay).float().expand(-1, 27))
    t = delayed_target(old[:2], new[:2], torch.tensor([[0], [4]]), 0)
    assert t[0].eq(1).all() and t[1].eq(0).all()


def test_torque_rfi_is_bounded_and_on_the_hinges_only(model):
    be, r = _randomized(model, _only(torque_rfi=TorqueRfiConfig()))
    s = r.rfi_scale[:, 0]
    assert ((s >= 0.5) & (s <= 1.5)).all()
    limit = torch.from_numpy(model.actuator_forcerange[:, 1].copy())
    dofs = torch.from_numpy(model.jnt_dofadr[model.actuator_trnid[:, 0]].copy())
    r.apply_torque_rfi()
    first = be.qfrc_applied.clone()
    tau = first[:, dofs]
    assert (tau.abs() <= 0.1 * s[:, None] * limit + 1e-12).all()
    assert (tau.abs() <= 0.15 * limit).all() and (tau != 0).all()
    assert (first[:, :6] == 0).all()  # the free joint gets no injection
    r.apply_torque_rfi()
    assert not torch.equal(be.qfrc_applied, first)  # a fresh draw each call
    # over many draws the bound is reached: U(-1, 1) x 0.1 x τ_rfi x limit
    peak = torch.stack([(r.apply_torque_rfi(), be.qfrc_applied[:, dofs].abs())[1]
                        for _ in range(200)]).amax(0)
    assert (peak > 0.09 * s[:, None] * limit).all()
    # controlled joints only: the six wrists stay free of it
    be2, r2 = _randomized(model, _only(torque_rfi=TorqueRfiConfig(controlled_only=True)))
    r2.apply_torque_rfi()
    wrists = [i for i in range(model.nu) if "wrist" in model.actuator(i).name]
    assert len(wrists) == 6 and (be2.qfrc_applied[:, dofs[wrists]] == 0).all()
    assert (be2.qfrc_applied[:, dofs].ne(0).sum(1) == 21).all()


def test_action_noise_is_multiplicative():
    gen = torch.Generator().manual_seed(1)
    a = torch.linspace(-2.0, 2.0, 21, dtype=torch.float64).repeat(20_000, 1)
    noisy = multiplicative_action_noise(a, 0.03, generator=gen)
    rel = (noisy - a)[:, a[0] != 0] / a[:, a[0] != 0]
    assert rel.mean().abs().item() < 1e-3
    torch.testing.assert_close(rel.std(0), torch.full_like(rel.std(0), 0.03), rtol=0.03, atol=0)
    torch.testing.assert_close((noisy - a).std(0), 0.03 * a[0].abs(), rtol=0.03, atol=1e-12)
    assert torch.equal(multiplicative_action_noise(a, 0.0), a)


# ---- the privileged vector ----


def test_privileged_layout_and_extra_terms(model):
    be, r = _randomized(model)
    names = r.privileged_names()
    assert r.privileged_dim == 64 == len(names) == r.privileged().shape[1]
    assert names[0] == "kp_scale/left_hip_yaw_joint" and names[21] == "kd_scale/left_hip_yaw_joint"
    assert names[42] == "link_mass_ratio/pelvis" and names[-1] == "link_mass_ratio/right_elbow_link"
    extra = replace(RandomizationConfig(), privileged_terms=(
        "kp_scale", "kd_scale", "link_mass_ratio", "load_mass", "com_offset", "friction", "delay",
        "rfi_scale"))
    be, r = _randomized(model, extra)
    p, names = r.privileged(), r.privileged_names()
    assert p.shape == (N, 71) and len(names) == 71
    torch.testing.assert_close(p[:, names.index("friction")], r.friction[:, 0])
    torch.testing.assert_close(p[:, names.index("com_offset/z")], r.com_offset[:, 2])
    torch.testing.assert_close(p[:, names.index("delay")], r.delay_s[:, 0])


def test_seeded_and_subset_resets(model):
    _, a = _randomized(model, seed=7)
    _, b = _randomized(model, seed=7)
    torch.testing.assert_close(a.privileged(), b.privileged())
    be, r = _randomized(model, seed=7)
    before = r.privileged().clone()
    mass_before = be.model_field("body_mass").clone()
    r.reset(torch.tensor([1, 2]))
    after = r.privileged()
    torch.testing.assert_close(after[[0, 3]], before[[0, 3]])
    assert not torch.allclose(after[[1, 2]], before[[1, 2]])
    torch.testing.assert_close(be.model_field("body_mass")[[0, 3]], mass_before[[0, 3]])
    r.reset(torch.tensor([False, False, False, True]))  # a mask works too
    assert not torch.allclose(r.privileged()[3], after[3])
