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
targets clamped to where |kp (q_target − q)| stays within the effort limit and to the joint
range widened by that same reach (effort / kp: at its stop a motor pushes at most its effort
limit into it), wrists (and joints a legs-only policy does not drive) at their default angle.

Why not the bare range: the shipped policy presses its ankles against their pitch limits
(targets past the range in ~40 % of its cycles), as training let it (the simulator limits the
force, not the target). Clipping targets at the range removes that torque, which the policy
never saw: on the simulated robot it then falls within 7 s, and stands with the widened range
(tests/test_deploy_sim.py).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from dbhl.deploy.messages import NUM_MOTORS, LowCmd, LowState, MotorCmd, parse_remote
from dbhl.errors import DbhlError
from dbhl.robot.figures import load_figures
from dbhl.runtime.policy import OnnxPolicy


class Phase(enum.Enum):
    WAIT = "wait"
    ZERO_TORQUE = "zero_torque"
    MOVE = "move"
    HOLD = "hold"
    POLICY = "policy"
    DAMPING = "damping"


@dataclass(frozen=True)
class DeployConfig:
    move_time_s: float = 2.0
    watchdog_s: float = 0.1  # no fresh LowState for this long -> damping
    damping_kd: float = 8.0
    command: tuple[float, float, float] | None = None  # fixed (vx, vy, wz); None: the sticks
    stick_scale: tuple[float, float, float] = (0.5, 0.2, 0.5)  # m/s, m/s, rad/s at full stick
    robot: str = "h1_2"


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
        self.reach = policy.effort_limit / np.maximum(policy.kp, 1e-6)  # effort-limited offset
        self.lo = np.array([figs.joint(j).range[0] for j in policy.motor_names]) - self.reach
        self.hi = np.array([figs.joint(j).range[1] for j in policy.motor_names]) + self.reach
        self.observer = policy.observer(1)
        self.phase = Phase.WAIT
        self.damping_reason: str | None = None  # "select", "watchdog" or "stop"
        self.last_state: LowState | None = None
        self.last_state_time = -np.inf
        self.phase_start = 0.0
        self.move_from = np.zeros(self.n)
        self.last_action = np.zeros((1, policy.num_actions))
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
        if stale and self.phase in (Phase.MOVE, Phase.HOLD, Phase.POLICY):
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
            self._enter(Phase.POLICY, now)
        return self._command(s, self.phase, now)

    def stop(self, now: float) -> LowCmd:
        """Ctrl-C or an error: damping, whatever the phase."""
        if self.phase is not Phase.DAMPING:
            self._enter(Phase.DAMPING, now, "stop")
        return self._command(self.last_state, Phase.DAMPING, now)

    def _enter(self, phase: Phase, now: float, reason: str | None = None) -> None:
        self.phase, self.phase_start = phase, now
        if phase is Phase.DAMPING:
            self.damping_reason = reason

    # ------------------------------------------------------------------ commands
    def _q(self, s: LowState) -> np.ndarray:
        return np.array([m.q for m in s.motor_state[:self.n]], dtype=np.float64)

    def _dq(self, s: LowState) -> np.ndarray:
        return np.array([m.dq for m in s.motor_state[:self.n]], dtype=np.float64)

    def velocity_command(self, s: LowState) -> np.ndarray:
        if self.cfg.command is not None:
            return np.array(self.cfg.command, dtype=np.float64)
        return np.array(parse_remote(s.wireless_remote).velocity_command(self.cfg.stick_scale))

    def _policy_targets(self, s: LowState) -> np.ndarray:
        q, dq = self._q(s)[None], self._dq(s)[None]
        quat = np.array(s.quaternion, dtype=np.float64)[None]
        gyro = np.array(s.gyroscope, dtype=np.float64)[None]
        self.last_velocity_command = self.velocity_command(s)
        obs = self.observer.observe(q, dq, quat, gyro, self.last_velocity_command[None],
                                    self.last_action)
        self.last_obs = obs[0]
        self.last_action = self.policy.act(obs).astype(np.float64)
        return self.policy.targets(self.last_action)[0]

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
        target = np.clip(target, self.lo, self.hi)
        if s is not None and phase in (Phase.MOVE, Phase.HOLD, Phase.POLICY):
            q = self._q(s)
            target = np.clip(target, q - self.reach, q + self.reach)  # |kp (t - q)| <= effort
        cmd = LowCmd(mode_pr=0, mode_machine=s.mode_machine if s is not None else 0)
        for i in range(self.n):
            cmd.motor_cmd[i] = MotorCmd(mode=1, q=float(target[i]), kp=float(kp[i]),
                                        kd=float(kd[i]))
        return cmd
