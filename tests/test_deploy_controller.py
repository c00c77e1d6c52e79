"""The deployment controller's phases and safety logic, driven by scripted LowStates (no DDS):
the safety sequence, the watchdog, the clamps, mode_machine, the contract check."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from dbhl.cli.demo import SHIPPED
from dbhl.deploy.controller import Controller, DeployConfig, Phase
from dbhl.deploy.messages import LowState, MotorState, make_remote
from dbhl.errors import DbhlError
from dbhl.robot.figures import load_figures
from dbhl.runtime.policy import OnnxPolicy

DT = 0.02


def _state(tick: int, q: np.ndarray, buttons: tuple[str, ...] = ()) -> LowState:
    st = LowState(mode_machine=6, tick=tick, wireless_remote=make_remote(buttons))
    st.motor_state[:len(q)] = [MotorState(q=float(x)) for x in q]
    return st


def test_the_safety_sequence_and_the_watchdog():
    policy = OnnxPolicy(SHIPPED)
    ctl = Controller(policy, DeployConfig(command=(0.3, 0.0, 0.0)))
    n = len(policy.motor_names)
    q = np.zeros(n)
    cmd = ctl.cycle(None, 0.0)
    assert ctl.phase is Phase.WAIT and cmd.motor_cmd[0].kp == 0 and cmd.motor_cmd[0].kd == 8.0
    t = 0.0
    for k in range(1, 5):  # zero torque until start
        t = k * DT
        cmd = ctl.cycle(_state(k, q), t)
    assert ctl.phase is Phase.ZERO_TORQUE and cmd.motor_cmd[3].kp == 0 == cmd.motor_cmd[3].kd
    assert cmd.mode_machine == 6  # copied from LowState
    ctl.cycle(_state(5, q, ("start",)), t + DT)
    assert ctl.phase is Phase.MOVE
    mid = ctl.cycle(_state(6, q), t + DT + 1.0)  # halfway through the 2 s move
    np.testing.assert_allclose([m.q for m in mid.motor_cmd[:n]],
                               np.clip(0.5 * policy.default, ctl.lo, ctl.hi), atol=1e-6)
    ctl.cycle(_state(7, policy.default), t + DT + 2.01)
    assert ctl.phase is Phase.HOLD
    ctl.cycle(_state(8, policy.default, ("A",)), t + 2.05)
    assert ctl.phase is Phase.POLICY
    cmd = ctl.cycle(_state(9, policy.default), t + 2.07)
    targets = np.array([m.q for m in cmd.motor_cmd[:n]])
    assert np.all(targets >= ctl.lo - 1e-9) and np.all(targets <= ctl.hi + 1e-9)
    wrists = [i for i, name in enumerate(policy.motor_names) if "wrist" in name]
    np.testing.assert_allclose(targets[wrists], policy.default[wrists], atol=1e-6)
    assert all(m.mode == 1 for m in cmd.motor_cmd[:n])
    assert all(m.mode == 0 for m in cmd.motor_cmd[n:])
    # no fresh LowState for longer than the watchdog: damping
    cmd = ctl.cycle(None, t + 2.07 + 0.15)
    assert ctl.phase is Phase.DAMPING and cmd.motor_cmd[0].kp == 0.0
    assert cmd.motor_cmd[0].kd == 8.0


def test_targets_are_clamped_to_the_effort_limit():
    policy = OnnxPolicy(SHIPPED)
    ctl = Controller(policy)
    n = len(policy.motor_names)
    far = policy.default.copy()
    far[3] = 2.19  # the knee at its upper stop: the default pose is 1.83 rad away
    ctl.cycle(_state(1, far), 0.0)
    ctl.cycle(_state(2, far, ("start",)), DT)
    cmd = ctl.cycle(_state(3, far), DT + 1.9)
    pull = abs(policy.kp[3] * (cmd.motor_cmd[3].q - far[3]))
    assert pull == pytest.approx(policy.effort_limit[3], abs=1e-3)  # the clamp binds
    assert n == 27


def test_select_ends_in_damping_and_a_foreign_contract_is_refused(tmp_path):
    policy = OnnxPolicy(SHIPPED)
    ctl = Controller(policy)
    q = np.zeros(len(policy.motor_names))
    ctl.cycle(_state(1, q), 0.0)
    ctl.cycle(_state(2, q, ("select",)), DT)
    assert ctl.phase is Phase.DAMPING
    for f in ("policy.onnx", "policy.json"):
        shutil.copy(SHIPPED / f, tmp_path / f)
    contract = json.loads((tmp_path / "policy.json").read_text())
    contract["joints"] = contract["joints"][::-1]
    (tmp_path / "policy.json").write_text(json.dumps(contract))
    with pytest.raises(DbhlError):
        Controller(OnnxPolicy(tmp_path))


def _to_policy_phase(ctl: Controller, q: np.ndarray) -> float:
    ctl.cycle(_state(1, q), 0.0)
    ctl.cycle(_state(2, q, ("start",)), DT)
    ctl.cycle(_state(3, q), DT + 2.01)
    ctl.cycle(_state(4, q, ("A",)), DT + 2.03)
    assert ctl.phase is Phase.POLICY
    return DT + 2.03


def test_a_stuck_tick_is_stale():
    """A robot process that hangs but keeps a frozen LowState coming: same tick -> watchdog."""
    policy = OnnxPolicy(SHIPPED)
    ctl = Controller(policy, DeployConfig(command=(0.0, 0.0, 0.0), watchdog_s=0.1))
    t = _to_policy_phase(ctl, policy.default)
    frozen = _state(4, policy.default)
    for k in range(1, 10):
        ctl.cycle(frozen, t + k * DT)
    assert ctl.phase is Phase.DAMPING and ctl.damping_reason == "watchdog"


MARGIN = 0.03  # rad: how far past a joint's stop a target may lie (docs/deploy.md, Clamps)


def _motor_cmds(cmd) -> np.ndarray:
    return np.array([[m.q, m.dq, m.tau, m.kp, m.kd] for m in cmd.motor_cmd])


@pytest.mark.parametrize("side", ["upper", "lower"])
def test_targets_far_past_each_stop_are_clamped_to_the_range_plus_a_small_margin(side):
    """Each joint sits at its stop and the policy asks for 5 rad beyond it: the target lies at
    most MARGIN past the stop (kp * MARGIN into it), not range + effort / kp."""
    policy = OnnxPolicy(SHIPPED)
    ctl = Controller(policy, DeployConfig(command=(0.0, 0.0, 0.0)))
    figs = load_figures("h1_2")
    rng = np.array([figs.joint(j).range for j in policy.motor_names])
    stop = rng[:, 1] if side == "upper" else rng[:, 0]
    past = 5.0 if side == "upper" else -5.0
    t = _to_policy_phase(ctl, policy.default)
    ctl._policy_targets = lambda s: stop + past  # a policy gone wild
    cmd = ctl.cycle(_state(5, stop), t + DT)
    assert ctl.phase is Phase.POLICY
    targets = np.array([m.q for m in cmd.motor_cmd[:ctl.n]])
    np.testing.assert_allclose(targets, stop + np.sign(past) * MARGIN, atol=1e-6)
    into_stop = policy.kp * np.abs(targets - stop)
    assert np.all(into_stop <= policy.kp * MARGIN + 1e-6)
    assert into_stop[3] <= 300.0 * MARGIN + 1e-6  # the knee: 9 N m, not its 300 N m
    assert ctl.cfg.range_margin == MARGIN  # the default


def test_a_wider_margin_is_an_explicit_setting_bounded_by_the_effort_reach():
    policy = OnnxPolicy(SHIPPED)
    ctl = Controller(policy, DeployConfig(command=(0.0, 0.0, 0.0), range_margin=0.3))
    t = _to_policy_phase(ctl, policy.default)
    ctl._policy_targets = lambda s: policy.default + 10.0
    cmd = ctl.cycle(_state(5, policy.default), t + DT)
    targets = np.array([m.q for m in cmd.motor_cmd[:ctl.n]])
    figs = load_figures("h1_2")
    hi = np.array([figs.joint(j).range[1] for j in policy.motor_names])
    np.testing.assert_allclose(targets, np.minimum(hi + 0.3, policy.default + ctl.reach),
                               atol=1e-6)
    with pytest.raises(DbhlError, match="range_margin"):
        Controller(policy, DeployConfig(range_margin=-0.1))


BAD_READINGS = {
    "zero quaternion": lambda st, p: setattr(st, "quaternion", (0.0, 0.0, 0.0, 0.0)),
    "quaternion of norm 2": lambda st, p: setattr(st, "quaternion", (2.0, 0.0, 0.0, 0.0)),
    "NaN quaternion": lambda st, p: setattr(st, "quaternion", (float("nan"), 0.0, 0.0, 0.0)),
    "NaN gyro": lambda st, p: setattr(st, "gyroscope", (0.0, float("nan"), 0.0)),
    "gyro 100 rad/s": lambda st, p: setattr(st, "gyroscope", (0.0, 0.0, 100.0)),
    "Inf joint velocity": lambda st, p: setattr(st.motor_state[3], "dq", float("inf")),
    "joint velocity 1000 rad/s": lambda st, p: setattr(st.motor_state[4], "dq", 1000.0),
    "NaN joint angle": lambda st, p: setattr(st.motor_state[0], "q", float("nan")),
    "knee 1 rad past its stop": lambda st, p: setattr(st.motor_state[3], "q", 2.19 + 1.0),
}


@pytest.mark.parametrize("bad", list(BAD_READINGS))
def test_one_bad_reading_sends_damping_with_its_reason_and_never_a_nan(bad):
    """A CRC-valid LowState with an impossible reading in the policy phase: damping at once,
    the reason kept, every field of every command finite, and damping stays."""
    policy = OnnxPolicy(SHIPPED)
    ctl = Controller(policy, DeployConfig(command=(0.3, 0.0, 0.0)))
    t = _to_policy_phase(ctl, policy.default)
    ctl.cycle(_state(5, policy.default), t + DT)
    assert ctl.phase is Phase.POLICY
    st = _state(6, policy.default)
    BAD_READINGS[bad](st, policy)
    cmd = ctl.cycle(st, t + 2 * DT)
    assert ctl.phase is Phase.DAMPING and ctl.damping_reason == "bad_state"
    assert ctl.fault and "\n" not in ctl.fault
    for k in range(3):  # good readings again: still damping, still finite
        values = _motor_cmds(cmd)
        assert np.isfinite(values).all()
        assert np.all(values[:ctl.n, 3] == 0.0)  # kp 0: damping
        cmd = ctl.cycle(_state(7 + k, policy.default), t + (3 + k) * DT)
    assert ctl.phase is Phase.DAMPING


def test_a_velocity_spike_needs_two_readings_and_a_stale_one_counts_once():
    """Beyond twice the motor's velocity limit (the left ankle pitch: 9 rad/s) in one reading is
    a touchdown's spike, not a fault; in two consecutive fresh readings it is. A reading that
    did not change (the same tick) is not counted again, a normal one in between starts over,
    and beyond five times the limit one reading is enough."""
    policy = OnnxPolicy(SHIPPED)
    ankle = policy.motor_names.index("left_ankle_pitch_joint")
    ctl = Controller(policy, DeployConfig(command=(0.3, 0.0, 0.0)))
    t = _to_policy_phase(ctl, policy.default)

    def reading(tick, dq):
        st = _state(tick, policy.default)
        st.motor_state[ankle].dq = dq
        return st

    spike = reading(5, 20.0)  # 2.2 x 9 rad/s
    ctl.cycle(spike, t + DT)
    ctl.cycle(spike, t + 2 * DT)  # the same reading again (stale): not a second one
    assert ctl.phase is Phase.POLICY
    ctl.cycle(reading(6, 3.0), t + 3 * DT)  # normal: the count starts over
    ctl.cycle(reading(7, -20.0), t + 4 * DT)
    assert ctl.phase is Phase.POLICY
    ctl.cycle(reading(8, 19.0), t + 5 * DT)
    assert ctl.phase is Phase.DAMPING and ctl.damping_reason == "bad_state"
    assert "left_ankle_pitch_joint" in ctl.fault and "2 consecutive readings" in ctl.fault

    ctl = Controller(policy, DeployConfig(command=(0.3, 0.0, 0.0)))
    t = _to_policy_phase(ctl, policy.default)
    ctl.cycle(reading(5, 46.0), t + DT)  # 5.1 x 9 rad/s: no joint of this robot
    assert ctl.phase is Phase.DAMPING and "46 rad/s" in ctl.fault


def test_a_bad_reading_before_the_move_is_refused_too():
    policy = OnnxPolicy(SHIPPED)
    ctl = Controller(policy)
    ctl.cycle(_state(1, policy.default), 0.0)
    st = _state(2, policy.default, ("start",))
    st.motor_state[0].q = float("nan")  # the move would start from a NaN pose
    cmd = ctl.cycle(st, DT)
    assert ctl.phase is Phase.DAMPING and "left_hip_yaw_joint" in ctl.fault
    assert np.isfinite(_motor_cmds(cmd)).all()


def test_a_non_finite_command_is_never_sent():
    """The last guard: whatever produced it, a command with a NaN or Inf is replaced by
    damping before it leaves the controller."""
    policy = OnnxPolicy(SHIPPED)
    ctl = Controller(policy, DeployConfig(command=(0.0, 0.0, 0.0)))
    t = _to_policy_phase(ctl, policy.default)
    ctl._policy_targets = lambda s: np.full(ctl.n, np.nan)
    cmd = ctl.cycle(_state(5, policy.default), t + DT)
    assert np.isfinite(_motor_cmds(cmd)).all()
    assert ctl.phase is Phase.DAMPING and ctl.damping_reason == "bad_command"
    assert "not finite" in ctl.fault


def test_commands_are_clipped_to_the_contract_ranges_with_one_notice():
    """vx, vy to the contract's command ranges, w_z to its max yaw rate; the fixed command
    once at start (a notice), the sticks every cycle."""
    policy = OnnxPolicy(SHIPPED)
    cmds = policy.contract["commands"]
    assert cmds["vx"] == [-0.5, 1.0] and cmds["vy"] == [-0.2, 0.2]
    # the stick's yaw rate as given (heading_hold=False); with the heading rule it turns the
    # held heading instead (tests/test_deploy_sim.py)
    ctl = Controller(policy, DeployConfig(command=(3.0, -1.0, 5.0), heading_hold=False))
    assert len(ctl.notices) == 1 and "clipped" in ctl.notices[0]
    assert "[1, -0.2, 1]" in ctl.notices[0]
    t = _to_policy_phase(ctl, policy.default)
    ctl.cycle(_state(5, policy.default), t + DT)
    np.testing.assert_allclose(ctl.last_velocity_command, [1.0, -0.2, 1.0])

    ctl = Controller(policy, DeployConfig(stick_scale=(2.0, 1.0, 3.0), heading_hold=False))
    assert len(ctl.notices) == 1 and "--stick-scale" in ctl.notices[0]
    t = _to_policy_phase(ctl, policy.default)
    for k, (ly, lx, rx, want) in enumerate([(1.0, -1.0, -1.0, [1.0, 0.2, 1.0]),
                                            (-1.0, 1.0, 1.0, [-0.5, -0.2, -1.0]),
                                            (0.25, 0.0, 0.0, [0.5, 0.0, 0.0])]):
        st = _state(5 + k, policy.default)
        st.wireless_remote = make_remote(ly=ly, lx=lx, rx=rx)
        ctl.cycle(st, t + (1 + k) * DT)
        np.testing.assert_allclose(ctl.last_velocity_command, want, atol=1e-6)
    assert Controller(policy, DeployConfig(command=(0.3, 0.0, 0.0))).notices == []


def test_a_non_finite_stick_sends_damping():
    policy = OnnxPolicy(SHIPPED)
    ctl = Controller(policy)  # commands from the sticks
    t = _to_policy_phase(ctl, policy.default)
    st = _state(5, policy.default)
    st.wireless_remote = make_remote(ly=float("nan"))
    cmd = ctl.cycle(st, t + DT)
    assert ctl.phase is Phase.DAMPING and "sticks" in ctl.fault
    assert np.isfinite(_motor_cmds(cmd)).all()
