"""The evaluator's / deployment's observation builder (from the contract and raw robot readings:
motor q, dq, the torso IMU) equals the training task's observation for the same simulated
states, so a sim-to-sim gap is never a bookkeeping bug."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dbhl.errors import DbhlError
from dbhl.export import policy_contract
from dbhl.runtime.observer import Observer
from dbhl.task.env import DbhlEnv
from dbhl.task.registry import make_task_config


def _contract(env: DbhlEnv) -> dict:
    size = env.get_observations()["policy"].shape[1]
    return json.loads(json.dumps(policy_contract(env, input_size=size,
                                                 output_size=env.num_actions,
                                                 groups=["policy"])))


def _readings(env: DbhlEnv) -> tuple[np.ndarray, ...]:
    """What rt/lowstate would carry: motor q, dq (qpos/qvel past the free joint, motor order),
    the torso IMU's quaternion and gyro (MuJoCo's sensors at the IMU site)."""
    m = env.model
    sd = env.sim.sensordata.numpy()

    def sensor(name: str) -> np.ndarray:
        s = m.sensor(name)
        return sd[:, int(s.adr[0]):int(s.adr[0]) + int(s.dim[0])].astype(np.float64)

    qpos, qvel = env.sim.qpos.numpy(), env.sim.qvel.numpy()
    return qpos[:, 7:].copy(), qvel[:, 6:].copy(), sensor("imu_quat"), sensor("imu_gyro")


@pytest.mark.parametrize("task", ["dbhl", "dbhl-no-upper", "urg"])
def test_observer_equals_the_task_observation_over_a_rollout_with_resets(task):
    n = 6
    env = DbhlEnv(make_task_config(task, num_envs=n, track="flat_0.30"), training=False)
    contract = _contract(env)
    motors = [j["name"] for j in contract["joints"]]
    joint_names = [env.model.joint(i).name for i in range(1, env.model.njnt)]
    assert joint_names == motors  # qpos[7:] is in motor order
    observer = Observer(contract, n)
    gen = torch.Generator().manual_seed(1)
    obs = env.get_observations()["policy"].numpy()
    worst, resets = 0.0, 0
    for step in range(60):
        q, dq, iq, ig = _readings(env)
        mine = observer.observe(q, dq, iq, ig, env.command.numpy(), env.actions.numpy())
        # the heading command is the observer's own, from its IMU-derived yaw
        if step > 0:
            r, _ = observer.pelvis_state(iq, ig, q, dq)
            own = observer.heading_command(np.zeros(n), r)
            np.testing.assert_allclose(own[:, 2], env.command.numpy()[:, 2], atol=1e-5)
        worst = max(worst, float(np.abs(mine - obs).max()))
        np.testing.assert_allclose(mine, obs, atol=2e-5, rtol=0, err_msg=f"step {step}")
        actions = 0.8 * torch.randn(n, env.num_actions, generator=gen)
        out, _, dones, _ = env.step(actions)
        obs = out["policy"].numpy()
        done = dones.numpy() > 0
        resets += int(done.sum())
        observer.reset(np.flatnonzero(done))
    assert resets > 0, "the rollout should cover resets (history refills)"
    assert worst < 2e-5


def test_pelvis_frame_from_the_torso_imu_through_the_waist_joint():
    env = DbhlEnv(make_task_config("dbhl", num_envs=4, track="flat_0.35"), training=False)
    observer = Observer(_contract(env), 4)
    gen = torch.Generator().manual_seed(0)
    for _ in range(15):  # the random actions swing the waist
        env.step(torch.randn(4, env.num_actions, generator=gen))
    q, dq, iq, ig = _readings(env)
    waist = observer.waist_id
    assert np.abs(q[:, waist]).max() > 0.02 and np.abs(dq[:, waist]).max() > 0.05
    r, w = observer.pelvis_state(iq, ig, q, dq)
    m = env.model
    sd = env.sim.sensordata.numpy()
    adr = int(m.sensor("pelvis_gyro").adr[0])
    np.testing.assert_allclose(w, sd[:, adr:adr + 3], atol=1e-5)  # MuJoCo's pelvis gyro
    from dbhl.runtime.frames import quat_to_matrix

    adr = int(m.sensor("pelvis_quat").adr[0])
    np.testing.assert_allclose(r, quat_to_matrix(sd[:, adr:adr + 4]), atol=1e-5)


def test_observer_rejects_wrong_shapes_and_unmeasurable_terms():
    env = DbhlEnv(make_task_config("dbhl", num_envs=1, track="flat_0.35"), training=False)
    contract = _contract(env)
    observer = Observer(contract, 2)
    with pytest.raises(DbhlError, match=r"q has shape \(2, 5\); allowed: \(2, 27\)"):
        observer.observe(np.zeros((2, 5)), np.zeros((2, 27)), np.zeros((2, 4)),
                         np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 21)))
    critic = dict(contract, onnx=dict(contract["onnx"], groups=["critic"]))
    with pytest.raises(DbhlError, match="does not measure"):
        Observer(critic, 1)
