"""`dbhl deploy`'s loop on a fake clock and a fake robot: cycles on absolute deadlines (no drift,
late cycles skipped and counted), the dry run, select -> damping -> exit, no LowState -> a
one-line error with damping sent meanwhile, the cycle log and its plot."""

from __future__ import annotations

import numpy as np
import pytest

from dbhl.cli.demo import SHIPPED
from dbhl.deploy.controller import Controller, DeployConfig
from dbhl.deploy.cycle_log import plot_cycle_log, read_cycle_log
from dbhl.deploy.loop import LoopConfig, Transport, run_loop
from dbhl.deploy.messages import LowState, MotorState, make_remote
from dbhl.errors import DbhlError
from dbhl.runtime.policy import OnnxPolicy


class FakeClock:
    """Time moves only by sleeping and by the compute time a fake robot charges per cycle."""

    def __init__(self) -> None:
        self.now = 100.0
        self.sleeps: list[float] = []

    def clock(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.now += max(s, 1e-6)  # a sleep(0) still lets time pass


class FakeRobot:
    """Sends a LowState per receive (remote per the script) and records commands."""

    def __init__(self, clock: FakeClock, policy: OnnxPolicy, script=lambda t: (),
                 compute=lambda k: 0.002, silent: bool = False) -> None:
        self.clock, self.policy, self.script, self.compute = clock, policy, script, compute
        self.silent, self.k, self.sent = silent, 0, []
        self.t0 = clock.now

    def receive(self) -> LowState | None:
        self.k += 1
        self.clock.now += self.compute(self.k)  # the cycle's work
        if self.silent:
            return None
        st = LowState(mode_machine=6, tick=self.k,
                      wireless_remote=make_remote(self.script(self.clock.now - self.t0)))
        st.motor_state[:len(self.policy.default)] = [MotorState(q=float(q))
                                                     for q in self.policy.default]
        st.pack()
        return st

    def transport(self) -> Transport:
        return Transport(self.receive, self.sent.append, "fake")


def _setup(**robot):
    clock = FakeClock()
    policy = OnnxPolicy(SHIPPED)
    ctl = Controller(policy, DeployConfig(command=(0.3, 0.0, 0.0)))
    return clock, policy, ctl, FakeRobot(clock, policy, **robot)


def test_cycles_start_on_absolute_deadlines_and_late_ones_are_skipped(tmp_path):
    # every 50th cycle takes 45 ms (two periods late): the loop skips, never drifts
    clock, policy, ctl, robot = _setup(compute=lambda k: 0.045 if k % 50 == 0 else 0.003)
    log = tmp_path / "run.jsonl"
    stats = run_loop(ctl, robot.transport(), LoopConfig(log_path=str(log), max_s=4.0),
                     clock=clock.clock, sleep=clock.sleep)
    header, cycles = read_cycle_log(log)
    dt = policy.control_dt
    starts = np.array([c["t"] for c in cycles])
    k = np.round(starts / dt)
    # each cycle began at its deadline t0 + k * dt (no accumulated error), k strictly rising
    np.testing.assert_allclose(starts, k * dt, atol=2e-6)
    assert np.all(np.diff(k) >= 1)
    assert stats["skipped"] == int(np.sum(np.diff(k) - 1)) > 0
    assert stats["exit"] == "stop" and cycles[-1]["phase"] == "damping"
    assert header["control_dt"] == dt and len(stats) and stats["sent"] == len(cycles)
    assert plot_cycle_log(log, tmp_path / "run.png").stat().st_size > 10_000


def test_dry_run_sends_nothing_and_select_ends_with_damping(tmp_path):
    def script(t):  # start, A after the move, select 2 s into the policy
        return (("start",) if 0.1 < t < 0.3 else ("A",) if 2.6 < t < 2.8 else
                ("select",) if 4.8 < t < 5.0 else ())

    clock, policy, ctl, robot = _setup(script=script)
    log = tmp_path / "dry.jsonl"
    stats = run_loop(ctl, robot.transport(), LoopConfig(dry_run=True, log_path=str(log),
                                                        exit_damping_s=0.5),
                     clock=clock.clock, sleep=clock.sleep)
    assert robot.sent == [] and stats["sent"] == 0
    assert stats["exit"] == "select" and stats["damping_reason"] == "select"
    _, cycles = read_cycle_log(log)
    phases = list(dict.fromkeys(c["phase"] for c in cycles))
    assert phases == ["zero_torque", "move", "hold", "policy", "damping"]
    policy_cycles = [c for c in cycles if c["phase"] == "policy"]
    assert len(policy_cycles[0]["obs"]) == policy.contract["onnx"]["input_size"]
    assert len(policy_cycles[0]["action"]) == policy.num_actions
    damping = [c for c in cycles if c["phase"] == "damping"]
    assert damping[-1]["t"] - damping[0]["t"] == pytest.approx(0.5, abs=policy.control_dt)


def test_no_lowstate_is_a_one_line_error_after_damping():
    clock, policy, ctl, robot = _setup(silent=True)
    with pytest.raises(DbhlError, match="no LowState on rt/lowstate .fake. within 1 s"):
        run_loop(ctl, robot.transport(), LoopConfig(wait_s=1.0), clock=clock.clock,
                 sleep=clock.sleep)
    assert len(robot.sent) >= 50  # damping every cycle while waiting, and after
    assert all(c.motor_cmd[0].kp == 0 and c.motor_cmd[0].kd == 8 and c.crc_ok()
               for c in robot.sent)


def test_a_bad_crc_lowstate_is_dropped(capsys):
    """Only corrupt LowStates: none is taken, so the wait for a first LowState times out."""
    clock, policy, ctl, robot = _setup()
    good = robot.receive

    def corrupt() -> LowState:
        st = good()
        st.crc ^= 0xFF
        return st

    with pytest.raises(DbhlError, match="no LowState"):
        run_loop(ctl, Transport(corrupt, robot.sent.append, "fake"), LoopConfig(wait_s=0.5),
                 clock=clock.clock, sleep=clock.sleep)
    assert ctl.last_state is None
    assert "LowState with a bad CRC dropped" in capsys.readouterr().err


def test_realtime_request_warns_when_denied(monkeypatch, capsys):
    import os

    from dbhl.deploy.realtime import request_realtime

    def deny(*_):
        raise PermissionError("Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", deny)
    assert request_realtime(80, "dbhl deploy") is False
    assert "SCHED_FIFO 80 not granted" in capsys.readouterr().err
    with pytest.raises(DbhlError, match="1..99"):
        request_realtime(0, "dbhl deploy")


def test_a_clipped_command_is_announced_once_and_a_bad_reading_is_logged(tmp_path, capsys):
    """--command beyond the contract's ranges: one notice at start. A zero IMU quaternion in
    the policy phase: damping, the reason printed once and in the cycle log, and no command
    with a NaN ever sent."""
    def script(t):
        return ("start",) if 0.1 < t < 0.3 else ("A",) if 2.6 < t < 2.8 else ()

    clock = FakeClock()
    policy = OnnxPolicy(SHIPPED)
    ctl = Controller(policy, DeployConfig(command=(3.0, 0.0, 0.0)))
    robot = FakeRobot(clock, policy, script=script)

    def receive() -> LowState:
        st = robot.receive()
        if clock.now - robot.t0 > 3.5:  # 0.7 s into the policy: the IMU reads zeros
            st.quaternion = (0.0, 0.0, 0.0, 0.0)
            st.pack()
        return st

    log = tmp_path / "run.jsonl"
    stats = run_loop(ctl, Transport(receive, robot.sent.append, "fake"),
                     LoopConfig(log_path=str(log), max_s=4.5),
                     clock=clock.clock, sleep=clock.sleep)
    err = capsys.readouterr().err
    assert err.count("clipped") == 1 and "[1, 0, 0]" in err
    assert err.count("damping: ") == 1 and "quaternion" in err
    assert stats["damping_reason"] == "bad_state" and "quaternion" in stats["fault"]
    _, cycles = read_cycle_log(log)
    phases = list(dict.fromkeys(c["phase"] for c in cycles))
    assert phases == ["zero_torque", "move", "hold", "policy", "damping"]
    first = next(c for c in cycles if c["phase"] == "damping")
    assert first["damping_reason"] == "bad_state" and "quaternion" in first["fault"]
    assert max(c["velocity_command"][0] for c in cycles if "velocity_command" in c) == 1.0
    values = np.array([[m.q, m.dq, m.tau, m.kp, m.kd] for c in robot.sent for m in c.motor_cmd])
    assert np.isfinite(values).all()
