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
    far[3] = ctl.lo[3]  # the knee at its lower limit: the default pose is far away
    ctl.cycle(_state(1, far), 0.0)
    ctl.cycle(_state(2, far, ("start",)), DT)
    cmd = ctl.cycle(_state(3, far), DT + 1.9)
    pull = abs(policy.kp[3] * (cmd.motor_cmd[3].q - far[3]))
    assert pull <= policy.effort_limit[3] + 1e-3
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


def test_policy_targets_stay_within_the_range_widened_by_the_effort_reach():
    """A target past a joint's stop is clipped to range + effort/kp: at the stop the motor pushes
    with at most its effort limit, never more."""
    policy = OnnxPolicy(SHIPPED)
    ctl = Controller(policy, DeployConfig(command=(0.0, 0.0, 0.0)))
    t = _to_policy_phase(ctl, policy.default)
    ctl._policy_targets = lambda s: policy.default + 10.0  # a policy gone wild
    cmd = ctl.cycle(_state(5, policy.default), t + DT)
    targets = np.array([m.q for m in cmd.motor_cmd[:ctl.n]])
    np.testing.assert_allclose(targets, np.minimum(ctl.hi, policy.default + ctl.reach))
    hi_range = ctl.hi - ctl.reach
    at_stop = policy.kp * (targets - np.maximum(hi_range, policy.default))
    assert np.all(at_stop <= policy.effort_limit + 1e-6)
