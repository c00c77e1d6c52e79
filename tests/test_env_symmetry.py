"""Physical symmetry through the whole env, and the critic's privileged values."""

from __future__ import annotations

import torch

from dbhl.robot.figures import load_figures
from dbhl.robot.mirror import mirror_map
from dbhl.task.env import DbhlEnv
from dbhl.task.randomization import RandomizationConfig
from dbhl.task.registry import make_task_config
from dbhl.task.symmetry import mirror_action, mirror_observation


def _mirrored_pair(env: DbhlEnv, seed: int = 0) -> None:
    """World 1 := the reflection (y -> -y) of a random state of world 0."""
    g = torch.Generator().manual_seed(seed)
    f64 = torch.float64
    q, v = env.sim.qpos.clone(), torch.zeros_like(env.sim.qvel)
    q[0, 1] = 0.02
    quat = torch.tensor([0.999, 0.02, 0.01, 0.03], dtype=f64)
    q[0, 3:7] = quat / quat.norm()
    q[0, 7:] += 0.1 * torch.randn(27, generator=g, dtype=f64)
    v[0, :6] = torch.tensor([0.2, 0.1, 0.0, 0.1, -0.2, 0.3], dtype=f64)
    v[0, 6:] = 0.5 * torch.randn(27, generator=g, dtype=f64)
    joints = mirror_map(load_figures().motor_order)
    q[1], v[1] = q[0], v[0]
    q[1, 1] = -q[0, 1]
    q[1, 3:7] = q[0, 3:7] * torch.tensor([1, -1, 1, -1], dtype=f64)  # reflected orientation
    q[1, 7:] = joints.apply(q[0, 7:])
    v[1, 1] = -v[0, 1]  # linear velocity (world): polar
    v[1, 3], v[1, 5] = -v[0, 3], -v[0, 5]  # angular velocity (local): axial
    v[1, 6:] = joints.apply(v[0, 6:])
    env.sim.reset(torch.arange(2), q, v, env.sim.ctrl.clone())
    env.command[0] = torch.tensor([0.5, 0.1, 0.0])
    env.command[1] = torch.tensor([0.5, -0.1, 0.0])


def _symmetrize_inertials(env: DbhlEnv) -> None:
    """The H1-2 figures are not exactly mirror-symmetric (the torso's COM is 2.8 mm off the
    plane; the right wrist links copy the left ones' COM). Mirror every right link's COM and
    principal inertia from its left twin and put central links' COMs on the plane."""
    m = env.model
    ipos, inertia = env.sim.model_field("body_ipos"), env.sim.model_field("body_inertia")
    reflect = torch.tensor([1.0, -1.0, 1.0], dtype=ipos.dtype)
    for b in range(1, m.nbody):
        name = m.body(b).name
        if name.startswith("right_"):
            twin = m.body(name.replace("right_", "left_")).id
            ipos[:, b] = ipos[:, twin] * reflect
            inertia[:, b] = inertia[:, twin]
        elif not name.startswith("left_"):
            ipos[:, b, 1] = 0.0
    env.sim.commit_model_fields()


def _errors(env: DbhlEnv, obs) -> dict[str, float]:
    out = {}
    for group in env.observations.groups:
        o = obs[group.name]
        out[group.name] = float((o[1] - mirror_observation(group, o[:1])[0]).abs().max())
    return out


def test_mirrored_state_and_action_give_the_mirrored_observation():
    """On a y-symmetric track, the reflected state stepped with the reflected action observes
    G(observation): exactly at the start, within 2e-3 (scaled units) after three control steps
    (what is left of the inertial asymmetry: principal-axis orientations are not mirrored)."""
    cfg = make_task_config("dbhl", num_envs=2, track="flat_0.35",
                           randomization=RandomizationConfig.off())
    env = DbhlEnv(cfg, training=False)
    _symmetrize_inertials(env)
    _mirrored_pair(env)
    env.state = env.reader.read(env.sim)
    obs = env.observations.compute(env.state, reset_ids=torch.arange(2))
    assert max(_errors(env, obs).values()) < 1e-5
    a = 0.5 * torch.randn(1, env.num_actions, generator=torch.Generator().manual_seed(1))
    for _ in range(3):
        obs, *_ = env.step(torch.cat([a, mirror_action(a)]))
        assert max(_errors(env, obs).values()) < 2e-3
    # the check has teeth: the same (unmirrored) action on both breaks it
    obs, *_ = env.step(torch.cat([a, a]))
    obs, *_ = env.step(torch.cat([a, a]))
    assert max(_errors(env, obs).values()) > 5e-2


def test_critic_reports_the_randomized_values():
    env = DbhlEnv(make_task_config("dbhl", num_envs=3, track="flat_0.35"))
    critic = env.get_observations()["critic"]
    slices = env.observations.groups[1].slices()
    r = env.randomizer
    for name, values in (("kp_scale", r.kp_scale), ("kd_scale", r.kd_scale),
                         ("link_mass_ratio", r.link_mass_ratio)):
        torch.testing.assert_close(critic[:, slices[name]], values.float())
        assert not torch.allclose(values, torch.ones_like(values))  # really randomized
    assert critic[:, slices["base_height"]].sub(1.015).abs().max() < 0.05
