"""The deployment controller's logic, one call per control cycle, independent of the transport:
LowState (or None when nothing fresh arrived) in, LowCmd out.

Phases (Unitree's deploy_real sequence, plus a watchdog and limit clamps):

    WAIT         no LowState yet (tick 0)                       -> damping command
    ZERO_TORQUE  kp = kd = 0 until the remote's start
    MOVE         linear interpolation to the default pose over move_time_s, contract gains
    HOLD         the default pose until A
    POLICY       the exported policy at the control rate (observation from LowState through the
                 evaluator's Observer, torso IMU through the waist joint)
    DAMPING      kp = 0, kd = damping_kd: after select, a stale LowState (watchdog), a stop

Every command: mode_machine copied from the last LowState, motor mode 1 on the robot's motors,
targets clamped to where |kp (q_target - q)| stays within the effort limit and to the joint
range widened by `range_margin` (RANGE_MARGIN = 0.03 rad by default: at its stop a motor pushes
at most kp * margin into it), wrists (and joints a legs-only policy does not drive) at their
default angle, velocity commands clipped to the contract's ranges.

Readings are checked every cycle in move, hold and policy (and when start begins the move):
a non-finite value, an IMU quaternion whose norm is off 1 by more than QUAT_NORM_TOL, a
gyroscope rate beyond MAX_GYRO, a joint velocity beyond DQ_LIMIT_FACTOR times the motor's
velocity limit in DQ_FAULT_READINGS consecutive fresh readings (or beyond DQ_IMPOSSIBLE_FACTOR
times it in one) or an angle more than Q_RANGE_TOL outside the joint's range -> damping, reason
"bad_state" and the reading in `fault`. The velocity needs two readings because a touchdown
spikes the ankles for a few milliseconds: in its first steps from standing at 0.5 m/s the
shipped policy's left ankle pitch passes twice its 9 rad/s for up to 8 ms (4 physics steps)
right after the foot lands, in 6 of 8 simulated walks (docs/deploy.md), which one 50 Hz reading
catches now and then; a joint that runs away stays fast for longer.
A command with a non-finite field is never returned: damping instead, reason "bad_command".

The former shipped policy (`dbhl-cpu`) presses its ankles toward their pitch limits (targets
past the range in ~40 % of its cycles; the joint itself stays ~0.45 rad inside), as training
let it (the simulator limits the force, not the target). With the default margin that torque
is taken away and the simulated robot falls after ~7 s; it stands with `range_margin` 0.3
(tests/test_deploy_sim.py), an explicit setting (`dbhl deploy --range-margin 0.3`). The shipped
`dbhl` walks with the default.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from dbhl.deploy.messages import NUM_MOTORS, LowCmd, LowState, MotorCmd, parse_remote
from dbhl.errors import DbhlError
from dbhl.robot.figures import load_figures
from dbhl.runtime.frames import yaw_of_matrix
from dbhl.runtime.policy import OnnxPolicy


class Phase(enum.Enum):
    WAIT = "wait"
    ZERO_TORQUE = "zero_torque"
    MOVE = "move"
    HOLD = "hold"
    POLICY = "policy"
    DAMPING = "damping"


RANGE_MARGIN = 0.03  # rad: how far past a joint's stop a target may lie (kp * 0.03 into it)
MAX_RANGE_MARGIN = 0.5  # rad: the widest margin allowed
# Readings beyond these are no robot's: the controller goes to damping (docs/deploy.md)
QUAT_NORM_TOL = 0.05  # | |quaternion| - 1 |
MAX_GYRO = 30.0  # rad/s per axis (~1700 deg/s; IMUs saturate at 2000 deg/s = 34.9 rad/s)
DQ_LIMIT_FACTOR = 2.0  # |dq| beyond twice the motor's velocity limit ...
DQ_FAULT_READINGS = 2  # ... in this many consecutive fresh readings
DQ_IMPOSSIBLE_FACTOR = 5.0  # or beyond five times it in a single one
Q_RANGE_TOL = 0.25  # rad: an angle this far outside the joint's range


@dataclass(frozen=True)
class DeployConfig:
    move_time_s: float = 2.0
    watchdog_s: float = 0.1  # no fresh LowState for this long -> damping
    damping_kd: float = 8.0
    command: tuple[float, float, float] | None = None  # fixed (vx, vy, wz); None: the sticks
    stick_scale: tuple[float, float, float] = (0.5, 0.2, 0.5)  # m/s, m/s, rad/s at full stick
    robot: str = "h1_2"
    range_margin: float = RANGE_MARGIN  # rad past each joint's range a target may lie
    # the yaw-rate command from the contract's heading rule, as in training and `dbhl eval`:
    # the yaw at release is the heading to hold, the right stick (or a fixed wz) turns it, and
    # wz = clip(heading_gain * wrap(heading - yaw), +-max_yaw_rate). Off: wz straight from the
    # stick, which a policy trained on the rule does not hold (it drifts in yaw)
    heading_hold: bool = True


def command_limits(contract: dict) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of [vx, vy, wz]: the contract's command ranges and max yaw rate."""
    c = contract.get("commands")
    if not isinstance(c, dict) or not all(k in c for k in ("vx", "vy", "max_yaw_rate")):
        raise DbhlError("the policy contract has no command ranges ('commands': vx, vy, "
                        "max_yaw_rate); allowed: a contract from `dbhl export`")
    w = float(c["max_yaw_rate"])
    return (np.array([c["vx"][0], c["vy"][0], -w], dtype=np.float64),
            np.array([c["vx"][1], c["vy"][1], w], dtype=np.float64))


def _vec(x) -> str:
    return "[" + ", ".join(f"{float(v):g}" for v in x) + "]"


def check_contract(policy: OnnxPolicy, robot: str = "h1_2") -> None:
    """The contract's joints must be the robot's motors, in its motor order."""
    figs = load_figures(robot)
    motors = list(figs.motor_order)
    if policy.motor_names != motors:
        raise DbhlError(f"the policy contract's joints {policy.motor_names[:3]}... do not match "
                        f"the {robot}'s motor order ({len(motors)} motors)")
    if len(motors) > NUM_MOTORS:
        raise DbhlError(f"{robot} has {len(motors)} motors; LowCmd carries {NUM_MOTORS}")


class Controller:
    """Call `cycle(state, now)` once per control period; it returns the LowCmd to send."""

    def __init__(self, policy: OnnxPolicy, cfg: DeployConfig | None = None) -> None:
        self.cfg = cfg = cfg or DeployConfig()
        check_contract(policy, cfg.robot)
        self.policy = policy
        figs = load_figures(cfg.robot)
        self.n = len(policy.motor_names)
        if not 0.0 <= cfg.range_margin <= MAX_RANGE_MARGIN:
            raise DbhlError(f"range_margin {cfg.range_margin} is out of range; allowed: "
                            f"[0, {MAX_RANGE_MARGIN}] rad")
        self.reach = policy.effort_limit / np.maximum(policy.kp, 1e-6)  # effort-limited offset
        self.range_lo = np.array([figs.joint(j).range[0] for j in policy.motor_names])
        self.range_hi = np.array([figs.joint(j).range[1] for j in policy.motor_names])
        self.lo = self.range_lo - cfg.range_margin
        self.hi = self.range_hi + cfg.range_margin
        velocity_limit = np.array([figs.joint(j).velocity_limit for j in policy.motor_names])
        self.dq_max = DQ_LIMIT_FACTOR * velocity_limit
        self.dq_impossible = DQ_IMPOSSIBLE_FACTOR * velocity_limit
        self.dq_over = np.zeros(self.n, dtype=int)  # consecutive fresh readings beyond dq_max
        self.cmd_lo, self.cmd_hi = command_limits(policy.contract)
        self.notices: list[str] = self._command_notices()  # said once, at start
        self.fixed_command = None if cfg.command is None else np.clip(
            np.array(cfg.command, dtype=np.float64), self.cmd_lo, self.cmd_hi)
        self.observer = policy.observer(1)
        self.phase = Phase.WAIT
        # "select", "watchdog", "stop", "bad_state" or "bad_command" (then `fault` says what)
        self.damping_reason: str | None = None
        self.fault: str | None = None
        self.last_state: LowState | None = None
        self.last_state_time = -np.inf
        self.phase_start = 0.0
        self.move_from = np.zeros(self.n)
        self.last_action = np.zeros((1, policy.num_actions))
        self.heading: float | None = None  # rad, the yaw the heading rule holds
        # what the last cycle computed, for the cycle log (obs/action only in the policy phase)
        self.last_obs: np.ndarray | None = None
        self.last_velocity_command: np.ndarray | None = None

    # ------------------------------------------------------------------ one cycle
    def cycle(self, state: LowState | None, now: float) -> LowCmd:
        fresh = state is not None and state.tick != 0 and (
            self.last_state is None or state.tick != self.last_state.tick)  # a stuck tick is stale
        if fresh:
            self.last_state, self.last_state_time = state, now
        stale = now - self.last_state_time > self.cfg.watchdog_s
        s = self.last_state
        if s is None:
            return self._command(None, Phase.WAIT, now)
        buttons = parse_remote(s.wireless_remote).buttons
        if self.phase is Phase.WAIT:
            self._enter(Phase.ZERO_TORQUE, now)
        active = self.phase in (Phase.MOVE, Phase.HOLD, Phase.POLICY) or (
            self.phase is Phase.ZERO_TORQUE and "start" in buttons)
        fault = self.reading_fault(s, fresh) if active else None
        if fault is not None:
            self._enter(Phase.DAMPING, now, "bad_state", fault)
        elif stale and self.phase in (Phase.MOVE, Phase.HOLD, Phase.POLICY):
            self._enter(Phase.DAMPING, now, "watchdog")
        elif "select" in buttons and self.phase is not Phase.DAMPING:
            self._enter(Phase.DAMPING, now, "select")
        elif self.phase is Phase.ZERO_TORQUE and "start" in buttons:
            self.move_from = self._q(s)
            self._enter(Phase.MOVE, now)
        elif self.phase is Phase.MOVE and now - self.phase_start >= self.cfg.move_time_s:
            self._enter(Phase.HOLD, now)
        elif self.phase is Phase.HOLD and "A" in buttons:
            self.observer.reset()
            self.last_action[:] = 0.0
            self.heading = None  # taken from the first policy cycle's yaw
            self._enter(Phase.POLICY, now)
        return self._guarded(s, now)

    def stop(self, now: float) -> LowCmd:
        """Ctrl-C or an error: damping, whatever the phase."""
        if self.phase is not Phase.DAMPING:
            self._enter(Phase.DAMPING, now, "stop")
        return self._guarded(self.last_state, now)

    def _enter(self, phase: Phase, now: float, reason: str | None = None,
               fault: str | None = None) -> None:
        self.phase, self.phase_start = phase, now
        if phase is Phase.DAMPING:
            self.damping_reason, self.fault = reason, fault

    # ------------------------------------------------------------------ checks
    def reading_fault(self, s: LowState, fresh: bool) -> str | None:
        """What is impossible in this LowState (one line), or None when it is plausible.
        `fresh`: a new reading, which counts toward the velocity's consecutive readings (a
        stale one is checked again but not counted twice); the count is the controller's
        state, so every call with fresh=True is one reading more."""
        quat, gyro = tuple(s.quaternion), tuple(s.gyroscope)  # plain floats: cheaper here
        if not all(math.isfinite(v) for v in quat):
            return f"IMU quaternion {_vec(quat)} is not finite"
        norm = math.sqrt(sum(v * v for v in quat))
        if abs(norm - 1.0) > QUAT_NORM_TOL:
            return (f"IMU quaternion {_vec(quat)} has norm {norm:.3g}; allowed: 1 +- "
                    f"{QUAT_NORM_TOL:g}")
        if not all(math.isfinite(v) and abs(v) <= MAX_GYRO for v in gyro):
            return f"IMU gyroscope {_vec(gyro)} rad/s; allowed: finite, |w| <= {MAX_GYRO:g}"
        names = self.policy.motor_names
        q, dq = np.array([(m.q, m.dq) for m in s.motor_state[:self.n]], dtype=np.float64).T
        with np.errstate(invalid="ignore"):
            bad_q = ~((q >= self.range_lo - Q_RANGE_TOL) & (q <= self.range_hi + Q_RANGE_TOL))
            over = np.abs(dq) > self.dq_max
            impossible = ~(np.abs(dq) <= self.dq_impossible)  # NaN compares False: bad
        if fresh:
            self.dq_over = np.where(over, self.dq_over + 1, 0)
        bad_dq = impossible | (self.dq_over >= DQ_FAULT_READINGS)
        if bad_q.any():
            i = int(np.flatnonzero(bad_q)[0])
            return (f"{names[i]} angle {q[i]:.4g} rad; allowed: its range "
                    f"[{self.range_lo[i]:g}, {self.range_hi[i]:g}] +- {Q_RANGE_TOL:g}")
        if bad_dq.any():
            i = int(np.flatnonzero(bad_dq)[0])
            if impossible[i]:
                return (f"{names[i]} velocity {dq[i]:.4g} rad/s; allowed: |dq| <= "
                        f"{self.dq_impossible[i]:g}")
            return (f"{names[i]} velocity {dq[i]:.4g} rad/s, beyond {self.dq_max[i]:g} in "
                    f"{int(self.dq_over[i])} consecutive readings; allowed: fewer than "
                    f"{DQ_FAULT_READINGS}")
        if self.fixed_command is None:
            sticks = parse_remote(s.wireless_remote)
            values = (sticks.lx, sticks.ly, sticks.rx)
            if not all(math.isfinite(v) for v in values):
                return f"remote sticks [lx, ly, rx] {_vec(values)} are not finite"
        return None

    def _command_notices(self) -> list[str]:
        """One line per velocity command setting the contract's ranges clip."""
        lo, hi, out = self.cmd_lo, self.cmd_hi, []
        ranges = (f"vx [{lo[0]:g}, {hi[0]:g}], vy [{lo[1]:g}, {hi[1]:g}], |wz| <= {hi[2]:g}")
        if self.cfg.command is not None:
            cmd = np.array(self.cfg.command, dtype=np.float64)
            if not np.isfinite(cmd).all():
                raise DbhlError(f"--command {_vec(cmd)} is not finite")
            clipped = np.clip(cmd, lo, hi)
            if not np.array_equal(clipped, cmd):
                out.append(f"--command {_vec(cmd)} is outside the policy's command ranges "
                           f"({ranges}): clipped to {_vec(clipped)}")
            return out
        scale = np.array(self.cfg.stick_scale, dtype=np.float64)
        if not np.isfinite(scale).all():
            raise DbhlError(f"--stick-scale {_vec(scale)} is not finite")
        full = np.abs(scale)  # the command at full stick is +-scale
        if np.any(full > np.minimum(-lo, hi)):
            out.append(f"--stick-scale {_vec(scale)} reaches past the policy's command ranges "
                       f"({ranges}): stick commands are clipped to them")
        return out

    def _guarded(self, s: LowState | None, now: float) -> LowCmd:
        """The phase's command; one with a non-finite field becomes damping (never sent)."""
        cmd = self._command(s, self.phase, now)
        if _finite(cmd):
            return cmd
        bad = [self.policy.motor_names[i] for i in range(self.n)
               if not _finite_motor(cmd.motor_cmd[i])]
        self._enter(Phase.DAMPING, now, "bad_command",
                    f"the {self.phase.value} command for {', '.join(bad[:3])}"
                    f"{'...' if len(bad) > 3 else ''} is not finite")
        return self._command(s, Phase.DAMPING, now)

    # ------------------------------------------------------------------ commands
    def _q(self, s: LowState) -> np.ndarray:
        return np.array([m.q for m in s.motor_state[:self.n]], dtype=np.float64)

    def _dq(self, s: LowState) -> np.ndarray:
        return np.array([m.dq for m in s.motor_state[:self.n]], dtype=np.float64)

    def velocity_command(self, s: LowState) -> np.ndarray:
        """[vx, vy, wz]: the fixed command or the sticks', within the contract's ranges."""
        if self.fixed_command is not None:
            return self.fixed_command.copy()
        raw = parse_remote(s.wireless_remote).velocity_command(self.cfg.stick_scale)
        return np.clip(np.array(raw, dtype=np.float64), self.cmd_lo, self.cmd_hi)

    def _policy_targets(self, s: LowState) -> np.ndarray:
        q, dq = self._q(s)[None], self._dq(s)[None]
        quat = np.array(s.quaternion, dtype=np.float64)[None]
        gyro = np.array(s.gyroscope, dtype=np.float64)[None]
        self.last_velocity_command = self.velocity_command(s)
        if self.cfg.heading_hold:
            self.last_velocity_command = self._heading_hold(quat, gyro, q, dq,
                                                            self.last_velocity_command)
        obs = self.observer.observe(q, dq, quat, gyro, self.last_velocity_command[None],
                                    self.last_action)
        self.last_obs = obs[0]
        self.last_action = self.policy.act(obs).astype(np.float64)
        return self.policy.targets(self.last_action)[0]

    def _heading_hold(self, quat: np.ndarray, gyro: np.ndarray, q: np.ndarray,
                      dq: np.ndarray, command: np.ndarray) -> np.ndarray:
        """The task's heading rule (the observer's, as `dbhl eval` applies it) about the held
        heading, which turns at the command's wz (the stick's)."""
        r_pelvis, _ = self.observer.pelvis_state(quat, gyro, q, dq)
        if self.heading is None:
            self.heading = float(yaw_of_matrix(r_pelvis)[0])
        self.heading += float(command[2]) * self.policy.control_dt
        return self.observer.heading_command(command[0], r_pelvis, lateral=command[1:2],
                                             heading=self.heading)[0]

    def _command(self, s: LowState | None, phase: Phase, now: float) -> LowCmd:
        p = self.policy
        self.last_obs = self.last_velocity_command = None
        kp, kd = p.kp.copy(), p.kd.copy()
        target = p.default.copy()
        if phase in (Phase.WAIT, Phase.DAMPING):
            kp[:], kd[:] = 0.0, self.cfg.damping_kd
        elif phase is Phase.ZERO_TORQUE:
            kp[:], kd[:] = 0.0, 0.0
        elif phase is Phase.MOVE:
            a = min(1.0, (now - self.phase_start) / self.cfg.move_time_s)
            target = (1 - a) * self.move_from + a * p.default
        elif phase is Phase.POLICY and s is not None:
            target = self._policy_targets(s)
        target = np.clip(target, self.lo, self.hi)  # the range +- range_margin
        if s is not None and phase in (Phase.MOVE, Phase.HOLD, Phase.POLICY):
            q = self._q(s)
            target = np.clip(target, q - self.reach, q + self.reach)  # |kp (t - q)| <= effort
        cmd = LowCmd(mode_pr=0, mode_machine=s.mode_machine if s is not None else 0)
        for i in range(self.n):
            cmd.motor_cmd[i] = MotorCmd(mode=1, q=float(target[i]), kp=float(kp[i]),
                                        kd=float(kd[i]))
        return cmd


def _finite_motor(m: MotorCmd) -> bool:
    return all(math.isfinite(v) for v in (m.q, m.dq, m.tau, m.kp, m.kd))


def _finite(cmd: LowCmd) -> bool:
    """Every motor field of the command is a finite number."""
    return bool(np.isfinite([v for m in cmd.motor_cmd
                             for v in (m.q, m.dq, m.tau, m.kp, m.kd)]).all())
