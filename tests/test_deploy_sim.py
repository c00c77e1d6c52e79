"""The simulated robot without DDS: its motor law against MuJoCo's own actuator forces, its
LowState against MuJoCo's sensors, dropped commands, the remote script, and the deployment
controller driving it in lockstep through the safety sequence to a stand."""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest
from conftest import feet_collide

from dbhl.cli.demo import PREVIOUS, SHIPPED
from dbhl.deploy.controller import Controller, DeployConfig, Phase
from dbhl.deploy.messages import LowCmd, MotorCmd, parse_remote
from dbhl.deploy.remote_script import RemoteScript, parse_script
from dbhl.deploy.simrobot import SimRobot, SimRobotConfig, rpy_of_quat
from dbhl.errors import DbhlError
from dbhl.runtime.policy import OnnxPolicy


def _cmd(robot: SimRobot, **motor) -> LowCmd:
    cmd = LowCmd(mode_machine=robot.cfg.mode_machine)
    for i in range(robot.nmotor):
        cmd.motor_cmd[i] = MotorCmd(**motor)
    cmd.pack()
    return cmd


def test_the_motor_law_is_the_robots():
    """tau = tau_ff + kp (q_cmd - q) + kd (dq_cmd - dq), clipped to the effort limit, checked on
    MuJoCo's actuator forces after a step of the hoisted robot."""
    robot = SimRobot(SimRobotConfig(hoisted=True, script=""))
    rng = np.random.default_rng(0)
    n = robot.nmotor
    cmd = LowCmd(mode_machine=6)
    q_cmd, dq_cmd = rng.uniform(-0.3, 0.3, n), rng.uniform(-1, 1, n)
    tau_ff, kp, kd = rng.uniform(-5, 5, n), rng.uniform(20, 200, n), rng.uniform(1, 5, n)
    for i in range(n):
        cmd.motor_cmd[i] = MotorCmd(1, q_cmd[i], dq_cmd[i], tau_ff[i], kp[i], kd[i])
    cmd.motor_cmd[4].mode = 0  # a disabled motor gives no torque
    cmd.pack()
    assert robot.apply(cmd)
    robot.advance()
    d, m = robot.data, robot.model
    mujoco.mj_forward(m, d)
    q, dq = d.qpos[7:7 + n], d.qvel[6:6 + n]
    f32 = lambda x: x.astype(np.float32).astype(np.float64)  # noqa: E731 (the wire is float32)
    law = f32(tau_ff) + f32(kp) * (f32(q_cmd) - q) + f32(kd) * (f32(dq_cmd) - dq)
    limit = m.actuator_forcerange[:n, 1]
    want = np.clip(law, -limit, limit)
    want[4] = 0.0
    np.testing.assert_allclose(d.actuator_force[:n], want, atol=1e-6)


def test_lowstate_reports_mujocos_sensors():
    robot = SimRobot(SimRobotConfig(script="0:ly=0.5"))
    robot.apply(_cmd(robot, mode=1, kp=100.0, kd=2.0))
    for _ in range(5):
        robot.advance()
    st = robot.state()
    d, n = robot.data, robot.nmotor
    assert st.crc_ok() and st.tick == round(d.time * 1000) + 1
    np.testing.assert_allclose([s.q for s in st.motor_state[:n]], d.qpos[7:7 + n], atol=1e-12)
    np.testing.assert_allclose([s.tau_est for s in st.motor_state[:n]], d.actuator_force[:n])
    imu = d.site("imu")
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.array(st.quaternion))
    np.testing.assert_allclose(mat.reshape(3, 3), imu.xmat.reshape(3, 3), atol=1e-9)
    roll, pitch, yaw = st.rpy  # ZYX angles rebuild the same rotation
    rz, ry, rx = (_rot(2, yaw), _rot(1, pitch), _rot(0, roll))
    np.testing.assert_allclose(rz @ ry @ rx, imu.xmat.reshape(3, 3), atol=1e-9)
    assert parse_remote(st.wireless_remote).ly == pytest.approx(0.5)


def _rot(axis: int, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    i, j = [k for k in range(3) if k != axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    if axis == 1:
        r[i, j], r[j, i] = s, -s
    return r


def test_rpy_of_a_known_rotation():
    half = math.pi / 8  # 45 degrees of yaw
    assert rpy_of_quat(np.array([math.cos(half), 0, 0, math.sin(half)])) == pytest.approx(
        (0.0, 0.0, math.pi / 4))


def test_bad_crc_and_foreign_mode_machine_are_dropped_and_counted():
    robot = SimRobot(SimRobotConfig(hoisted=True, script=""))
    good = _cmd(robot, mode=1, kp=50.0, kd=1.0)
    bad = _cmd(robot, mode=1, kp=500.0, kd=1.0)
    bad.crc ^= 1
    foreign = _cmd(robot, mode=1, kp=500.0, kd=1.0)
    foreign.mode_machine = 5
    foreign.pack()
    assert robot.apply(good) and not robot.apply(bad) and not robot.apply(foreign)
    s = robot.stats
    assert (s.commands_received, s.commands_applied, s.crc_failures,
            s.mode_machine_mismatches) == (3, 1, 1, 1)
    np.testing.assert_allclose(robot.model.actuator_gainprm[:robot.nmotor, 0], 50.0)


def test_remote_script():
    script = RemoteScript(parse_script("1:start, 4:A 4:release 4.5:ly=1.0"))
    assert parse_remote(script.remote(1.1)).buttons == {"start"}
    assert parse_remote(script.remote(1.3)).buttons == set()
    assert not script.released(3.9) and script.released(4.0)
    assert parse_remote(script.remote(5.0)).ly == 1.0
    for bad in ("start", "1:Z", "x:A", "1:ly=2", "-1:A"):
        with pytest.raises(DbhlError, match="remote script"):
            parse_script(bad)
    with pytest.raises(DbhlError, match="unknown track"):
        SimRobot(SimRobotConfig(track="moon"))


@pytest.mark.parametrize("on", [False, True])
def test_the_simulated_robots_legs_collide_when_asked(on):
    m = SimRobot(SimRobotConfig(hoisted=True, script="", leg_collision=on)).model
    assert feet_collide(m) == on


def _lockstep(policy, cfg: DeployConfig) -> tuple[SimRobot, Controller, list[Phase]]:
    """The safety sequence on the simulated robot, commands applied as they are computed: in
    the air through zero torque and the move, released at A (3 s), the left stick forward
    (0.5 m/s) at 3.5 s, 13.5 s in all; the phases the controller went through."""
    robot = SimRobot(SimRobotConfig(script="0.5:start 3:A 3:release 3.5:ly=1.0"))
    ctl = Controller(OnnxPolicy(policy), cfg)
    phases, t = [], 0.0
    per_cycle = round(ctl.policy.control_dt / robot.period)
    for k in range(round(13.5 / robot.period)):
        if k % per_cycle == 0:
            cmd = ctl.cycle(robot.state(), t)
            cmd.pack()
            assert robot.apply(cmd) or ctl.phase is Phase.WAIT
            if not phases or phases[-1] != ctl.phase:
                phases.append(ctl.phase)
        robot.advance()
        t += robot.period
    return robot, ctl, phases


def test_the_controller_walks_the_simulated_robot_in_lockstep():
    """The shipped policy walks the simulated robot for 10 s on planar ground with the default
    range margin, without a fall, at least 1 m forward (docs/results.md)."""
    robot, _, phases = _lockstep(SHIPPED, DeployConfig())
    assert phases == [Phase.ZERO_TORQUE, Phase.MOVE, Phase.HOLD, Phase.POLICY]
    s = robot.stats
    assert s.crc_failures == 0 and s.released_sim_s is not None
    assert not s.fell and s.walk_time_s >= 10.0
    assert s.min_pelvis_height_after_release > 0.8
    assert s.x_displacement >= 1.0, s.x_displacement


def test_the_heading_rule_keeps_the_walk_straight():
    """The policy was trained with the yaw-rate command from the heading rule; given a zero
    yaw rate from the stick instead (no heading hold) it turns away (docs/deploy.md)."""
    held, _, _ = _lockstep(SHIPPED, DeployConfig())
    free, _, _ = _lockstep(SHIPPED, DeployConfig(heading_hold=False))
    yaw = [abs(rpy_of_quat(r.data.qpos[3:7])[2]) for r in (held, free)]
    assert yaw[0] < 0.3 and yaw[1] > 0.6, yaw
    lateral = [abs(float(r.data.qpos[1])) for r in (held, free)]  # off the straight line
    assert lateral[0] < 0.3 and lateral[1] > lateral[0] + 1.0, lateral


def test_the_former_policy_stands_the_simulated_robot_with_a_wide_range_margin():
    """The former shipped policy (balances, does not walk) keeps the robot up for 10 s; its
    ankle-pitch targets lie up to ~0.36 rad past the range, so it needs a 0.3 rad range margin
    (with the default 0.03 it falls after ~7.5 s)."""
    robot, ctl, _ = _lockstep(PREVIOUS, DeployConfig(range_margin=0.3))
    assert ctl.phase is Phase.POLICY and not robot.stats.fell
    assert robot.stats.walk_time_s >= 10.0


def test_the_sim_robots_stats_are_written_off_its_real_time_loop(tmp_path, monkeypatch):
    """`dbhl sim-robot` hands its stats to a writer thread: handing them over does not wait for a
    slow write (an fsync can take tens of ms, the loop's period is 4 ms), the newest snapshot
    wins over one not yet written, and closing writes the final stats."""
    import threading
    import time

    from dbhl.deploy import robot_server

    written, writing = [], threading.Event()
    real_write = robot_server.write_json

    def slow_write(path, data):
        writing.set()
        time.sleep(0.3)
        written.append(data["n"])
        return real_write(path, data)

    monkeypatch.setattr(robot_server, "write_json", slow_write)
    path = tmp_path / "robot.json"
    writer = robot_server.StatsWriter(str(path))
    writer.put({"n": 1})
    assert writing.wait(5)
    writing.clear()
    t = time.perf_counter()
    for n in (2, 3, 4):
        writer.put({"n": n})
    assert time.perf_counter() - t < 0.05  # not behind the 0.3 s write
    assert writing.wait(5)  # write 1 ended, the newest (4) is being written; 2 and 3 dropped
    writer.close({"n": 5})
    assert written == [1, 4, 5]
    assert json.loads(path.read_text()) == {"n": 5}
