"""Sim-to-sim episodes: an exported policy on our H1-2 model in native MuJoCo, batched over
worlds with `mujoco.batch`, run the way a robot runs it.

Per control step: read what `rt/lowstate` carries (motor q, dq; the torso IMU's quaternion and
gyro) -> `dbhl.runtime.Observer` -> onnxruntime -> PD targets -> `substeps` physics steps. The
policy sees nothing else. The evaluator itself also reads the pelvis position (x-displacement,
falls) and, on request, the feet's contact wrenches (the ZMP distance for plots).

A world has fallen when its pelvis tilts past 1 rad, sinks 0.4 m below the walkway top under it,
a sole drops 0.25 m below the walkway (off the path) or it goes numerically unstable; from then
on its x-displacement is frozen at the value of the fall. The episode ends for all worlds at
the duration, or earlier when every world has fallen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
import torch

from dbhl.errors import DbhlError
from dbhl.robot.config import RobotModelConfig
from dbhl.runtime.frames import quat_to_matrix
from dbhl.runtime.policy import OnnxPolicy
from dbhl.scene import build_scene, home_qpos
from dbhl.sim.cpu import CpuBackend
from dbhl.task import zmp as zmp_lib
from dbhl.terrain import TerrainQueries
from dbhl.terrain.terrain import Terrain

MAX_TILT = 1.0  # rad (the task's termination)
MIN_BASE_HEIGHT = 0.4  # m above the walkway top
FOOT_DROP = 0.25  # m below the walkway top


@dataclass
class EpisodeBatch:
    """The outcome of one batch of episodes."""

    x_displacement: np.ndarray  # (N,) m, at the end or at the fall
    fell: np.ndarray  # (N,) bool
    fall_time: np.ndarray  # (N,) s (inf: never fell)
    duration_s: float
    times: np.ndarray | None = None  # (T,) s, when traces were recorded
    zmp_distance: np.ndarray | None = None  # (T, N) m, NaN where no valid ZMP
    lateral: np.ndarray | None = None  # (T, N) pelvis y (m)
    unstable: int = 0


@dataclass(frozen=True)
class Push:
    """Velocity kicks of the pelvis: at `times` (s), add `delta_v` (N, 2) world xy m/s."""

    times: np.ndarray  # (K, N) s per world, inf = none
    delta_v: np.ndarray  # (K, N, 2)


def random_pushes(num_envs: int, duration_s: float, max_velocity: float,
                  mean_interval_s: float, rng: np.random.Generator) -> Push | None:
    """The paper's push randomization: intervals ~ Exp(mean), each component ~ U(-max, max)."""
    if max_velocity <= 0:
        return None
    k = max(1, math.ceil(3 * duration_s / mean_interval_s) + 3)
    times = np.cumsum(rng.exponential(mean_interval_s, size=(k, num_envs)), axis=0)
    times[times > duration_s] = np.inf
    return Push(times, rng.uniform(-max_velocity, max_velocity, size=(k, num_envs, 2)))


def single_push(num_envs: int, at_s: float, delta_vy: float) -> Push:
    return Push(np.full((1, num_envs), at_s), np.tile([0.0, delta_vy], (1, num_envs, 1)))


class SimToSim:
    """`num_envs` copies of the robot on one terrain, driven by an ONNX policy."""

    def __init__(self, policy: OnnxPolicy, terrain: Terrain, num_envs: int, *,
                 timestep: float, substeps: int, nthread: int = 0) -> None:
        if abs(timestep * substeps - policy.control_dt) > 1e-9:
            raise DbhlError(f"timestep {timestep} x {substeps} substeps != the policy's control "
                            f"dt {policy.control_dt}")
        robot = policy.contract.get("robot", "h1_2")
        self.policy, self.terrain, self.num_envs = policy, terrain, num_envs
        self.model = build_scene(terrain, robot, RobotModelConfig(timestep=timestep))
        _check_gains(self.model, policy)
        self.substeps = substeps
        self.sim = CpuBackend(self.model, num_envs, nthread=nthread)
        self.queries = TerrainQueries(terrain)
        self.qpos0 = home_qpos(self.model, robot)
        m = self.model
        self._adr = {n: (int(m.sensor(n).adr[0]), int(m.sensor(n).dim[0])) for n in
                     ("imu_quat", "imu_gyro", "pelvis_pos", "pelvis_quat", "left_sole_pos",
                      "right_sole_pos", "left_foot_contact", "right_foot_contact")}

    def _sensor(self, name: str) -> np.ndarray:
        a, d = self._adr[name]
        return self.sim.sensordata.numpy()[:, a:a + d]

    def _feet(self, name: str) -> np.ndarray:
        """(N, 2, dim) left and right foot sensor `left_<name>`, `right_<name>`."""
        return np.stack([self._sensor(f"left_{name}"), self._sensor(f"right_{name}")], 1)

    def run(self, duration_s: float, speed: float, *, push: Push | None = None,
            record: bool = False, progress=None, on_step=None) -> EpisodeBatch:
        """Episodes of `duration_s` at the heading command `speed`. `on_step(t)` is called
        after every control step (snapshots); `progress(k)` counts control steps."""
        n, p = self.num_envs, self.policy
        qpos = np.repeat(self.qpos0[None], n, 0)
        ctrl = np.repeat(p.default[None], n, 0)
        self.sim.reset(torch.arange(n), torch.as_tensor(qpos), torch.zeros(n, self.model.nv),
                       torch.as_tensor(ctrl))
        observer = p.observer(n)
        x0 = self._sensor("pelvis_pos")[:, 0].copy()
        x_prev = x0.copy()
        last_action = np.zeros((n, p.num_actions))
        fell = np.zeros(n, dtype=bool)
        fall_time = np.full(n, np.inf)
        x_at_fall = np.zeros(n)
        steps = int(round(duration_s / p.control_dt))
        times, zmp_d, lateral = [], [], []
        pushed = np.zeros(push.times.shape, dtype=bool) if push is not None else None
        unstable_total = 0
        for k in range(steps):
            t = k * p.control_dt
            qpos_now, qvel_now = self.sim.qpos.numpy(), self.sim.qvel.numpy()
            q, dq = qpos_now[:, 7:], qvel_now[:, 6:]
            iq, ig = self._sensor("imu_quat"), self._sensor("imu_gyro")
            r_pelvis, _ = observer.pelvis_state(iq, ig, q, dq)
            command = observer.heading_command(np.full(n, speed), r_pelvis)
            obs = observer.observe(q, dq, iq, ig, command, last_action)
            last_action = p.act(obs).astype(np.float64)
            self.sim.ctrl[:] = torch.as_tensor(p.targets(last_action))
            if push is not None:
                due = (push.times <= t + 1e-9) & ~pushed
                if due.any():
                    kick = (push.delta_v * due[..., None]).sum(0)
                    self.sim.qvel[:, :2] += torch.as_tensor(kick)
                    pushed |= due
            report = self.sim.step(self.substeps)
            bad = report.unstable.numpy().astype(bool)
            if bad.any():  # counted as a fall; the world restarts so NaNs do not linger
                unstable_total += int(bad.sum())
                ids = np.flatnonzero(bad)
                self.sim.reset(torch.as_tensor(ids), torch.as_tensor(qpos[ids]),
                               torch.zeros(len(ids), self.model.nv), torch.as_tensor(ctrl[ids]))
            x_now = np.where(bad, x_prev, self._sensor("pelvis_pos")[:, 0])
            now = self._fallen() | bad
            new = now & ~fell
            x_at_fall[new] = x_now[new] - x0[new]
            x_prev = x_now
            fall_time[new] = t + p.control_dt
            fell |= now
            if record:
                times.append(t + p.control_dt)
                zmp_d.append(np.where(fell, np.nan, self._zmp_distance()))
                lateral.append(self._sensor("pelvis_pos")[:, 1].copy())
            if on_step is not None:
                on_step(t + p.control_dt)
            if progress is not None:
                progress(1)
            if fell.all():
                if progress is not None:
                    progress(steps - k - 1)
                break
        x_end = self._sensor("pelvis_pos")[:, 0] - x0
        x_disp = np.where(fell, x_at_fall, x_end)
        out = EpisodeBatch(x_disp, fell, fall_time, duration_s, unstable=unstable_total)
        if record:
            out.times, out.zmp_distance = np.array(times), np.array(zmp_d)
            out.lateral = np.array(lateral)
        return out

    def _fallen(self) -> np.ndarray:
        pos = self._sensor("pelvis_pos")
        r = quat_to_matrix(self._sensor("pelvis_quat"))
        tilt = r[:, 2, 2] < math.cos(MAX_TILT)
        low = pos[:, 2] - self.queries.centreline_top(pos[:, 0]) < MIN_BASE_HEIGHT
        soles = self._feet("sole_pos")
        tops = self.queries.centreline_top(soles[..., 0].reshape(-1)).reshape(-1, 2)
        off = (soles[..., 2] < tops - FOOT_DROP).any(1)
        finite = np.isfinite(pos).all(1)
        return tilt | low | off | ~finite

    def _zmp_distance(self) -> np.ndarray:
        """The paper's ZMP distance of every world from MuJoCo's foot contact sensors (the
        task's own computation, dbhl.task.zmp), NaN where no foot touches."""
        res = self.zmp()
        d = res.distance.numpy().astype(np.float64)
        return np.where(res.valid.numpy(), d, np.nan)

    def zmp(self):
        """dbhl.task.zmp's ZmpResult of every world (p_csp, ZMP point, distance, valid)."""
        contacts = torch.as_tensor(self._feet("foot_contact"))
        soles = torch.as_tensor(self._feet("sole_pos"))
        contact = zmp_lib.foot_contact(contacts)
        force, torque = zmp_lib.ground_wrench(contacts)
        tops = self.queries.centreline_top(soles[..., 0].reshape(-1).numpy()).reshape(-1, 2)
        ground = torch.as_tensor(tops).min(1).values
        return zmp_lib.zmp_distance(force, torque, soles, contact, ground_z=ground)

    def ground_wrench(self, world: int) -> tuple[torch.Tensor, torch.Tensor]:
        return zmp_lib.ground_wrench(torch.as_tensor(self._feet("foot_contact")[world:world + 1]))


def _check_gains(model: mujoco.MjModel, policy: OnnxPolicy) -> None:
    """The model's position actuators must carry the contract's PD gains (kp, kd)."""
    kp = model.actuator_gainprm[:, 0]
    kd = -model.actuator_biasprm[:, 2]
    if len(kp) != len(policy.kp):
        raise DbhlError(f"the robot model has {len(kp)} actuators; the policy contract has "
                        f"{len(policy.kp)} joints")
    if not (np.allclose(kp, policy.kp) and np.allclose(kd, policy.kd)):
        model.actuator_gainprm[:, 0] = policy.kp
        model.actuator_biasprm[:, 1] = -policy.kp
        model.actuator_biasprm[:, 2] = -policy.kd
