"""The Unitree RL Gym (URG) baseline: config, gait clock, observations, rewards, registration."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch

from dbhl.errors import DbhlError
from dbhl.task import urg as urg_lib
from dbhl.task.config import SimConfig
from dbhl.task.env import DbhlEnv
from dbhl.task.observations import HEIGHT_SCAN
from dbhl.task.observe import OBSERVATION_SETS
from dbhl.task.registry import make_task_config
from dbhl.task.rewards import REWARD_TERMS, RewardContext
from dbhl.task.symmetry import ObsMirror
from dbhl.task.urg import (
    GAIT_PHASE,
    GaitConfig,
    UrgObservationConfig,
    in_stance,
    leg_phases,
    phase_features,
    urg,
)

N = 4
GAIT = GaitConfig()


def _env(**obs_overrides) -> DbhlEnv:
    cfg = replace(urg(), num_envs=N, track="flat_0.35", seed=1)
    if obs_overrides:
        cfg = replace(cfg, observations=replace(cfg.observations, **obs_overrides))
    return DbhlEnv(cfg)


@pytest.fixture(scope="module")
def env() -> DbhlEnv:
    return _env()


def _random(env: DbhlEnv, scale: float = 0.8, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    return lambda: scale * torch.randn(env.num_envs, env.num_actions, generator=g)


def _ctx(env: DbhlEnv, **fields) -> RewardContext:
    """The env's reward context at its current state, with some fields replaced."""
    return replace(env._reward_context(env.state), **fields)


# ---------------------------------------------------------------- config and registration


def test_registration_of_terms_and_observation_set():
    assert OBSERVATION_SETS["urg"] is urg_lib.UrgObservations
    for name, fn in urg_lib.URG_REWARD_TERMS.items():
        assert name.startswith("urg_") and REWARD_TERMS[name] is fn
    assert set(urg_lib.URG_WEIGHTS) <= set(REWARD_TERMS)
    urg_lib.register()  # idempotent
    assert REWARD_TERMS["urg_contact"] is urg_lib.urg_contact


def test_task_config_matches_the_urg_description():
    cfg = urg()
    assert cfg.name == "urg" and cfg.observation_set == "urg"
    assert cfg.control.action_scale == 0.25 and len(cfg.control.action_joints) == 12
    assert all(("hip" in j or "knee" in j or "ankle" in j) for j in cfg.control.action_joints)
    assert cfg.sim == SimConfig()  # DBHL's dt 0.005 x 4, 50 Hz
    assert cfg.randomization == make_task_config("dbhl").randomization  # DBHL's DR
    assert cfg.commands == make_task_config("dbhl").commands
    r = cfg.rewards
    assert r.only_positive and r.tracking_sigma == 0.25 and r.base_height_target == 1.0
    assert r.swing_height == 0.08 and r.swing_origin_above_sole == pytest.approx(0.045)
    assert len(r.weights) == 15 and all(w != 0 for w in r.weights.values())
    # the 17 URG terms: tracking x2, lin_vel_z, ang_vel_xy, orientation, base_height, dof_acc,
    # dof_vel, action_rate, dof_pos_limits, alive, hip_pos, contact_no_vel, feet_swing_height,
    # contact (feet_air_time and collision have weight 0 in URG)
    reused = {"lin_vel_tracking", "ang_vel_tracking", "orientation", "base_height"}
    assert reused <= set(r.weights)
    assert {"joint_velocity", "joint_position_limit"}.isdisjoint(r.weights)  # 27 joints: no
    assert cfg.observations.history == 1 and not cfg.observations.actor_height_field


def test_wrong_observation_config_and_gait_are_rejected():
    from dbhl.task.observations import ObservationConfig

    with pytest.raises(DbhlError, match="UrgObservationConfig"):
        DbhlEnv(replace(urg(), num_envs=1, track="flat_0.35",
                        observations=ObservationConfig()))
    with pytest.raises(DbhlError, match="stance_fraction"):
        GaitConfig(stance_fraction=1.0)
    with pytest.raises(DbhlError, match="period"):
        GaitConfig(period=0.0)


# ---------------------------------------------------------------- gait clock


def test_leg_phases_offset_by_half_a_period_and_stance_fraction():
    t = torch.linspace(0.0, 4 * GAIT.period, 8001)[:-1]
    ph = leg_phases(t, GAIT)
    assert ((ph >= 0) & (ph < 1)).all()
    torch.testing.assert_close(torch.remainder(ph[:, 1] - ph[:, 0], 1.0),
                               torch.full_like(t, 0.5), atol=1e-5, rtol=0)
    # the right leg at t is the left leg half a period later
    later = leg_phases(t + 0.5 * GAIT.period, GAIT)
    gap = torch.remainder(later[:, 0] - ph[:, 1] + 0.5, 1.0) - 0.5  # circular difference
    assert gap.abs().max() < 1e-5
    stance = in_stance(ph, GAIT).float().mean(0)
    torch.testing.assert_close(stance, torch.full((2,), 0.55), atol=1e-3, rtol=0)
    assert leg_phases(torch.tensor([0.2]), GAIT)[0].tolist() == pytest.approx([0.25, 0.75])


def test_phase_features_and_their_mirror():
    t = torch.tensor([0.0, 0.2, 0.33])
    f = phase_features(t, GAIT)
    angle = 2 * math.pi * t / GAIT.period
    torch.testing.assert_close(f, torch.stack([torch.sin(angle), torch.cos(angle)], 1))
    # swapping the legs = shifting the left phase by half a period = negating sin and cos
    torch.testing.assert_close(phase_features(t + 0.5 * GAIT.period, GAIT), -f, atol=1e-6,
                               rtol=0)


# ---------------------------------------------------------------- observations


def test_env_steps_with_urg_dims(env):
    obs = env.get_observations()
    assert obs["policy"].shape == (N, 47) and obs["critic"].shape == (N, 50 + 187)
    assert env.num_actions == 12
    o, rew, dones, extras = env.step(torch.zeros(N, 12))
    assert rew.shape == (N,) and dones.shape == (N,) and torch.isfinite(o["critic"]).all()
    assert extras["reward_names"] == list(urg_lib.URG_WEIGHTS)
    names = [t["name"] for t in env.observations.layouts()["policy"]]
    assert names == ["base_ang_vel", "projected_gravity", "command", "joint_pos", "joint_vel",
                     "last_action", GAIT_PHASE]
    critic = [t["name"] for t in env.observations.layouts()["critic"]]
    assert critic == [*names, "base_lin_vel", HEIGHT_SCAN]


def test_critic_starts_with_the_clean_actor_observation():
    env = _env()
    env.observations.manager.eval()  # no actor noise
    o = env.observations.compute(env.state)
    torch.testing.assert_close(o["critic"][:, :47], o["policy"])


def test_actor_observation_values(env):
    env.step(_random(env)())
    s, o = env.state, env.get_observations()["policy"]
    legs = env.action_ids
    t = env.episode_length_buf.float() * env.dt
    torch.testing.assert_close(o[:, 45:47], phase_features(t, GAIT))
    torch.testing.assert_close(o[:, 33:45], env.actions)
    cmd = env.command * torch.tensor([2.0, 2.0, 0.25])
    torch.testing.assert_close(o[:, 6:9], cmd)
    # noisy terms stay within noise x scale of the clean value
    dq = s.qd[:, legs] * 0.05
    assert (o[:, 21:33] - dq).abs().max() <= 1.5 * 0.05 + 1e-5
    assert (o[:, 9:21] - (s.q[:, legs] - env.default_q[legs])).abs().max() <= 0.01 + 1e-6


def test_actor_height_field_switch_adds_187():
    env = _env(actor_height_field=True)
    o = env.get_observations()
    assert o["policy"].shape == (N, 47 + 187) and o["critic"].shape == (N, 237)
    assert env.observations.layouts()["policy"][-1]["name"] == HEIGHT_SCAN
    assert urg(actor_height_field=True).observations.actor_height_field
    from dbhl.overrides import apply_overrides  # the CLI's dotted path reaches the switch

    cfg = apply_overrides(urg(), {"observations.actor_height_field": "true",
                                  "rewards.gait.period": "1.0"})
    assert cfg.observations.actor_height_field and cfg.rewards.gait.period == 1.0


def test_mirror_is_an_involution_over_the_leg_map(env):
    for g in env.observations.groups:
        m = ObsMirror.from_group(g)
        x = torch.randn(3, g.dim)
        torch.testing.assert_close(m(m(x)), x)
        s = g.slices()[GAIT_PHASE]
        torch.testing.assert_close(m(x)[:, s], -x[:, s])
    aug = env.observations.symmetry()
    obs_aug, act_aug = aug(obs=env.get_observations(), actions=torch.randn(N, 12))
    assert obs_aug["policy"].shape == (2 * N, 47) and act_aug.shape == (2 * N, 12)


# ---------------------------------------------------------------- rewards


def test_every_urg_reward_term_moves_in_a_random_rollout():
    env = _env()
    act = _random(env, seed=2)
    seen = torch.zeros(len(env.reward_names))
    for _ in range(40):
        _, _, _, extras = env.step(act())
        seen += (extras["reward_terms"] != 0).float().sum(0)
    quiet = [n for n, s in zip(env.reward_names, seen, strict=True) if s == 0]
    assert not quiet, quiet


def test_only_positive_clips_the_sum_not_the_terms():
    env = _env()
    act = _random(env, scale=1.5, seed=3)
    negative = 0
    for _ in range(20):
        _, rew, _, extras = env.step(act())
        total = extras["reward_terms"].sum(dim=1)
        assert (rew >= 0).all()
        torch.testing.assert_close(rew, total.clamp(min=0.0))
        negative += int((total < 0).sum())
    assert negative > 0


def test_contact_reward_counts_feet_matching_their_phase(env):
    t = torch.full((N,), 0.1)  # left phase 0.125 (stance), right 0.625 (swing)
    cases = {(True, False): 2.0, (True, True): 1.0, (False, False): 1.0, (False, True): 0.0}
    for (left, right), want in cases.items():
        contact = torch.tensor([[left, right]]).expand(N, 2)
        got = urg_lib.urg_contact(_ctx(env, episode_time=t, contact=contact))
        assert got.tolist() == [want] * N, (left, right)
    # the mirrored situation (legs swapped, half a period later) scores the same
    c = torch.tensor([[True, False], [False, True], [True, True], [False, False]])
    t = torch.tensor([0.05, 0.3, 0.5, 0.71])
    torch.testing.assert_close(
        urg_lib.urg_contact(_ctx(env, episode_time=t, contact=c)),
        urg_lib.urg_contact(_ctx(env, episode_time=t + 0.4, contact=c.flip(1))))


def test_swing_height_is_measured_at_the_foot_origin(env):
    lifted = torch.zeros(N, 2, dtype=torch.bool)
    at_target = torch.full((N, 2), 0.08 - 0.045)  # sole 3.5 cm up: the ankle axis at 8 cm
    ctx = _ctx(env, contact=lifted, sole_height=at_target)
    torch.testing.assert_close(urg_lib.urg_feet_swing_height(ctx), torch.zeros(N), atol=1e-10,
                               rtol=0)
    ctx = _ctx(env, contact=lifted, sole_height=torch.zeros(N, 2))
    torch.testing.assert_close(urg_lib.urg_feet_swing_height(ctx), torch.full((N,), 2 * 0.035**2))
    standing = torch.ones(N, 2, dtype=torch.bool)
    assert (urg_lib.urg_feet_swing_height(_ctx(env, contact=standing)) == 0).all()


def test_scripted_values_of_the_new_terms(env):
    ctx = _ctx(env)
    s = ctx.state
    q = s.q.clone()
    q[:] = 0.0  # motor order: left hip yaw, pitch, roll, ...
    q[:, 0] = 0.3  # left hip yaw
    q[:, 2] = -0.2  # left hip roll
    q[:, 1] = 0.5  # left hip pitch: not counted
    ctx_q = replace(ctx, state=replace(s, q=q))
    torch.testing.assert_close(urg_lib.urg_hip_pos(ctx_q), torch.full((N,), 0.13))
    v = torch.zeros(N, 2, 3)
    v[:, 0] = torch.tensor([0.1, 0.2, 0.2])
    v[:, 1] = 1.0
    c = torch.tensor([[True, False]]).expand(N, 2)
    ctx_v = replace(ctx, contact=c, state=replace(s, sole_vel=v))
    torch.testing.assert_close(urg_lib.urg_contact_no_vel(ctx_v), torch.full((N,), 0.09))
    a, last = torch.ones(N, 12), torch.zeros(N, 12)
    last[:, 0] = 3.0
    ctx_a = replace(ctx, actions=a, last_actions=last)
    torch.testing.assert_close(urg_lib.urg_action_rate(ctx_a), torch.full((N,), 11.0 + 4.0))
    assert (urg_lib.urg_alive(ctx) == 1).all()
    lin, ang = torch.zeros(N, 3), torch.zeros(N, 3)
    lin[:, 2], ang[:] = 0.5, torch.tensor([0.1, 0.2, 3.0])
    ctx_b = replace(ctx, state=replace(s, base_lin_vel=lin, base_ang_vel=ang))
    torch.testing.assert_close(urg_lib.urg_lin_vel_z(ctx_b), torch.full((N,), 0.25))
    torch.testing.assert_close(urg_lib.urg_ang_vel_xy(ctx_b), torch.full((N,), 0.05))
    acc = torch.zeros(N, 27)
    acc[:, 3], acc[:, 20] = 100.0, 1e3  # left knee counts, an arm joint does not
    torch.testing.assert_close(urg_lib.urg_dof_acc(replace(ctx, joint_acc=acc)),
                               torch.full((N,), 1e4))
    ctx_qd = replace(ctx, state=replace(s, qd=acc / 100))
    torch.testing.assert_close(urg_lib.urg_dof_vel(ctx_qd), torch.full((N,), 1.0))
    q = env.default_q.expand(N, 27).clone()
    assert (urg_lib.urg_dof_pos_limits(replace(ctx, state=replace(s, q=q))) == 0).all()
    lim = env.soft_limits
    q[:, 3] = lim[3, 1] + 0.1  # left knee past its soft upper limit
    q[:, 20] = lim[20, 0] - 1.0  # an arm joint past its lower one: not URG's
    torch.testing.assert_close(urg_lib.urg_dof_pos_limits(replace(ctx, state=replace(s, q=q))),
                               torch.full((N,), 0.1))


def test_leg_ids_are_the_first_twelve_motors():
    from dbhl.robot.figures import load_figures

    ids = urg_lib._leg_ids(torch.device("cpu")).tolist()
    motors = load_figures().motor_order
    assert [motors[i] for i in ids] == list(urg().control.action_joints)


def test_hip_ids_are_the_four_hip_roll_and_yaw_joints():
    from dbhl.robot.figures import load_figures

    motors = load_figures().motor_order
    ids = urg_lib._hip_roll_yaw_ids(torch.device("cpu")).tolist()
    assert sorted(motors[i] for i in ids) == sorted(
        f"{side}_hip_{k}_joint" for side in ("left", "right") for k in ("roll", "yaw"))


def test_observation_config_defaults_are_dbhl_noise_without_history():
    cfg = UrgObservationConfig()
    assert cfg.history == 1 and cfg.command_scale == (2.0, 2.0, 0.25)
    assert cfg.ang_vel_scale == 0.25 and cfg.joint_vel_scale == 0.05


def test_mirrored_state_half_a_period_later_observes_the_mirror():
    """World 1 = the reflection of world 0's state with its clock half a period ahead (its left
    leg is where world 0's right leg is in the gait): it observes G(observation), exactly at the
    start and within 2e-3 after three steps of mirrored leg actions, and gets the same reward
    terms (the set-up and tolerances of tests/test_env_symmetry.py)."""
    from test_env_symmetry import _errors, _mirrored_pair, _symmetrize_inertials

    from dbhl.task.randomization import RandomizationConfig
    from dbhl.task.symmetry import mirror_action

    cfg = replace(urg(), num_envs=2, track="flat_0.35", randomization=RandomizationConfig.off())
    env = DbhlEnv(cfg, training=False)
    _symmetrize_inertials(env)
    _mirrored_pair(env)
    half = round(0.5 * GAIT.period / env.dt)
    env.episode_length_buf[:] = torch.tensor([3, 3 + half])
    env.state = env.reader.read(env.sim)
    obs = env.observations.compute(env.state, reset_ids=torch.arange(2))
    assert max(_errors(env, obs).values()) < 1e-5
    a = 0.5 * torch.randn(1, 12, generator=torch.Generator().manual_seed(1))
    legs = env.observations.joint_map
    for _ in range(3):
        obs, _, _, extras = env.step(torch.cat([a, mirror_action(a, legs)]))
        assert max(_errors(env, obs).values()) < 2e-3
        terms = extras["reward_terms"]  # the rewards (the contact term too) are G-invariant
        assert (terms[0] - terms[1]).abs().max() < 1e-5
    obs, *_ = env.step(torch.cat([a, a]))
    obs, *_ = env.step(torch.cat([a, a]))
    assert max(_errors(env, obs).values()) > 5e-2
