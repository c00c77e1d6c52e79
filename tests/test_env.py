"""The DBHL environment: VecEnv contract, reward vector, terminations, resets, curriculum."""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pytest
import torch
from conftest import feet_collide

from dbhl.errors import DbhlError
from dbhl.robot.build import ROOT, SOLE_SITES
from dbhl.task import rewards
from dbhl.task.config import DEFAULT_WEIGHTS
from dbhl.task.env import DbhlEnv
from dbhl.task.momentum import capture_point
from dbhl.task.randomization import RandomizationConfig
from dbhl.task.registry import make_task_config, task_names

N = 16


@pytest.fixture(scope="module")
def env() -> DbhlEnv:
    return DbhlEnv(make_task_config("dbhl", num_envs=N, seed=3))


def _random(env, scale=0.8, seed=0):
    g = torch.Generator().manual_seed(seed)
    return lambda: scale * torch.randn(env.num_envs, env.num_actions, generator=g)


def test_vecenv_contract(env):
    obs = env.get_observations()
    assert obs["policy"].shape == (N, 279) and obs["critic"].shape == (N, 279 + 70 + 187)
    obs, rew, dones, extras = env.step(torch.zeros(N, env.num_actions))
    assert rew.shape == (N,) and dones.shape == (N,) and extras["time_outs"].shape == (N,)
    terms = extras["reward_terms"]
    assert terms.shape == (N, len(extras["reward_names"])) == (N, 21)
    torch.testing.assert_close(terms.sum(dim=1), rew)
    assert set(extras["zmp"]) == {"distance", "point", "p_csp", "valid"}
    assert env.num_actions == 21 and env.max_episode_length == 1000


def test_every_default_reward_term_has_a_weight_and_a_function():
    assert tuple(DEFAULT_WEIGHTS) == rewards.DBHL_TERMS
    assert set(rewards.DBHL_TERMS) <= set(rewards.REWARD_TERMS)
    # Table III: 3 task + 8 gait + 9 regularization, all on; + alive (off) and termination
    # + stand_still, path_offset, capture_point and capture_stance (not in the paper, off)
    assert len(DEFAULT_WEIGHTS) == 26
    assert [k for k, w in DEFAULT_WEIGHTS.items() if w == 0] == [
        "stand_still", "path_offset", "capture_point", "capture_stance", "alive"]
    assert DEFAULT_WEIGHTS["termination"] < 0


def test_reward_terms_carry_signal_in_a_random_rollout(env):
    """Under random actions every term but the (scripted, below) collision term moves."""
    act = _random(env)
    seen = torch.zeros(len(env.reward_names))
    for _ in range(60):
        _, _, _, extras = env.step(act())
        seen += (extras["reward_terms"] != 0).float().sum(0)
    quiet = {n for n, s in zip(env.reward_names, seen, strict=True) if s == 0}
    assert quiet <= {"collision", "feet_edge_distance"}, quiet


def test_sim_leg_collision_reaches_the_training_model():
    cfg = make_task_config("dbhl", num_envs=1, track="flat_0.35")
    for on in (False, True):
        m = DbhlEnv(replace(cfg, sim=replace(cfg.sim, leg_collision=on))).model
        assert feet_collide(m) == on


def test_collision_term_counts_body_contacts():
    env = DbhlEnv(make_task_config("dbhl", num_envs=2, track="flat_0.35"))
    q = env.sim.qpos.clone()
    q[1, 2] = 0.55  # pelvis low: the legs (thighs/shanks) press into the platform
    env.sim.reset(torch.tensor([1]), q[1:2], torch.zeros(1, env.model.nv))
    s = env.reader.read(env.sim)
    counts = rewards.collision(env._reward_context(s))
    assert counts[0] == 0 and counts[1] >= 1


def test_path_offset_is_measured_from_the_path_centreline_the_terrain_has():
    """Pelvis moved sideways on the 0.35 m path: the term equals the shift, and the terrain's
    own edge distance at the pelvis is the half width minus it (independent geometry)."""
    env = DbhlEnv(make_task_config("dbhl", num_envs=3, track="flat_0.35"))
    q = env.sim.qpos.clone()
    shift = torch.tensor([0.0, 0.06, -0.11])
    q[:, 0] += 1.5  # off the start platform (the spawn is 0.5 m before the path) onto the path
    q[:, 1] += shift
    env.sim.reset(torch.arange(3), q, torch.zeros(3, env.model.nv))
    s = env.reader.read(env.sim)
    offset = rewards.path_offset(env._reward_context(s))
    torch.testing.assert_close(offset, shift.abs(), atol=1e-5, rtol=0)
    edge = env.queries.edge_distance(s.base_pos[:, :2])
    torch.testing.assert_close(edge + offset, torch.full((3,), 0.175), atol=1e-4, rtol=0)


def _capture_point_by_hand(env: DbhlEnv, q: torch.Tensor, qd: torch.Tensor):
    """Per world: the linear inverted pendulum's capture point p_com + v sqrt(h / g) (x, y) from
    MuJoCo's own whole-body CoM and the free joint's velocity (every body translating at it),
    h the CoM's height above the lower sole, and the sole sites' positions."""
    m, d = env.model, mujoco.MjData(env.model)
    g = -float(m.opt.gravity[2])
    for qi, qdi in zip(q, qd, strict=True):
        d.qpos[:], d.qvel[:] = qi.double().numpy(), qdi.double().numpy()
        mujoco.mj_forward(m, d)
        com = d.body(ROOT).subtree_com
        soles = [d.site(name).xpos.copy() for name in SOLE_SITES.values()]
        h = com[2] - min(p[2] for p in soles)
        yield com[:2] + d.qvel[:2] * np.sqrt(h / g), soles


def test_capture_point_term_against_the_pendulum_by_hand():
    """The robot translated sideways at v on the 0.35 m path (centreline y = 0): MuJoCo's own
    whole-body CoM, its height above the lower sole h, and the linear inverted pendulum by hand,
    y_cp = y_com + v sqrt(h / g), then the 0.175 m half width and the 0.05 m margin."""
    env = DbhlEnv(make_task_config("dbhl", num_envs=4, track="flat_0.35"))
    q = env.sim.qpos.clone()
    q[:, 0] += 1.5  # onto the path
    v = torch.tensor([0.0, 0.3, -0.6, 2.0])
    qd = torch.zeros(4, env.model.nv)
    qd[:, 1] = v  # the free joint's world-frame linear velocity: every body moves at v
    env.sim.reset(torch.arange(4), q, qd)
    s = env.reader.read(env.sim)
    term = rewards.capture_point(env._reward_context(s))

    expected = [min(max(0.05 - (0.175 - abs(cp[1])), 0.0), 0.3)
                for cp, _ in _capture_point_by_hand(env, q, qd)]
    expected = torch.tensor(expected, dtype=term.dtype)
    assert expected[0] == 0 and expected[1] == 0  # inside the margin: no penalty
    assert 0 < expected[2] < 0.3 and expected[3] == 0.3  # past it; clipped
    torch.testing.assert_close(term, expected, atol=2e-3, rtol=0)


def test_capture_stance_term_against_the_pendulum_by_hand():
    """The robot translated sideways at v, and one world turned to face +y: each standing sole's
    sideways distance (the robot's own frame) from the pendulum's capture point by hand, from
    MuJoCo's whole-body CoM and sole sites, beyond the 0.06 m reach, clipped at 0.3 m. The
    nominal model: the randomized masses move the worlds' CoM by millimetres."""
    env = DbhlEnv(replace(make_task_config("dbhl", num_envs=4, track="flat_0.35"),
                          randomization=RandomizationConfig.off()))
    q = env.sim.qpos.clone()
    q[:, 0] += 1.5
    q[3, 3:7] = torch.tensor([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])  # yaw +90°
    v = torch.tensor([0.0, 0.3, 2.0, 0.0])
    qd = torch.zeros(4, env.model.nv)
    qd[:, 1] = v
    env.sim.reset(torch.arange(4), q, qd)
    s = env.reader.read(env.sim)
    ctx = env._reward_context(s)
    term = rewards.capture_stance(ctx)
    contact = ctx.contact.numpy()  # the env's touch sensors (both soles in world 1 and 3)
    assert contact[1].all() and contact[3].all()

    expected = []
    for i, (cp, soles) in enumerate(_capture_point_by_hand(env, q, qd)):
        # sideways in the robot's frame: world y facing +x, world -x facing +y
        side = [(p[1] - cp[1]) if i < 3 else -(p[0] - cp[0]) for p in soles]
        expected.append(sum(min(max(abs(y) - 0.06, 0.0), 0.3) * c
                            for y, c in zip(side, contact[i], strict=True)))
    expected = torch.tensor(expected, dtype=term.dtype)
    assert expected[3] > 0.02  # the standing stance is wider than 0.12 m (in world y: ~0)
    assert expected[1] > expected[3]  # the outer sole further from a capture point off-centre
    assert expected[2] == pytest.approx(0.3 * contact[2].sum())  # past 0.36 m: clipped
    torch.testing.assert_close(term, expected, atol=5e-4, rtol=0)


def test_capture_point_term_is_zero_on_planar_tiles(env):
    env._reset(torch.arange(N))  # every world at its spawn, on its start platform
    q = env.sim.qpos.clone()
    qd = torch.zeros(N, env.model.nv)
    qd[:, 1] = 3.2  # a capture point ~0.97 m to the side, inside the 2 m tile: past the start
    # platform of a path tile, and within the margin of a planar tile's own outline
    env.sim.reset(torch.arange(N), q, qd)
    s = env.reader.read(env.sim)
    term = rewards.capture_point(env._reward_context(s))
    planar = torch.as_tensor(env.terrain.kinds[env.env_levels, env.env_cols] == "planar")
    assert planar.any() and (~planar).any()
    cp = capture_point(s.com, s.com_vel, s.sole_pos)
    assert (env.queries.edge_distance(cp)[planar] < 0.05).all()
    assert (term[planar] == 0).all() and (term[~planar] > 0).all()


def test_path_offset_is_zero_on_planar_tiles(env):
    env._reset(torch.arange(N))
    q = env.sim.qpos.clone()
    q[:, 1] += 0.05
    env.sim.reset(torch.arange(N), q, torch.zeros(N, env.model.nv))
    s = env.reader.read(env.sim)
    offset = rewards.path_offset(env._reward_context(s))
    planar = torch.as_tensor(env.terrain.kinds[env.env_levels, env.env_cols] == "planar")
    assert planar.any() and (~planar).any()  # both kinds among the 16 worlds
    assert (offset[planar] == 0).all()
    torch.testing.assert_close(offset[~planar], torch.full((int((~planar).sum()),), 0.05),
                               atol=1e-5, rtol=0)


def test_stand_still_is_the_pelvis_speed_while_asked_to_stand():
    """Pelvis given a horizontal velocity through MuJoCo's free joint (world frame, the pelvis
    yawed): at a zero command the term is that speed, whatever the yaw; below the moving
    threshold too; at a walking command it is 0."""
    import math

    env = DbhlEnv(make_task_config("dbhl", num_envs=4, track="flat_0.35"))
    q = env.sim.qpos.clone()
    yaw = 0.6
    q[:, 3:7] = torch.tensor([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    v = torch.zeros(4, env.model.nv)
    v[:, :2] = torch.tensor([[0.12, -0.05], [0.0, 0.0], [-0.3, 0.4], [0.12, -0.05]])
    env.sim.reset(torch.arange(4), q, v)
    env.command[:] = torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.05, 0.0, 0.0],
                                   [0.5, 0.0, 0.0]])
    s = env.reader.read(env.sim)
    term = rewards.stand_still(env._reward_context(s))
    torch.testing.assert_close(term, torch.tensor([0.13, 0.0, 0.5, 0.0]), atol=1e-5, rtol=0)


def test_stand_still_grace_frees_the_steps_after_a_push():
    """With a 1 s grace the term is 0 in the second after a kick (PushScheduler's own clock,
    advanced by its control steps) and the pelvis speed otherwise: before any kick, and again
    after the second and after a new episode; with no grace it charges always."""
    cfg = make_task_config("dbhl", num_envs=4, track="flat_0.35")
    env = DbhlEnv(replace(cfg, rewards=replace(cfg.rewards, stand_still_grace=1.0)))
    pushes, ids = env.randomizer.pushes, torch.arange(4)
    pushes.time_left[:] = 1e9  # no scheduled kick: only the scripted ones below
    pushes.push(torch.tensor([0, 1, 3]))
    pushes.step(0.6)
    pushes.push(torch.tensor([1]))
    pushes.reset(torch.tensor([3]))  # a new episode forgets its kicks
    pushes.step(0.5)  # since the last kick: 1.1 s, 0.5 s, never, never
    v = torch.zeros(4, env.model.nv)
    v[:, :2] = torch.tensor([[0.12, -0.05], [0.3, 0.4], [0.0, -0.2], [-0.6, 0.8]])
    env.sim.reset(ids, env.sim.qpos.clone(), v)  # MuJoCo's free-joint velocity, world frame
    env.command[:] = 0.0
    term = rewards.stand_still(env._reward_context(env.reader.read(env.sim)))
    torch.testing.assert_close(term, torch.tensor([0.13, 0.0, 0.2, 1.0]), atol=1e-5, rtol=0)
    env.cfg = replace(env.cfg, rewards=replace(env.cfg.rewards, stand_still_grace=0.0))
    term = rewards.stand_still(env._reward_context(env.reader.read(env.sim)))
    torch.testing.assert_close(term, torch.tensor([0.13, 0.5, 0.2, 1.0]), atol=1e-5, rtol=0)
    with pytest.raises(DbhlError, match="stand_still_grace"):
        replace(cfg.rewards, stand_still_grace=-1.0)


def test_unstable_worlds_are_reset_and_counted(env):
    env.sim.qvel[2, 0] = float("nan")
    obs, rew, dones, extras = env.step(torch.zeros(N, env.num_actions))
    assert dones[2] == 1 and extras["time_outs"][2] == 0
    assert env.unstable_total >= 1 and extras["log"]["Sim/unstable_total"] >= 1
    assert torch.isfinite(obs["policy"]).all() and torch.isfinite(rew).all()


def test_time_out_is_flagged_for_bootstrapping():
    env = DbhlEnv(make_task_config("dbhl", num_envs=2, track="flat_0.35"))
    env.episode_length_buf[:] = env.max_episode_length - 1
    _, _, dones, extras = env.step(torch.zeros(2, env.num_actions))
    standing = dones.bool() & ~extras["time_outs"].bool()
    assert extras["time_outs"].sum() >= 1 and not standing.any()


def test_spawn_and_commands(env):
    env._reset(torch.arange(N))
    s = env.reader.read(env.sim)
    torch.testing.assert_close(s.base_pos[:, :2], env.env_origins[:, :2])
    c = env.command
    assert ((c[:, 0] >= -0.5) & (c[:, 0] <= 1.0)).all() and (c[:, 1].abs() <= 0.2).all()
    # the yaw-rate command turns the robot back to +x, clipped at 1 rad/s
    yaw = torch.tensor([0.0, 0.5, -3.0])
    torch.testing.assert_close(env._yaw_rate_command(yaw), torch.tensor([0.0, -0.25, 1.0]))


def test_curriculum_moves_levels_legged_gym_style(env):
    ids = torch.arange(3)
    env.env_levels[ids] = torch.tensor([4, 4, 19])
    env.command[ids, :2] = torch.tensor([[0.5, 0.0], [1.0, 0.0], [0.5, 0.0]])
    pos = env.state.base_pos.clone()
    pos[ids, :2] = env.env_origins[ids, :2] + torch.tensor([[6.0, 0], [1.0, 0], [6.0, 0]])
    env.state.base_pos = pos
    env._update_levels(ids)
    assert env.env_levels[0] == 5  # walked 6 m > half the 10 m tile: up
    assert env.env_levels[1] == 3  # 1 m < half of the 20 m asked: down
    assert 0 <= env.env_levels[2] < 20  # past the last level: a random one


def test_variants_are_registered_and_differ():
    assert {"dbhl", "dbhl-no-upper", "urg", "dbhl-no-zmp", "dbhl-noise-0",
            "dbhl-noise-0.1"} <= set(task_names())
    legs = DbhlEnv(make_task_config("dbhl-no-upper", num_envs=2, track="flat_0.35"))
    assert legs.num_actions == 12
    assert legs.get_observations()["policy"].shape == (2, 279)  # same contract, last action 21
    assert make_task_config("dbhl-no-zmp").rewards.weights["zmp"] == 0.0
    assert make_task_config("dbhl-noise-0.1").randomization.action_noise.sigma == 0.1


def test_bad_input(env):
    with pytest.raises(DbhlError, match="task"):
        make_task_config("walk")
    with pytest.raises(DbhlError, match="actions have shape"):
        env.step(torch.zeros(N, 3))


def test_contract_describes_the_observations_and_actions(env):
    import json

    c = json.loads(json.dumps(env.contract()))  # JSON-serialisable
    obs = env.get_observations()
    for group, layout in c["observations"].items():
        assert layout[-1]["stop"] == obs[group].shape[1]
        assert [e["start"] for e in layout[1:]] == [e["stop"] for e in layout[:-1]]
    names = [e["name"] for e in c["observations"]["policy"]]
    assert names == ["command", "joint_pos", "joint_vel", "base_ang_vel", "projected_gravity",
                     "last_action"]
    assert c["actions"]["joints"] == list(env.action_joints) and len(c["joints"]) == 27
    assert c["control_dt"] == 0.02 and c["actions"]["scale"] == 0.25


def test_terrain_probe_after_resets_equals_a_fresh_one(env):
    """After resets only the reset worlds' probe is recomputed; it must equal a full probe."""
    act, resets = _random(env, scale=1.0, seed=5), 0
    for _ in range(40):
        _, _, dones, _ = env.step(act())
        resets += int(dones.sum())
        cached, full = env.probe(env.state), env._probe_rows(env.state, None)
        for k in vars(full):
            torch.testing.assert_close(getattr(cached, k), getattr(full, k))
    assert resets > 0


def test_step_runs_single_threaded_and_restores_the_setting(env):
    """With the CPU backend a step runs torch on one thread (the physics pool has the cores)
    and gives the caller's thread count back afterwards, also when the step raises."""
    seen = []
    step = env.sim.step
    env.sim.step = lambda *a, **k: (seen.append(torch.get_num_threads()), step(*a, **k))[1]
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        env.step(torch.zeros(N, env.num_actions))
        assert seen == [1] and torch.get_num_threads() == 2
        with pytest.raises(DbhlError):
            env.step(torch.zeros(N + 1, env.num_actions))
        assert torch.get_num_threads() == 2
    finally:
        env.sim.step = step
        torch.set_num_threads(before)
