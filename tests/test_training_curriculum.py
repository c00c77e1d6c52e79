"""The levers that make the `dbhl` task learn to walk: the training curriculum (penalties, hard
randomization rows, commands), the termination penalty and the single-stance air-time term."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from dbhl.errors import DbhlError
from dbhl.learner.runner import VectorOnPolicyRunner
from dbhl.task.config import CurriculumConfig, RewardConfig
from dbhl.task.curriculum import TrainingCurriculum, TrainingCurriculumConfig
from dbhl.task.env import DbhlEnv
from dbhl.task.registry import make_task_config
from dbhl.task.rewards import feet_air_time, feet_separation


def _env(n=8, training=True, **kw) -> DbhlEnv:
    return DbhlEnv(make_task_config("dbhl", num_envs=n, seed=1, **kw), training=training)


def test_level_follows_the_length_of_ended_episodes():
    cur = TrainingCurriculum(TrainingCurriculumConfig(step=0.1, update_every=2), 100)
    assert cur.level == 0.0
    cur.episodes_ended(90 + 70, 2)  # mean 0.8 of the episode > 0.6
    assert not cur.step() and cur.step() and cur.level == pytest.approx(0.1)
    for _ in range(30):
        cur.episodes_ended(100, 1)
        cur.step(), cur.step()
    assert cur.level == 1.0  # bounded
    cur.episodes_ended(10, 1)  # 0.1 < 0.4: down
    cur.step(), cur.step()
    assert cur.level == pytest.approx(0.9)
    cur.episodes_ended(50, 1)  # between the thresholds: stays
    cur.step(), cur.step()
    assert cur.level == pytest.approx(0.9)
    cur.step(), cur.step()  # no episode ended: no update
    assert cur.level == pytest.approx(0.9)
    off = TrainingCurriculum(TrainingCurriculumConfig(enabled=False), 100)
    assert off.level == 1.0 and not off.step()
    with pytest.raises(DbhlError, match="lower_below"):
        TrainingCurriculumConfig(raise_above=0.3, lower_below=0.5)


def test_a_hold_keeps_the_level_for_one_episode_length():
    cur = TrainingCurriculum(TrainingCurriculumConfig(step=0.1, update_every=2), 100)
    cur.level = 0.5
    cur.hold()
    for _ in range(100):  # only short episodes end, as right after a resume
        cur.episodes_ended(10, 1)
        assert not cur.step()
    assert cur.level == 0.5
    cur.episodes_ended(10, 1)  # after the hold they count again
    assert not cur.step() and cur.step() and cur.level == pytest.approx(0.4)


def test_a_random_share_of_resets_draws_the_level_from_the_whole_grid():
    env = _env(n=64)
    ids = torch.arange(64)
    env.env_levels[:] = 0
    env.command[:, :2] = 0.0  # nothing asked, nothing walked: the rule alone keeps level 0
    env._update_levels(ids)
    assert (env.env_levels == 0).all()
    env.cfg = replace(env.cfg, curriculum=replace(env.cfg.curriculum, random_share=0.5))
    env._update_levels(ids)
    moved = int((env.env_levels > 0).sum())  # ~32 drawn, 19 in 20 of them above level 0
    assert 15 <= moved <= 45 and int(env.env_levels.max()) >= 10
    with pytest.raises(DbhlError, match="random_share"):
        CurriculumConfig(random_share=1.5)


def test_the_push_ramp_scales_each_worlds_kicks_by_its_level():
    curriculum = CurriculumConfig(push_scale_start=0.25, push_full_level=8)
    env = _env(n=6, curriculum=curriculum)
    env.restore_training_level(1.0)  # s = 1: the ramp alone scales the pushes
    ids = torch.arange(6)
    env.env_levels[:] = torch.tensor([0, 2, 4, 8, 12, 19])
    env._reset(ids, move_levels=False)
    scale = env.randomizer.pushes.world_scale
    torch.testing.assert_close(scale, torch.tensor([0.25, 0.4375, 0.625, 1.0, 1.0, 1.0]))
    # the kick the physics receives: Δv_xy of each world, bounded by its scale x 0.6 m/s
    pushes, kicks = env.randomizer.pushes, []
    for _ in range(200):
        qvel = env.sim.qvel[:, :2].clone()
        pushes.push(ids)
        kicks.append((env.sim.qvel[:, :2] - qvel).abs().amax(dim=1))
    largest = torch.stack(kicks).amax(dim=0).float()
    assert (largest <= 0.6 * scale + 1e-6).all()
    assert (largest > 0.55 * scale).all()  # 200 draws of U(-0.6 s, 0.6 s) reach near the end
    for env in (_env(n=6, curriculum=curriculum, training=False), _env(n=6)):
        env.env_levels[:] = 0
        env._reset(torch.arange(6), move_levels=False)
        assert (env.randomizer.pushes.world_scale == 1).all()  # evaluation, or no ramp: full
    with pytest.raises(DbhlError, match="push_scale_start"):
        CurriculumConfig(push_scale_start=1.5)
    with pytest.raises(DbhlError, match="push_full_level"):
        CurriculumConfig(push_full_level=-1)


def test_the_rows_ramp_moves_each_worlds_model_toward_the_nominal_by_its_level():
    curriculum = CurriculumConfig(rows_scale_start=0.0, rows_full_level=8)
    env = _env(n=4, curriculum=curriculum)
    env.restore_training_level(1.0)  # s = 1: the ramp alone scales the rows
    env.env_levels[:] = torch.tensor([0, 4, 8, 19])
    env._reset(torch.arange(4), move_levels=False)
    model, batch = env.model, env.sim.batch

    def kp_deviation(env, w):  # largest |kp / MuJoCo's kp - 1| over the 27 actuators
        return float(np.abs(env.sim.batch.get_model(w).actuator_gainprm[:, 0]
                            / env.model.actuator_gainprm[:, 0] - 1).max())

    # level 0: every randomized field is MuJoCo's nominal model again (from float32 draws)
    for name in ("body_mass", "body_ipos", "body_inertia", "geom_friction", "actuator_gainprm",
                 "actuator_biasprm", "actuator_delay"):
        np.testing.assert_allclose(getattr(batch.get_model(0), name), getattr(model, name),
                                   rtol=1e-6, atol=1e-7, err_msg=name)
    assert float(env.randomizer.rfi_scale[0]) == 0.0
    # kp ~ U(0.8, 1.2): half the range at level 4, the whole of it from level 8 on
    assert 0.05 < kp_deviation(env, 1) <= 0.1 + 1e-6  # 27 draws: all below 0.05 has p = 2^-27
    for w in (2, 3):
        assert 0.1 < kp_deviation(env, w) <= 0.2 + 1e-6
    assert (env.randomizer.pushes.world_scale == 1).all()  # the pushes have their own ramp
    for env in (_env(n=4, curriculum=curriculum, training=False), _env(n=4)):
        env.env_levels[:] = 0
        env._reset(torch.arange(4), move_levels=False)
        assert env.randomizer.world_scale is None  # evaluation, or no ramp: the full rows
        assert max(kp_deviation(env, w) for w in range(4)) > 0.1
    with pytest.raises(DbhlError, match="rows_scale_start"):
        CurriculumConfig(rows_scale_start=-0.1)
    with pytest.raises(DbhlError, match="rows_full_level"):
        CurriculumConfig(rows_full_level=-1)


def test_level_zero_scales_penalties_randomization_and_commands():
    env = _env()
    assert env.curriculum.level == 0.0
    names = env.reward_names
    base = env.base_reward_weights
    for i, k in enumerate(names):
        scaled = k in env.cfg.training_curriculum.penalty_terms
        factor = 0.1 if scaled else 1.0
        assert env.reward_weights[i] == pytest.approx(float(base[i]) * factor), k
    assert env.command_ranges == ((0.0, 1.0), (0.0, 0.0))
    env._reset(torch.arange(env.num_envs))
    assert (env.command[:, 0] >= 0).all() and (env.command[:, 1] == 0).all()
    r = env.randomizer
    assert (r.com_offset == 0).all() and (r.load_mass == 0).all() and (r.rfi_scale == 0).all()
    assert torch.allclose(r.friction, torch.ones_like(r.friction))
    # the rows not in the curriculum stay at Table II: PD gains differ from nominal
    assert (r.kp_scale_all != 1).any()
    qvel = env.sim.qvel.clone()
    r.pushes.push(torch.arange(env.num_envs))
    assert torch.equal(env.sim.qvel, qvel)  # a push at strength 0 does not move anything

    env.restore_training_level(1.0)
    torch.testing.assert_close(env.reward_weights, base)
    assert env.command_ranges == (env.cfg.commands.vx, env.cfg.commands.vy)
    env._reset(torch.arange(env.num_envs))
    assert (r.com_offset != 0).any() and (r.friction != 1).any() and (r.rfi_scale > 0).all()
    r.pushes.push(torch.arange(env.num_envs))
    assert not torch.equal(env.sim.qvel, qvel)


def test_forward_on_paths_gives_path_worlds_forward_commands_and_planar_the_full_range():
    from dbhl.task.config import CommandConfig

    env = _env(n=64, training=False, commands=CommandConfig(forward_on_paths=True))
    ids = torch.arange(env.num_envs)
    env.env_levels[:] = ids % env.terrain.num_rows  # every level, every column
    env.env_cols[:] = ids % env.terrain.num_cols
    kinds = env.terrain.kinds[env.env_levels.numpy(), env.env_cols.numpy()]
    planar = torch.as_tensor(kinds == "planar")
    assert planar.any() and (~planar).any()
    env.cfg = replace(env.cfg, curriculum=replace(env.cfg.curriculum, enabled=False))
    env._reset(ids)  # levels kept (no curriculum step): commands drawn for these tiles
    vx, vy = env.command[:, 0], env.command[:, 1]
    assert (vx[~planar] >= 0).all() and (vy[~planar] == 0).all()
    assert vx[~planar].max() > 0.5  # the forward part of the range is still drawn
    lo, hi = env.cfg.commands.vx
    assert (vx[planar] < 0).any() and (vy[planar] != 0).all()  # open ground: the paper's
    assert (vx >= lo).all() and (vx <= hi).all()
    paper = _env(n=64, training=False)
    paper.env_levels[:], paper.env_cols[:] = env.env_levels, env.env_cols
    paper._reset(ids)
    assert (paper.command[~planar, 1] != 0).all()  # the default: every tile the full range


def test_stand_share_gives_that_share_of_worlds_a_zero_command_on_every_tile():
    from dbhl.task.config import CommandConfig

    env = _env(n=256, training=False, commands=CommandConfig(stand_share=0.5,
                                                             forward_on_paths=True))
    ids = torch.arange(env.num_envs)
    env.env_levels[:] = ids % env.terrain.num_rows
    env.env_cols[:] = ids % env.terrain.num_cols
    env.cfg = replace(env.cfg, curriculum=replace(env.cfg.curriculum, enabled=False))
    env._reset(ids)
    zero = (env.command[:, :2] == 0).all(dim=1)
    # 256 Bernoulli(0.5) draws: outside 0.3-0.7 has probability < 1e-10
    assert 0.3 < zero.float().mean() < 0.7
    kinds = env.terrain.kinds[env.env_levels.numpy(), env.env_cols.numpy()]
    planar = torch.as_tensor(kinds == "planar")
    assert zero[planar].any() and zero[~planar].any()  # planar and path tiles both stand
    assert (env.command[~zero, 0] != 0).all()  # the others keep their drawn command
    with pytest.raises(DbhlError, match="commands.stand_share"):
        CommandConfig(stand_share=1.5)
    assert CommandConfig().stand_share == 0.0  # the paper's task: no extra zero commands


def test_evaluation_env_and_disabled_curriculum_run_the_paper_task():
    for env in (_env(training=False), _env(training_curriculum=TrainingCurriculumConfig(
            enabled=False))):
        assert env.curriculum.level == 1.0
        torch.testing.assert_close(env.reward_weights, env.base_reward_weights)
        assert env.randomizer.strength == 1.0


def test_training_level_survives_a_checkpoint(tmp_path):
    from dbhl.learner.config import cpu_learner_config

    env = _env(n=4)
    cfg = replace(cpu_learner_config(), num_steps_per_env=2).to_rsl_rl()
    runner = VectorOnPolicyRunner(env, cfg, log_dir=str(tmp_path))
    env.restore_training_level(0.37)
    runner.save(str(tmp_path / "m.pt"))
    env2 = _env(n=4)
    runner2 = VectorOnPolicyRunner(env2, cfg, log_dir=None)
    runner2.load(str(tmp_path / "m.pt"))
    assert env2.curriculum.level == pytest.approx(0.37)
    env2.curriculum.episodes_ended(1, 1)  # a resumed run's first short episodes: s held
    assert not any(env2.curriculum.step() for _ in range(env2.curriculum.cfg.update_every))
    assert env2.reward_weights[env2._penalty_cols[0]] == pytest.approx(
        float(env2.base_reward_weights[env2._penalty_cols[0]]) * (0.1 + 0.9 * 0.37))


def test_termination_penalty_is_paid_once_on_a_fall_never_on_a_time_out():
    env = _env(n=8, track="flat_0.35")
    col = env.reward_names.index("termination")
    weight = -200.0 * env.dt
    falls = time_outs = 0
    env.episode_length_buf[:4] = env.max_episode_length - 1  # worlds 0-3 time out now
    for _ in range(150):  # default-pose targets: the robot falls within ~1-2 s
        _, _, dones, ex = env.step(torch.zeros(8, env.num_actions))
        term = ex["reward_terms"][:, col]
        fell = dones.bool() & ~ex["time_outs"].bool()
        torch.testing.assert_close(term, torch.where(fell, weight, 0.0))
        falls += int(fell.sum())
        time_outs += int(ex["time_outs"].sum())
    assert falls >= 4 and time_outs >= 4


def _ctx(contact, contact_time, air_now, command=(0.5, 0.0, 0.0)):
    from types import SimpleNamespace

    n = len(contact)
    return SimpleNamespace(cfg=RewardConfig(), contact=torch.tensor(contact),
                           contact_time=torch.tensor(contact_time),
                           air_time_now=torch.tensor(air_now),
                           command=torch.tensor([command] * n),
                           air_time=torch.zeros(n, 2), first_contact=torch.zeros(n, 2).bool())


def test_single_stance_air_time_by_hand():
    ctx = _ctx(contact=[[True, False], [True, False], [True, True], [False, False]],
               contact_time=[[0.3, 0.0], [0.9, 0.0], [1.0, 1.0], [0.0, 0.0]],
               air_now=[[0.0, 0.1], [0.0, 0.6], [0.0, 0.0], [0.2, 0.2]])
    # min(stance 0.3, swing 0.1) = 0.1; min(0.9, 0.6) clipped at 0.4; double / no support: 0
    torch.testing.assert_close(feet_air_time(ctx), torch.tensor([0.1, 0.4, 0.0, 0.0]))
    standing = _ctx([[True, False]], [[0.3, 0.0]], [[0.0, 0.1]], command=(0.05, 0.0, 0.0))
    assert float(feet_air_time(standing)[0]) == 0.0  # asked to stand: no stepping reward
    # legged_gym's form, for comparison: a 0.1 s step at touch-down is penalized
    legacy = _ctx([[True, False]], [[0.0, 0.0]], [[0.0, 0.0]])
    legacy.cfg = replace(RewardConfig(), air_time_mode="touchdown")
    legacy.air_time = torch.tensor([[0.1, 0.0]])
    legacy.first_contact = torch.tensor([[True, False]])
    assert float(feet_air_time(legacy)[0]) == pytest.approx(0.1 - 0.4)
    with pytest.raises(DbhlError, match="air_time_mode"):
        RewardConfig(air_time_mode="phase")


@pytest.mark.parametrize("yaw", [0.0, 1.3])
def test_feet_separation_by_hand_and_feet_in_line(yaw):
    from types import SimpleNamespace

    # left minus right sole, (fore-aft, lateral) in the robot's yaw frame, and the penalty
    # without and with feet_inline_gap = 0.26 m (the sole's length)
    cases = [((0.00, 0.05), 0.05, 0.05),  # side by side, closer than the 0.10 m floor
             ((0.30, 0.00), 0.10, 0.00),  # in line, one sole clear ahead of the other
             ((0.20, 0.00), 0.10, 0.10),  # in line but overlapping fore and aft
             ((-0.30, 0.02), 0.08, 0.00),  # in line, the right foot ahead
             ((0.30, -0.02), 0.12, 0.12),  # crossed: charged either way
             ((0.00, 0.40), 0.05, 0.05)]  # too wide
    c, s = torch.cos(torch.tensor(yaw)), torch.sin(torch.tensor(yaw))
    rel = torch.tensor([case[0] for case in cases])
    world = torch.stack([c * rel[:, 0] - s * rel[:, 1], s * rel[:, 0] + c * rel[:, 1]], 1)
    right = torch.tensor([1.0, -2.0, 0.0]).expand(len(cases), 3)
    sole_pos = torch.stack([right + torch.nn.functional.pad(world, (0, 1)), right], 1)
    state = SimpleNamespace(sole_pos=sole_pos, yaw=torch.full((len(cases),), yaw))
    for cfg, col in ((RewardConfig(), 1), (RewardConfig(feet_inline_gap=0.26), 2)):
        got = feet_separation(SimpleNamespace(cfg=cfg, state=state))
        torch.testing.assert_close(got, torch.tensor([case[col] for case in cases]),
                                   atol=1e-6, rtol=0.0)
    with pytest.raises(DbhlError, match="feet_inline_gap"):
        RewardConfig(feet_inline_gap=-0.1)


def test_air_time_phases_are_tracked_by_the_env():
    env = _env(n=4, track="flat_0.35")
    for _ in range(5):
        env.step(torch.zeros(4, env.num_actions))
    ctx = env._reward_context(env.state)
    # every sole is on the ground or in the air, never both timers running
    assert ((ctx.contact_time > 0) ^ (ctx.air_time_now > 0) | (
        (ctx.contact_time == 0) & (ctx.air_time_now == 0))).all()
    assert (ctx.contact_time[ctx.contact] > 0).all()


def test_backward_on_paths_spawns_backward_walkers_mirrored_on_the_far_platform():
    from dbhl.task.config import CommandConfig

    cmds = CommandConfig(forward_on_paths=True, backward_on_paths=True)
    env = _env(n=128, training=False, commands=cmds)
    ids = torch.arange(env.num_envs)
    env.env_levels[:] = ids % env.terrain.num_rows
    env.env_cols[:] = ids % env.terrain.num_cols
    env.cfg = replace(env.cfg, curriculum=replace(env.cfg.curriculum, enabled=False))
    env._reset(ids)
    env._refresh(ids)
    kinds = env.terrain.kinds[env.env_levels.numpy(), env.env_cols.numpy()]
    planar = torch.as_tensor(kinds == "planar")
    vx = env.command[:, 0]
    back = ~planar & (vx < 0)
    assert back.any() and (~planar & (vx > 0)).any()
    assert (env.command[~planar, 1] == 0).all()  # still no side-stepping on a path
    tile = env.cfg.curriculum.grid.tile
    grid = env.origins[env.env_levels, env.env_cols]
    start_x = grid[:, 0] - tile.spawn_local[0]  # each tile's first x
    pelvis = torch.as_tensor(env.sim.qpos[:, :3], dtype=grid.dtype)
    # the spawn point as far before the tile's end as the usual one is after its start
    assert torch.allclose(pelvis[back, 0], start_x[back] + tile.tile_length -
                          tile.spawn_local[0], atol=1e-5)
    assert torch.allclose(pelvis[~back, 0], grid[~back, 0], atol=1e-5)
    # the far platform is where the robot stands: its soles on the walkway top, not above a pit
    s = env.state
    probe = env.probe(s)
    assert (s.sole_pos[back, :, 2] - probe.sole_ground[back]).abs().max() < 0.02
    assert torch.allclose(env._walked(ids), torch.zeros(env.num_envs), atol=1e-4)
    with pytest.raises(DbhlError, match="forward_on_paths"):
        _env(n=8, commands=CommandConfig(backward_on_paths=True))
