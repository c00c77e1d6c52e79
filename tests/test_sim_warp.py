"""The MuJoCo Warp backend against the mujoco.batch backend, on Warp's CPU device (few worlds):
the same trajectories from the same states and controls over 1 s, and the task's observations
and reward terms; with the action delay, one control step at a time from the same states; the
delay applied in whole steps late in an episode; the legs colliding with each other. Skipped
where mujoco-warp is not installed (CI installs it)."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

from dbhl.sim.warp import warp_available

# CI installs the extra and sets DBHL_REQUIRE_WARP=1: there a missing mujoco-warp fails
pytestmark = pytest.mark.skipif(
    not warp_available() and os.environ.get("DBHL_REQUIRE_WARP") != "1",
    reason="mujoco-warp not installed (pip install -e '.[gpu]', or make gpu-deps)")

N = 2
# Warp runs in float32, mujoco.batch in float64; contacts make the difference grow with time.
POS_TOL = 0.02  # m of pelvis position after 1 s
JOINT_TOL = 0.05  # rad of any joint after 1 s
# One control step (20 ms) from the same state, joint velocity of the worst joint per world:
ONE_STEP_MEDIAN_TOL = 0.1  # rad/s
ONE_STEP_P90_TOL = 0.4  # rad/s (a contact one engine has and the other not: up to ~4 rad/s)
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

    # Per world and over several steps the engines part ways at the first contact one has and
    # the other not (float32 vs float64); this draw of 2 worlds meets none in 5 steps with the
    # delay off, one with it on. The delay is compared step by step from the same states below
    # (docs/sim.md); everything else randomized is on here.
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


def _leg_collision_backends(gravity: bool, qpos_z: float | None = None):
    from dbhl.robot.config import RobotModelConfig
    from dbhl.scene import build_scene, home_qpos
    from dbhl.sim.cpu import CpuBackend
    from dbhl.sim.warp import WarpBackend
    from dbhl.terrain import make_track

    model = build_scene(make_track("flat_0.35"), robot_cfg=RobotModelConfig(leg_collision=True),
                        sleep=False)
    if not gravity:
        model.opt.gravity[:] = 0.0
    qpos = torch.as_tensor(np.repeat(home_qpos(model)[None], N, 0))
    if qpos_z is not None:
        qpos[:, 2] = qpos_z
    backends = (CpuBackend(model, N), WarpBackend(model, N, device="cpu"))
    for b in backends:
        b.reset(torch.arange(N), qpos, torch.zeros(N, model.nv),
                torch.as_tensor(np.repeat(model.key_ctrl[0][None], N, 0)))
    return model, backends


def test_leg_collision_on_warp_as_on_the_cpu_backend():
    """With the legs colliding, the contact sensors match only the terrain (the world body as a
    second object): standing on the path, both feet read ground contact on both engines; hoisted
    without gravity, hips driven to cross the legs, the knees are stopped short on both engines
    and soles pressed together read no ground contact."""
    model, backends = _leg_collision_backends(gravity=True)
    for b in backends:
        for _ in range(10):  # 0.2 s of standing at the home targets
            assert b.step(4).num_unstable == 0
        for side in ("left", "right"):
            assert (b.sensor(f"{side}_foot_contact")[:, 0] > 0).all(), (b, side)
    model, backends = _leg_collision_backends(gravity=False, qpos_z=2.0)
    names = [model.actuator(i).name for i in range(model.nu)]
    roll = model.jnt_qposadr[model.joint("left_hip_roll_joint").id]
    for b in backends:
        b.ctrl[:, names.index("left_hip_roll")] = -0.4
        b.ctrl[:, names.index("right_hip_roll")] = 0.4
        for _ in range(100):  # 2 s
            assert b.step(4).num_unstable == 0
            for side in ("left", "right"):
                assert (b.sensor(f"{side}_foot_contact")[:, 0] == 0).all(), (b, side)
        # without leg collision the knees pass each other to the -0.4 rad target
        # (tests/test_robot.py); here their capsules stop them short
        assert (b.qpos.double().cpu().numpy()[:, roll] > -0.25).all(), b


def test_missing_gpu_is_a_one_line_error():
    import warp as wp

    from dbhl.errors import DbhlError
    from dbhl.sim.warp import resolve_device

    wp.init()
    if wp.is_cuda_available():
        pytest.skip("a CUDA device is present")
    with pytest.raises(DbhlError, match="no CUDA device"):
        resolve_device("cuda")


# The engine's state as MuJoCo defines it, plus the solver's warm start and the delay buffers:
# what a CPU batch needs to continue exactly where a Warp world is.
_STATE_FIELDS = ("time", "qpos", "qvel", "act", "ctrl", "history", "qacc_warmstart",
                 "xfrc_applied", "qfrc_applied")


def _copy_state(warp, cpu, names: tuple[str, ...] = _STATE_FIELDS) -> None:
    """Every Warp world's state into the matching world of a CPU backend (float32 -> float64)."""
    import warp as wp

    for name in names:
        dst = cpu.batch.bind(name)
        if dst.size:
            src = wp.to_torch(getattr(warp.d, name)).double().cpu().numpy()
            dst[...] = src.reshape(dst.shape)
    cpu.batch.forward()


def _cuda_available() -> bool:
    import warp as wp

    wp.init()
    return bool(wp.is_cuda_available()) and torch.cuda.is_available()


needs_cuda = pytest.mark.skipif("not _cuda_available()",
                                reason="no CUDA device for both Warp and torch here")


@pytest.mark.parametrize("device", ["cpu", pytest.param("cuda", marks=needs_cuda)])
@pytest.mark.parametrize("delay", [True, False], ids=["delay", "no-delay"])
def test_one_control_step_from_the_same_state_with_every_randomization(delay, device):
    """Trajectories through contacts part ways (float32 vs float64), so this compares what each
    engine does in one control step from the same state: before every step of the task on Warp,
    its state (delay buffers included) is copied into a CPU batch holding the same per-world
    model, and both step. A wrong delayed read (the undelayed target, a shifted sample) moves a
    joint by kp x the target change ~ tens of N m and fails this by far."""
    from dbhl.overrides import apply_overrides
    from dbhl.sim.cpu import CpuBackend
    from dbhl.task.env import DbhlEnv
    from dbhl.task.registry import make_task_config

    n, steps = 16, 12
    cfg = apply_overrides(make_task_config("dbhl", num_envs=n, track="flat_0.35"),
                          {"randomization.action_delay.enabled": str(delay).lower()})
    env = DbhlEnv(cfg, training=False, backend="warp", device=device)
    warp = env.sim
    cpu = CpuBackend(warp.model, n)
    for name, values in warp.per_world_fields.items():
        cpu.model_field(name)[:] = values.double().cpu()
    cpu.commit_model_fields()
    if delay:  # the delay is drawn per world and reaches the engines
        assert (cpu.model_field("actuator_delay") > 0).any()
    errors = []
    warp_step = warp.step

    def step_both(substeps: int = 1):
        _copy_state(warp, cpu)
        cpu.step(substeps)
        report = warp_step(substeps)
        dqvel = (warp.qvel.double().cpu() - cpu.qvel)[:, 6:].abs().amax(dim=1)
        errors.append(dqvel.numpy())
        return report

    warp.step = step_both
    gen = torch.Generator().manual_seed(0)
    for _ in range(steps):
        env.step((0.3 * torch.randn(n, 21, generator=gen)).to(env.device))
    errors = np.concatenate(errors)  # worst joint, per world and control step
    assert errors.size == n * steps
    # measured on Warp's CPU device (seeds 0-2, with or without the delay): median 0.03-0.045
    # rad/s, 90th percentile 0.10-0.20, 4-7 % of steps above 0.3 and single steps up to ~4 rad/s,
    # where a contact exists in one engine and not the other
    assert np.median(errors) < ONE_STEP_MEDIAN_TOL, np.round(errors, 3)
    assert np.percentile(errors, 90) < ONE_STEP_P90_TOL, np.round(errors, 3)


@pytest.mark.parametrize("substeps", [1, 2, 3, 4])
def test_delay_is_whole_steps_in_float32_time_late_in_an_episode(substeps):
    """Warp keeps time in float32: a delay written as a whole number of steps was read one step
    further back from t ~ 16 s on (docs/sim.md); the value the randomizer writes is not."""
    from conftest import applied_delays

    from dbhl.sim.warp import WarpBackend

    lags = applied_delays(lambda m: WarpBackend(m, 1, device="cpu"), substeps,
                          (0.0, 8.0, 16.0, 19.0, 60.0))
    assert lags == {t0: {substeps} for t0 in lags}


def test_the_task_with_the_delay_from_the_same_states():
    """The task on both backends with every randomization on, the delay included, the CPU
    physics restarted from Warp's state before every control step (the task writes its own
    targets and disturbances, drawn from the same seed): each step's observations and reward
    terms then differ by one control step of engine difference, small in most worlds."""
    from dbhl.task.env import DbhlEnv
    from dbhl.task.registry import make_task_config

    n, steps = 16, 8
    cfg = make_task_config("dbhl", num_envs=n, track="flat_0.35")
    assert cfg.randomization.action_delay.enabled
    cpu_env, warp_env = (DbhlEnv(cfg, training=False, backend=b) for b in ("cpu", "warp"))
    cpu, warp = cpu_env.sim, warp_env.sim
    cpu_step = cpu.step

    def from_warps_state(substeps: int = 1):
        _copy_state(warp, cpu, ("time", "qpos", "qvel", "act", "history", "qacc_warmstart"))
        return cpu_step(substeps)

    cpu.step = from_warps_state
    gen = torch.Generator().manual_seed(0)
    rewards_close = []
    for _ in range(steps):
        actions = 0.3 * torch.randn(n, 21, generator=gen)
        obs_c, _, done_c, ex_c = cpu_env.step(actions)
        obs_w, _, done_w, ex_w = warp_env.step(actions)
        assert torch.equal(done_c, done_w)
        worst = (obs_w["policy"] - obs_c["policy"]).abs().amax(dim=1)
        # measured on Warp's CPU device: median 0.003-0.005; single worlds up to 0.15 (a contact
        # event, which the observation's history then carries for a few steps)
        assert worst.median() < 1e-2, worst
        critic = (obs_w["critic"][:, :349] - obs_c["critic"][:, :349]).abs().amax(dim=1)
        assert critic.median() < 1e-2, critic
        tol = 5e-3 + 0.05 * ex_c["reward_terms"].abs()
        rewards_close.append(((ex_w["reward_terms"] - ex_c["reward_terms"]).abs() <= tol).all(1))
    assert torch.cat(rewards_close).float().mean() >= 0.9


def test_a_world_out_of_constraint_rows_is_reset_as_unstable(capsys):
    """Warp allocates constraint rows per world up front; a world that needs more has dropped
    constraints (wrong physics): it is reported unstable, counted, and warned about once."""
    from conftest import home_state

    from dbhl.errors import DbhlError
    from dbhl.scene import build_scene
    from dbhl.sim.warp import WarpBackend

    model = build_scene(sleep=False)
    with pytest.raises(DbhlError, match="njmax"):
        WarpBackend(model, 2, device="cpu", njmax=-1)
    warp = WarpBackend(model, 2, device="cpu", njmax=8)  # standing on two feet needs ~32
    qpos, qvel, ctrl = home_state(model, 2)
    qpos[0, 2] += 1.0  # world 0 in the air: no contact
    warp.reset(torch.arange(2), qpos, qvel, ctrl)
    report = warp.step(1)
    assert report.unstable.tolist() == [False, True] and warp.total_overflow == 1
    assert warp.total_unstable == 1
    assert "ran out of constraint rows (njmax=8)" in capsys.readouterr().err
    warp.reset(torch.tensor([1]), qpos[1:] + torch.tensor([0, 0, 1.0] + [0] * (model.nq - 3)),
               qvel[1:], ctrl[1:])  # the reset clears it
    assert warp.step(1).num_unstable == 0


def test_the_gpu_benchmark_runs_on_warps_cpu_device():
    """benchmarks/gpu.sh's code, tiny, on Warp's CPU device: the smoke run of the GPU benchmark."""
    from dbhl.bench import gpu

    rows = [gpu.task_rate(2, "cpu", steps=3, warmup=1)]
    train = gpu.train_rate(2, "cpu", iterations=1)
    floor = gpu.cpu_floor(num_worlds=2, control_steps=5)
    for r in rows + [train, floor]:
        assert r["env_steps_per_s"] > 0
    assert rows[0]["physics_env_steps_per_s"] > 0 and rows[0]["overflow"] == 0
    table = gpu.format_table({"device": "Warp CPU device", "cpu_floor": floor, "task": rows,
                              "train": train})
    assert "| task, random actions | 2 |" in table and "PPO end to end" in table


@needs_cuda
def test_cuda_graph_replays_the_same_physics():
    """The captured substep loop (CUDA graph) against the same launches one by one, also after
    set_const (which makes the graph be captured again)."""
    from conftest import home_state

    from dbhl.scene import build_scene
    from dbhl.sim.warp import WarpBackend

    model = build_scene(sleep=False)
    n = 64
    graphed, plain = (WarpBackend(model, n, device="cuda", graph=g) for g in (True, False))
    qpos, qvel, ctrl = (t.cuda() for t in home_state(model, n))
    gen = torch.Generator(device="cuda").manual_seed(0)
    for b in (graphed, plain):
        b.reset(torch.arange(n, device="cuda"), qpos, qvel, ctrl)
    for k in range(50):
        if k == 25:  # heavier torsos: set_const, a new capture
            for b in (graphed, plain):
                b.model_field("body_mass")[:, 1] *= 1.2
                b.commit_model_fields()
        targets = ctrl + 0.1 * torch.randn(ctrl.shape, generator=gen, device="cuda")
        for b in (graphed, plain):
            b.ctrl[:] = targets
            assert b.step(4).num_unstable == 0
    torch.testing.assert_close(graphed.qpos, plain.qpos, atol=1e-4, rtol=0)
