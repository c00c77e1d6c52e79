"""The MuJoCo Warp backend against the mujoco.batch backend, on Warp's CPU device (few worlds):
the same trajectories from the same states and controls over 1 s, and the task's observations
and reward terms. Skipped where mujoco-warp is not installed (CI does not install it: Warp
compiles its CPU kernels for several minutes on a fresh 2-core machine)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dbhl.sim.warp import warp_available

pytestmark = pytest.mark.skipif(not warp_available(),
                                reason="mujoco-warp not installed (pip install -e '.[gpu]')")

N = 2
# Warp runs in float32, mujoco.batch in float64; contacts make the difference grow with time.
POS_TOL = 0.02  # m of pelvis position after 1 s
JOINT_TOL = 0.05  # rad of any joint after 1 s
KINEMATIC_SENSORS = ("imu_quat", "imu_gyro", "pelvis_pos", "pelvis_quat", "pelvis_gyro",
                     "pelvis_linvel", "root_com", "root_linvel", "left_sole_pos",
                     "right_sole_pos")


@pytest.fixture(scope="module")
def backends():
    from dbhl.scene import build_scene, home_qpos
    from dbhl.sim.cpu import CpuBackend
    from dbhl.sim.warp import WarpBackend
    from dbhl.terrain import make_track

    model = build_scene(make_track("flat_0.35"), sleep=False)
    return model, CpuBackend(model, N), WarpBackend(model, N, device="cpu"), home_qpos(model)


def test_same_trajectories_from_the_same_states_and_controls(backends):
    model, cpu, warp, home = backends
    rng = np.random.default_rng(0)
    qpos = torch.as_tensor(np.repeat(home[None], N, 0))
    qpos[:, 7:] += torch.as_tensor(rng.uniform(-0.05, 0.05, (N, model.nq - 7)))
    ctrl = torch.as_tensor(np.repeat(model.key_ctrl[0][None], N, 0))
    for b in (cpu, warp):
        b.reset(torch.arange(N), qpos, torch.zeros(N, model.nv), ctrl)
    # the same derived state before stepping (position/velocity sensors; acceleration and
    # contact-force sensors come out of each engine's constraint solver and differ by ~%)
    for name in KINEMATIC_SENSORS:
        a, d = int(model.sensor(name).adr[0]), int(model.sensor(name).dim[0])
        np.testing.assert_allclose(warp.sensordata.double().numpy()[:, a:a + d],
                                   cpu.sensordata.numpy()[:, a:a + d], atol=1e-4,
                                   err_msg=name)
    targets = model.key_ctrl[0] + rng.normal(0, 0.1, (50, N, model.nu))
    worst = 0.0
    for k in range(50):  # 1 s at 50 Hz, 4 substeps of 5 ms
        for b in (cpu, warp):
            b.ctrl[:] = torch.as_tensor(targets[k], dtype=b.ctrl.dtype)
            report = b.step(4)
            assert report.num_unstable == 0
        worst = max(worst, float(np.abs(warp.qpos.double().numpy()
                                        - cpu.qpos.numpy())[:, 7:].max()))
    dpos = np.abs(warp.qpos.double().numpy()[:, :3] - cpu.qpos.numpy()[:, :3]).max()
    assert dpos < POS_TOL, f"pelvis differs by {dpos:.4f} m after 1 s"
    assert worst < JOINT_TOL, f"a joint differs by {worst:.4f} rad"


def test_the_task_gives_the_same_observations_and_reward_terms():
    from dbhl.overrides import apply_overrides
    from dbhl.task.env import DbhlEnv
    from dbhl.task.registry import make_task_config

    # per-world action delay (MuJoCo's actuator history) is off here: with it the two engines
    # differ by ~1 rad/s of joint velocity after the first control step (a known gap of the
    # Warp backend, docs/sim.md); everything else randomized is on
    cfg = apply_overrides(make_task_config("dbhl", num_envs=N, track="flat_0.35"),
                          {"randomization.action_delay.enabled": "false"})
    envs = [DbhlEnv(cfg, training=False, backend=b) for b in ("cpu", "warp")]
    gen = torch.Generator().manual_seed(0)
    for _ in range(5):  # 0.1 s: beyond, contact events make float32 and float64 part ways
        actions = 0.3 * torch.randn(N, 21, generator=gen)
        outs = [env.step(actions) for env in envs]
        (obs_c, _, _, ex_c), (obs_w, _, _, ex_w) = outs
        torch.testing.assert_close(obs_w["policy"], obs_c["policy"], atol=1e-2, rtol=0)
        # privileged terms strictly; the height field is a step function of the position
        # (walkway or pit): a point near an edge may flip, so most points must agree
        torch.testing.assert_close(obs_w["critic"][:, :349], obs_c["critic"][:, :349],
                                   atol=1e-2, rtol=0)
        close = (obs_w["critic"][:, 349:] - obs_c["critic"][:, 349:]).abs() < 1e-2
        assert close.float().mean() > 0.97
        torch.testing.assert_close(ex_w["reward_terms"], ex_c["reward_terms"], atol=5e-3,
                                   rtol=0.05)


def test_missing_gpu_is_a_one_line_error():
    import warp as wp

    from dbhl.errors import DbhlError
    from dbhl.sim.warp import resolve_device

    wp.init()
    if wp.is_cuda_available():
        pytest.skip("a CUDA device is present")
    with pytest.raises(DbhlError, match="no CUDA device"):
        resolve_device("cuda")
