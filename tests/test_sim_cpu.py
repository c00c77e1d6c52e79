"""The mujoco.batch backend: zero-copy state, exact physics, resets, health, per-world fields."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch
from conftest import home_state

from dbhl.errors import DbhlError
from dbhl.scene import HOME_KEY
from dbhl.sim import make_backend
from dbhl.sim.cpu import CpuBackend

N = 4


def _home(model, n=N):
    return home_state(model, n)


def _started(model, n=N, **kw) -> CpuBackend:
    be = make_backend("cpu", model, n, nthread=2, **kw)
    be.reset(torch.arange(n), *_home(model, n))
    return be


def test_state_tensors_are_views_of_the_batch(model):
    be = _started(model)
    assert be.qpos.data_ptr() == be.batch.bind("qpos").ctypes.data
    be.ctrl[1, 0] = 0.123
    assert be.batch.bind("ctrl")[1, 0] == 0.123
    assert be.qpos.shape == (N, model.nq) and be.sensordata.shape == (N, model.nsensordata)


def test_trajectories_equal_independent_mj_step_loops(model):
    """Each world must follow exactly what one MjData stepped by mj_step does."""
    be = _started(model)
    rng = np.random.default_rng(0)
    datas = [mujoco.MjData(model) for _ in range(N)]
    for d in datas:
        mujoco.mj_resetDataKeyframe(model, d, model.key(HOME_KEY).id)
    for _ in range(25):
        u = model.key_ctrl[0] + rng.uniform(-0.2, 0.2, (N, model.nu))
        be.ctrl[:] = torch.from_numpy(u)
        be.step(4)
        for w, d in enumerate(datas):
            d.ctrl[:] = u[w]
            for _ in range(4):
                mujoco.mj_step(model, d)
    for w, d in enumerate(datas):
        np.testing.assert_allclose(be.qpos[w].numpy(), d.qpos, atol=1e-10)
        np.testing.assert_allclose(be.qvel[w].numpy(), d.qvel, atol=1e-8)
        # stage "vel": position sensors describe the new state
        mujoco.mj_fwdPosition(model, d)
        mujoco.mj_sensorPos(model, d)
        np.testing.assert_allclose(be.sensor("pelvis_pos")[w].numpy(), d.qpos[:3], atol=1e-12)


def test_reset_of_a_subset_leaves_the_others(model):
    be = _started(model)
    for _ in range(5):
        be.step(4)
    before = be.qpos.clone()
    q, v, c = _home(model, 2)
    q[:, 0] = torch.tensor([3.0, -2.0])
    v[:, 0] = 0.5
    be.reset(torch.tensor([1, 3]), q, v, c)
    torch.testing.assert_close(be.qpos[[0, 2]], before[[0, 2]])
    torch.testing.assert_close(be.qpos[[1, 3]], q)
    torch.testing.assert_close(be.qvel[[1, 3]], v)
    # derived quantities follow the written state at once
    torch.testing.assert_close(be.sensor("pelvis_pos")[[1, 3]], q[:, :3])
    torch.testing.assert_close(be.body_pos(["pelvis"])[[1, 3], 0], q[:, :3])


def test_unstable_worlds_are_reported_not_raised(model):
    be = _started(model)
    be.qvel[2, 0] = float("nan")
    be.qpos[3, 2] = 1e12  # MuJoCo's bad-qpos guard resets the world silently; we must see it
    report = be.step(4)
    assert report.unstable.tolist() == [False, False, True, True]
    assert report.num_unstable == 2 and be.total_unstable == 2
    be.reset(torch.tensor([2, 3]), *[t[:2] for t in _home(model)])
    report = be.step(4)
    assert report.num_unstable == 0
    assert torch.isfinite(be.qpos).all()


def test_blow_up_beyond_max_qvel_is_unstable(model):
    be = _started(model, max_qvel=50.0)
    be.qvel[0, 10] = 1e4
    assert be.step(1).unstable[0]


def test_per_world_masses_and_gains(model):
    """World 1 gets a heavier torso and stiffer PD; it must match a single MjData so edited."""
    be = _started(model)
    torso = model.body("torso_link").id
    mass = be.model_field("body_mass")
    mass[1, torso] *= 1.2
    gain, bias = be.model_field("actuator_gainprm"), be.model_field("actuator_biasprm")
    gain[1, :, 0] *= 1.1
    bias[1, :, 1] *= 1.1
    be.commit_model_fields()
    be.reset(torch.arange(N), *_home(model))
    m1 = model.__copy__()
    m1.body_mass[torso] *= 1.2
    m1.actuator_gainprm[:, 0] *= 1.1
    m1.actuator_biasprm[:, 1] *= 1.1
    mujoco.mj_setConst(m1, mujoco.MjData(m1))
    d0, d1 = mujoco.MjData(model), mujoco.MjData(m1)
    for m, d in ((model, d0), (m1, d1)):
        mujoco.mj_resetDataKeyframe(m, d, 0)
    for _ in range(20):
        be.step(1)
        mujoco.mj_step(model, d0)
        mujoco.mj_step(m1, d1)
    np.testing.assert_allclose(be.qpos[0].numpy(), d0.qpos, atol=1e-10)
    np.testing.assert_allclose(be.qpos[1].numpy(), d1.qpos, atol=1e-10)
    assert not np.allclose(d0.qpos, d1.qpos, atol=1e-6)
    # derived constants followed the new mass
    assert be.batch.get_model(1).body_subtreemass[1] == pytest.approx(m1.body_subtreemass[1])


def test_bad_input_is_a_clear_error(model):
    with pytest.raises(DbhlError, match="num_worlds"):
        make_backend("cpu", model, 0)
    with pytest.raises(DbhlError, match="backend"):
        make_backend("gpu", model, 1)
    be = _started(model, 1)
    with pytest.raises(DbhlError, match="sensor"):
        be.sensor("no_such_sensor")
    with pytest.raises(DbhlError, match="model field"):
        be.model_field("geom_size")


def test_native_actuator_delay_holds_the_previous_target(model):
    """Per-world actuator_delay of k substeps == feeding the previous control step's target for
    the first k substeps by hand; and a reset's held ctrl fills the delay's history."""
    from dbhl.task.randomization import delayed_target

    dt = model.opt.timestep
    delays = torch.tensor([[0], [1], [2], [4]])
    native, manual = _started(model), _started(model)
    native.model_field("actuator_delay")[:] = (delays * dt).double()
    native.reset(torch.arange(N), *_home(model))  # history = the home ctrl
    rng = np.random.default_rng(1)
    previous = torch.tensor(model.key_ctrl[0]).repeat(N, 1)
    for _ in range(10):
        target = previous + torch.from_numpy(rng.uniform(-0.2, 0.2, (N, model.nu)))
        native.ctrl[:] = target
        native.step(4)
        for k in range(4):
            manual.ctrl[:] = delayed_target(previous, target, delays, k)
            manual.step(1)
        previous = target
    torch.testing.assert_close(native.qpos, manual.qpos, atol=1e-9, rtol=0)
    assert not torch.allclose(native.qpos[0], native.qpos[3], atol=1e-6)  # the delay matters


@pytest.mark.parametrize("substeps", [1, 2, 3, 4])
def test_actuator_delay_value_applies_whole_steps_late_in_an_episode(substeps):
    """The delay the randomizer writes is exactly `substeps` steps at any time in an episode."""
    from conftest import applied_delays

    lags = applied_delays(lambda m: CpuBackend(m, 1, nthread=1), substeps,
                          (0.0, 8.0, 16.0, 19.0, 60.0))
    assert lags == {t0: {substeps} for t0 in lags}
