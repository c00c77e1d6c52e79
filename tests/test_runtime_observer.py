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


# ---------------------------------------------------------------- contract fallbacks
def _copy_policy(tmp_path, contract: dict | None = None, *, embed: bool = True):
    """The shipped policy in tmp_path, its contract replaced by `contract` (also inside the
    ONNX file unless embed=False, which leaves the ONNX without a copy)."""
    import onnx

    from dbhl.cli.demo import SHIPPED
    from dbhl.runtime.contract import METADATA_KEY, load_contract

    contract = contract if contract is not None else load_contract(SHIPPED)
    model = onnx.load(str(SHIPPED / "policy.onnx"))
    del model.metadata_props[:]
    if embed:
        entry = model.metadata_props.add()
        entry.key, entry.value = METADATA_KEY, json.dumps(contract, sort_keys=True)
    onnx.save(model, str(tmp_path / "policy.onnx"))
    (tmp_path / "policy.json").write_text(json.dumps(contract))
    return tmp_path


def test_an_onnx_without_its_contract_is_refused_unless_unverified(tmp_path, capsys):
    from dbhl.runtime.contract import load_policy
    from dbhl.runtime.policy import OnnxPolicy

    path = _copy_policy(tmp_path, embed=False)
    with pytest.raises(DbhlError, match="carries no copy of its contract") as err:
        load_policy(path)
    assert "\n" not in str(err.value)
    with pytest.raises(DbhlError, match="carries no copy of its contract"):
        OnnxPolicy(path)
    assert capsys.readouterr().err == ""
    session, contract = load_policy(path, unverified=True)
    assert contract["onnx"]["input_size"] == 279
    assert "NOT checked" in capsys.readouterr().err
    assert OnnxPolicy(path, unverified=True).num_actions == 21


def test_a_contract_without_its_imu_entry_is_refused_unless_the_imu_is_the_pelvis():
    env = DbhlEnv(make_task_config("dbhl", num_envs=1, track="flat_0.35"), training=False)
    contract = _contract(env)
    bare = {k: v for k, v in contract.items() if k != "imu"}
    with pytest.raises(DbhlError, match="no 'imu' entry") as err:
        Observer(bare, 1)
    assert "\n" not in str(err.value)
    observer = Observer(bare, 1, imu_at_pelvis=True)
    q, dq = np.zeros((1, 27)), np.zeros((1, 27))
    motors = [j["name"] for j in bare["joints"]]
    q[0, motors.index("torso_joint")] = 0.7  # the waist turned: no effect on a pelvis IMU
    r, w = observer.pelvis_state(np.array([[1.0, 0, 0, 0]]), np.array([[0.1, 0.2, 0.3]]), q, dq)
    np.testing.assert_allclose(r[0], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(w[0], [0.1, 0.2, 0.3], atol=1e-12)
    with pytest.raises(DbhlError, match="imu_at_pelvis"):
        Observer(contract, 1, imu_at_pelvis=True)  # the contract says where it is
    for key, value in (("waist_joint", "no_such_joint"), ("torso_in_pelvis", [0, 0, 0, 0]),
                       ("waist_axis", None)):
        broken = dict(contract, imu={k: v for k, v in contract["imu"].items() if k != key})
        if value is not None:
            broken["imu"][key] = value
        with pytest.raises(DbhlError, match=key):
            Observer(broken, 1)


def test_a_contract_naming_an_action_joint_it_lacks_is_one_line(tmp_path):
    from dbhl.cli.demo import SHIPPED
    from dbhl.runtime.contract import load_contract
    from dbhl.runtime.policy import OnnxPolicy

    contract = load_contract(SHIPPED)
    contract["joints"] = [j for j in contract["joints"] if j["name"] != "left_knee_joint"]
    with pytest.raises(DbhlError, match="left_knee_joint"):
        OnnxPolicy(_copy_policy(tmp_path, contract))


# ---------------------------------------------------------------- the stated conventions
def test_a_fresh_contract_states_its_version_and_conventions(tmp_path):
    """Each convention an independent implementer needs, read from a freshly built contract,
    and checked against what the task does where a short run shows it."""
    from dbhl.runtime import contract as contract_module
    from dbhl.task.randomization import delay_substeps

    env = DbhlEnv(make_task_config("dbhl", num_envs=2, track="flat_0.35"), training=False)
    contract = _contract(env)
    assert contract.get("version") == 2 and contract["format"] == "dbhl-policy/2"
    assert contract_module.CONTRACT_VERSION == 2
    conv = contract["conventions"]
    # the PD law, the motor's torque limit included
    pd = conv["pd_law"]
    assert pd["torque"] == "clip(kp * (target - q) - kd * dq, -effort_limit, effort_limit)"
    assert pd["target_velocity"] == 0.0 and pd["feedforward_torque"] == 0.0
    rnd = env.cfg.randomization
    assert pd["training_kp_factor"] == list(rnd.kp.scale)
    assert pd["training_kd_factor"] == list(rnd.kd.scale)
    assert pd["held"] == "zero-order, for the control step (substeps physics steps)"
    # the action delay trained with
    delay = conv["action_delay"]
    assert delay["delay_ms"] == list(rnd.action_delay.delay_ms) == [4.0, 20.0]
    steps = [int(delay_substeps(torch.tensor(v / 1e3), env.cfg.sim.timestep))
             for v in rnd.action_delay.delay_ms]
    assert delay["physics_steps"] == steps == [1, 4]
    assert "previous control step's target" in delay["during_the_delay"]
    # the command's frame, the quaternion's order
    assert conv["command_frame"]["v_x, v_y"].startswith("pelvis heading (yaw) frame")
    assert "vertical" in conv["command_frame"]["w_z"]
    assert conv["quaternion_order"] == ["w", "x", "y", "z"]
    assert "IMU site -> world" in conv["quaternion_frame"]
    assert "IMU site frame" in conv["gyroscope_frame"]
    # the histories at a reset and the first last_action
    assert conv["history_at_reset"].startswith("every step of a term's history holds")
    last = conv["last_action"]
    assert last["value"].startswith("the previous policy output clipped to +-actions.clip")
    assert last["at_the_first_step"] == "zeros"
    # the yaw of the heading rule, the pelvis frame from the torso IMU
    assert conv["heading_yaw"].startswith("yaw of the pelvis's x axis")
    pelvis = conv["pelvis_from_imu"]
    assert pelvis["R_pelvis"] == "R_imu S^T J(q_waist)^T B^T"
    assert pelvis["w_pelvis"] == "B J(q_waist) (S w_imu - dq_waist a)"
    # the listed noise
    assert conv["observation_noise"].startswith("training only")
    assert conv["action_noise"]["training_only"] is True
    assert conv["action_noise"]["sigma"] == rnd.action_noise.sigma
    # ... and what the task does: the last action at a reset is zero, after a step it is the
    # clipped action; the first observation fills each history
    layout = {t["name"]: t for t in contract["observations"]["policy"]}
    obs = env.get_observations()["policy"].numpy()
    la, jp = layout["last_action"], layout["joint_pos"]
    assert np.all(obs[:, la["start"]:la["stop"]] == 0.0)
    hist = obs[:, jp["start"]:jp["stop"]].reshape(2, jp["history"], jp["dim"])
    assert np.all(hist == hist[:, :1])
    out, *_ = env.step(torch.full((2, env.num_actions), 25.0))
    newest = out["policy"].numpy()[:, la["stop"] - la["dim"]:la["stop"]]
    np.testing.assert_allclose(newest[:, :env.num_actions] / np.asarray(la["scale"]),
                               contract["actions"]["clip"])
    # a version-1 contract (no version, no conventions) still loads; mixed numbers do not
    path = tmp_path / "policy.json"
    old = {k: v for k, v in contract.items() if k not in ("version", "conventions")}
    path.write_text(json.dumps(dict(old, format="dbhl-policy/1")))
    assert contract_module.load_contract(path)["format"] == "dbhl-policy/1"
    path.write_text(json.dumps(dict(contract, format="dbhl-policy/1")))
    with pytest.raises(DbhlError, match="version 2 but format 'dbhl-policy/1'"):
        contract_module.load_contract(path)
