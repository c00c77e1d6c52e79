"""A simulated H1-2 that speaks the robot's messages: MuJoCo on our model, the motors' PD law from
each LowCmd, LowState out. Transport-free here; `dbhl.deploy.serve_robot` runs it in real time
over DDS.

The motor law is the robot's, tau = tau_ff + kp (q_cmd - q) + kd (dq_cmd - dq), limited to the
motor's effort: each accepted LowCmd sets the position actuators' gains (gain kp, bias
[tau_ff + kd dq_cmd, -kp, -kd]), so MuJoCo integrates the damping implicitly as in training.
A motor whose mode is 0 gives no torque. Commands with a bad CRC are dropped and counted, as the
robot drops them; so are commands whose mode_machine differs from the robot's.

The gantry: until the script's `release` (never with `hoisted`), the pelvis is held at its
standing pose above the track's start, so the zero-torque and move phases of the safety sequence
happen in the air, as on a real robot hanging from its hoist.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import mujoco
import numpy as np

from dbhl.deploy.messages import NUM_MOTORS, LowCmd, LowState, MotorState
from dbhl.deploy.remote_script import DEFAULT_SCRIPT, RemoteScript, parse_script
from dbhl.errors import DbhlError
from dbhl.robot.config import RobotModelConfig
from dbhl.runtime.frames import quat_to_matrix
from dbhl.scene import build_scene

PLANAR = "planar"
MAX_TILT = 1.0  # rad: fallen (the task's termination)
MIN_BASE_HEIGHT = 0.4  # m of pelvis above the walkway's top: fallen


@dataclass(frozen=True)
class SimRobotConfig:
    track: str = PLANAR  # "planar" or a named track (dbhl terrain --list)
    robot: str = "h1_2"
    timestep: float = 0.002  # the evaluator's physics step
    steps_per_state: int = 2  # a LowState every 2 steps: 250 Hz
    mode_machine: int = 6  # what an H1-2 reported (deploy.md)
    hoisted: bool = False  # never released from the gantry
    script: str = DEFAULT_SCRIPT
    leg_collision: bool = False  # the legs collide with each other (RobotModelConfig)


@dataclass
class SimRobotStats:
    sim_time_s: float = 0.0
    states_published: int = 0
    commands_received: int = 0
    commands_applied: int = 0
    crc_failures: int = 0
    mode_machine_mismatches: int = 0
    first_command_sim_s: float | None = None
    released_sim_s: float | None = None
    x_at_release: float | None = None
    x: float = 0.0
    pelvis_height: float = 0.0
    min_pelvis_height_after_release: float | None = None
    fell: bool = False
    fall_sim_s: float | None = None

    @property
    def walk_time_s(self) -> float:
        if self.released_sim_s is None:
            return 0.0
        end = self.fall_sim_s if self.fell else self.sim_time_s
        return end - self.released_sim_s

    @property
    def x_displacement(self) -> float:
        return 0.0 if self.x_at_release is None else self.x - self.x_at_release

    def as_dict(self) -> dict:
        return {**asdict(self), "walk_time_s": self.walk_time_s,
                "x_displacement": self.x_displacement}


class SimRobot:
    def __init__(self, cfg: SimRobotConfig | None = None) -> None:
        self.cfg = cfg = cfg or SimRobotConfig()
        if cfg.timestep <= 0 or cfg.steps_per_state < 1:
            raise DbhlError(f"timestep {cfg.timestep} / steps_per_state {cfg.steps_per_state} "
                            f"out of range; allowed: > 0 / >= 1")
        self.script = RemoteScript(parse_script(cfg.script))
        self.terrain = None
        if cfg.track != PLANAR:
            from dbhl.terrain.tracks import make_track, track_names

            if cfg.track not in track_names():
                raise DbhlError(f"unknown track {cfg.track!r}; allowed: {PLANAR}, "
                                f"{', '.join(track_names())}")
            self.terrain = make_track(cfg.track)
        self.model = build_scene(self.terrain, cfg.robot, RobotModelConfig(
            timestep=cfg.timestep, leg_collision=cfg.leg_collision))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.nmotor = m.nu
        if m.nu > NUM_MOTORS:
            raise DbhlError(f"{cfg.robot} has {m.nu} motors; LowState carries {NUM_MOTORS}")
        key = m.key("home").id
        mujoco.mj_resetDataKeyframe(m, self.data, key)
        self.pin = self.data.qpos[:7].copy()  # the gantry's hold: standing pose at the start
        self._limp()
        mujoco.mj_forward(m, self.data)
        self._sensor = {n: (int(m.sensor(n).adr[0]), int(m.sensor(n).dim[0]))
                        for n in ("imu_quat", "imu_gyro", "imu_acc", "pelvis_pos", "pelvis_quat")}
        self.stats = SimRobotStats()
        self._walkway_top = self._walkway_top_fn()
        self._steps = 0

    @property
    def period(self) -> float:
        """Seconds of simulated time between LowStates."""
        return self.cfg.timestep * self.cfg.steps_per_state

    # ------------------------------------------------------------------ motors
    def _limp(self) -> None:
        m = self.model
        m.actuator_gainprm[:, 0] = 0.0
        m.actuator_biasprm[:, :3] = 0.0

    def apply(self, cmd: LowCmd) -> bool:
        """Take one received LowCmd; False (and counted) when the robot would drop it."""
        s = self.stats
        s.commands_received += 1
        if not cmd.crc_ok():
            s.crc_failures += 1
            return False
        if cmd.mode_machine != self.cfg.mode_machine:
            s.mode_machine_mismatches += 1
            return False
        m, n = self.model, self.nmotor
        mc = cmd.motor_cmd[:n]
        on = np.array([c.mode == 1 for c in mc], dtype=np.float64)
        q, dq, tau, kp, kd = (np.array([getattr(c, f) for c in mc], dtype=np.float64) * on
                              for f in ("q", "dq", "tau", "kp", "kd"))
        m.actuator_gainprm[:n, 0] = kp
        m.actuator_biasprm[:n, 0] = tau + kd * dq
        m.actuator_biasprm[:n, 1] = -kp
        m.actuator_biasprm[:n, 2] = -kd
        self.data.ctrl[:n] = q
        s.commands_applied += 1
        if s.first_command_sim_s is None:
            s.first_command_sim_s = self.data.time
        return True

    # ------------------------------------------------------------------ time
    def script_time(self) -> float:
        """Seconds since the first accepted LowCmd (the script's clock); -1 before it."""
        first = self.stats.first_command_sim_s
        return -1.0 if first is None else self.data.time - first

    def advance(self) -> None:
        """One LowState period of physics (gantry hold included)."""
        m, d = self.model, self.data
        held = self.cfg.hoisted or not self.script.released(self.script_time())
        for _ in range(self.cfg.steps_per_state):
            if held:
                d.qpos[:7], d.qvel[:6] = self.pin, 0.0
            mujoco.mj_step(m, d)
        if held:
            d.qpos[:7], d.qvel[:6] = self.pin, 0.0
            mujoco.mj_forward(m, d)
        self._steps += 1
        self._track(held)

    def _track(self, held: bool) -> None:
        s, d = self.stats, self.data
        s.sim_time_s = d.time
        pos = self._read("pelvis_pos")
        s.x = float(pos[0])
        s.pelvis_height = float(pos[2] - self._walkway_top(pos[0]))
        if held or s.fell:
            return
        if s.released_sim_s is None:
            s.released_sim_s, s.x_at_release = d.time, s.x
        s.min_pelvis_height_after_release = min(s.pelvis_height,
                                                s.min_pelvis_height_after_release or math.inf)
        tilt = quat_to_matrix(self._read("pelvis_quat"))[2, 2] < math.cos(MAX_TILT)
        if tilt or s.pelvis_height < MIN_BASE_HEIGHT or not np.isfinite(pos).all():
            s.fell, s.fall_sim_s = True, d.time

    def _walkway_top_fn(self):
        """The walkway's top at x along its centreline (as the evaluator measures falls)."""
        if self.terrain is None:
            return lambda x: 0.0
        from dbhl.terrain import TerrainQueries

        queries = TerrainQueries(self.terrain)
        return lambda x: float(queries.centreline_top(x))

    # ------------------------------------------------------------------ LowState
    def _read(self, name: str) -> np.ndarray:
        a, n = self._sensor[name]
        return self.data.sensordata[a:a + n]

    def state(self) -> LowState:
        """The LowState of now: tick (ms since start, never 0), IMU, motors, remote, CRC."""
        d, n = self.data, self.nmotor
        quat = self._read("imu_quat")
        q, dq, ddq = d.qpos[7:7 + n], d.qvel[6:6 + n], d.qacc[6:6 + n]
        tau = d.actuator_force[:n]
        motors = [MotorState(mode=1, q=float(q[i]), dq=float(dq[i]), ddq=float(ddq[i]),
                             tau_est=float(tau[i])) for i in range(n)]
        motors += [MotorState() for _ in range(NUM_MOTORS - n)]
        remote = self.script.remote(self.script_time()) if self.script_time() >= 0 else bytes(40)
        st = LowState(mode_pr=0, mode_machine=self.cfg.mode_machine,
                      tick=int(round(d.time * 1000)) + 1, quaternion=tuple(map(float, quat)),
                      gyroscope=tuple(map(float, self._read("imu_gyro"))),
                      accelerometer=tuple(map(float, self._read("imu_acc"))),
                      rpy=rpy_of_quat(quat), motor_state=motors, wireless_remote=remote)
        st.pack()  # seals st.crc
        self.stats.states_published += 1
        return st


def rpy_of_quat(q: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch, yaw (ZYX Euler angles, rad) of a (w, x, y, z) quaternion."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw
