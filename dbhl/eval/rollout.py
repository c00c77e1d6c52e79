"""Sim-to-sim episodes: an exported policy on our H1-2 model in native MuJoCo, batched over
worlds with `mujoco.batch`, run the way a robot runs it.

Per control step: read what `rt/lowstate` carries (motor q, dq; the torso IMU's quaternion and
gyro) -> `dbhl.runtime.Observer` -> onnxruntime -> PD targets -> `substeps` physics steps. The
policy sees nothing else. The evaluator itself also reads the pelvis position (x-displacement,
falls) and, on request, the feet's contact wrenches (the ZMP distance for plots).

Robot conditions: `latency_ms` delays every PD target by that many ms of physics steps (the
target computed from the observation at t is applied from t + latency; until then the previous
one is held, the default pose before the first); `start_noise` R adds U(-R, R) rad to every
joint angle at spawn (within its range), the pelvis lowered or raised so that the lowest point
of the feet's collision boxes is where it is in the default pose (on the walkway).

A world has fallen when its pelvis tilts past 1 rad, comes within 0.4 m of the walkway top,
a sole drops 0.25 m below the walkway (off the path) or it goes numerically unstable; its
x-displacement is its rear sole's x at its last control step before that (dbhl.eval.metrics)
minus the start. The episode ends for all worlds at the duration, or earlier when every world
has fallen.

With `leg_gap`, MuJoCo's distance sensors between every left-leg and right-leg collision shape
(RobotModelConfig.leg_gap_sensors) are read after every control step while the world is upright:
the least of them is the legs' gap, negative where the shapes overlap (legs that pass through
each other, or a contact's soft penetration when the legs collide).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
import torch

from dbhl.errors import DbhlError, check_range
from dbhl.eval.metrics import RearFootDisplacement
from dbhl.eval.settings import MAX_START_NOISE, latency_steps
from dbhl.robot.build import FEET, LEG_GAP_PREFIX
from dbhl.robot.config import RobotModelConfig
from dbhl.runtime.frames import quat_to_matrix, yaw_of_matrix
from dbhl.runtime.gains import check_gains
from dbhl.runtime.policy import OnnxPolicy
from dbhl.scene import build_scene, home_qpos
from dbhl.sim.cpu import CpuBackend
from dbhl.task import zmp as zmp_lib
from dbhl.task.math import to_yaw_frame
from dbhl.terrain import TerrainQueries
from dbhl.terrain.terrain import Terrain

MAX_TILT = 1.0  # rad (the task's termination)
MIN_BASE_HEIGHT = 0.4  # m above the walkway top
FOOT_DROP = 0.25  # m below the walkway top
# what ended an episode, as EpisodeBatch.fall_causes' columns: the pelvis tilted, the pelvis
# dropped, a foot went over the edge, the physics went unstable
FALL_CAUSES = ("tilt", "low", "foot_off", "unstable")


@dataclass(frozen=True)
class Push:
    """Velocity kicks of the pelvis: at `times` (s), add `delta_v` (world xy, m/s)."""

    times: np.ndarray  # (K, N) s per world, inf = none
    delta_v: np.ndarray  # (K, N, 2)
    # (K, N) m, as applied only (EpisodeBatch.pushes): the pelvis's y off the track's centreline
    # when each kick landed, NaN where none did
    offset: np.ndarray | None = None


@dataclass
class LegGap:
    """The two legs' gap over the control steps each world was upright (before its fall)."""

    least: np.ndarray  # (N,) m, the least gap (negative: the deepest overlap)
    overlap_steps: np.ndarray  # (N,) control steps with the legs' shapes overlapping
    upright_steps: np.ndarray  # (N,) control steps counted

    @classmethod
    def empty(cls, n: int) -> LegGap:
        return cls(np.full(n, np.inf), np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64))

    def update(self, gap: np.ndarray, upright: np.ndarray) -> None:
        self.least = np.where(upright, np.minimum(self.least, gap), self.least)
        self.overlap_steps += upright & (gap < 0)
        self.upright_steps += upright


@dataclass
class EpisodeBatch:
    """The outcome of one batch of episodes."""

    x_displacement: np.ndarray  # (N,) m, the rear foot's, before the fall (dbhl.eval.metrics)
    fell: np.ndarray  # (N,) bool
    fall_time: np.ndarray  # (N,) s (inf: never fell)
    duration_s: float
    x_at_fall: np.ndarray | None = None  # (N,) m, pelvis x - start when the fall was detected
    spawn_qpos: np.ndarray | None = None  # (N, nq) the state each episode started in
    times: np.ndarray | None = None  # (T,) s, when traces were recorded
    zmp_distance: np.ndarray | None = None  # (T, N) m, NaN where no valid ZMP
    lateral: np.ndarray | None = None  # (T, N) pelvis y (m)
    stance: np.ndarray | None = None  # (T, N) left minus right sole y, pelvis heading frame (m)
    forward: np.ndarray | None = None  # (T + 1, N) pelvis x (m), row 0 the start
    rear_x: np.ndarray | None = None  # (T + 1, N) the smaller of the two soles' x (m)
    tilt: np.ndarray | None = None  # (T + 1, N) pelvis tilt from the vertical (rad)
    height: np.ndarray | None = None  # (T + 1, N) pelvis height above the walkway top (m)
    fallen: np.ndarray | None = None  # (T + 1, N) bool, fallen by that step
    unstable: int = 0
    pushes: Push | None = None  # the kicks as applied: times when each landed, inf never
    # (N, 4) bool, the FALL_CAUSES that held at the step the fall was detected (several can)
    fall_causes: np.ndarray | None = None
    leg_gap: LegGap | None = None  # with SimToSim(leg_gap=True)

    def fall_cause_counts(self) -> dict[str, int]:
        """How many falls each of FALL_CAUSES ended (several can hold at once, so the counts
        can sum past the falls)."""
        return {name: int(self.fall_causes[:, i].sum()) for i, name in enumerate(FALL_CAUSES)}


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
                 timestep: float, substeps: int, nthread: int = 0,
                 latency_ms: float = 0.0, leg_collision: bool = False,
                 leg_gap: bool = False) -> None:
        if abs(timestep * substeps - policy.control_dt) > 1e-9:
            raise DbhlError(f"timestep {timestep} x {substeps} substeps != the policy's control "
                            f"dt {policy.control_dt}")
        self.latency_steps = latency_steps(latency_ms, timestep)
        self.latency_ms = round(self.latency_steps * timestep * 1000.0, 6)  # as applied
        robot = policy.contract.get("robot", "h1_2")
        self.policy, self.terrain, self.num_envs = policy, terrain, num_envs
        self.model = build_scene(terrain, robot, RobotModelConfig(
            timestep=timestep, leg_collision=leg_collision, leg_gap_sensors=leg_gap))
        check_gains(self.model, policy)
        self.substeps = substeps
        self.sim = CpuBackend(self.model, num_envs, nthread=nthread)
        self.queries = TerrainQueries(terrain)
        self.qpos0 = home_qpos(self.model, robot)
        m = self.model
        self._scratch = mujoco.MjData(m)  # spawn kinematics
        feet = [m.body(f).id for f in FEET.values()]
        self._sole_geoms = np.flatnonzero(np.isin(m.geom_bodyid, feet) &  # their contact boxes
                                          (m.geom_type == mujoco.mjtGeom.mjGEOM_BOX) &
                                          ((m.geom_contype | m.geom_conaffinity) != 0))
        self._adr = {n: (int(m.sensor(n).adr[0]), int(m.sensor(n).dim[0])) for n in
                     ("imu_quat", "imu_gyro", "pelvis_pos", "pelvis_quat", "left_sole_pos",
                      "right_sole_pos", "left_foot_contact", "right_foot_contact")}
        self._gap_cols = np.array([m.sensor_adr[i] for i in range(m.nsensor)
                                   if m.sensor(i).name.startswith(LEG_GAP_PREFIX)], dtype=int)

    def _sensor(self, name: str) -> np.ndarray:
        a, d = self._adr[name]
        return self.sim.sensordata.numpy()[:, a:a + d]

    def _feet(self, name: str) -> np.ndarray:
        """(N, 2, dim) left and right foot sensor `left_<name>`, `right_<name>`."""
        return np.stack([self._sensor(f"left_{name}"), self._sensor(f"right_{name}")], 1)

    def run(self, duration_s: float, speed: float, *, push: Push | None = None,
            record: bool = False, progress=None, on_step=None, start_noise: float = 0.0,
            rng: np.random.Generator | None = None) -> EpisodeBatch:
        """Episodes of `duration_s` at the heading command `speed`. `on_step(t)` is called
        after every control step (snapshots); `progress(k)` counts control steps;
        `start_noise` (rad) perturbs the spawn's joint angles, drawn from `rng`."""
        n, p = self.num_envs, self.policy
        qpos = self.spawn_qpos(start_noise, rng)
        ctrl = np.repeat(p.default[None], n, 0)
        self.sim.reset(torch.arange(n), torch.as_tensor(qpos), torch.zeros(n, self.model.nv),
                       torch.as_tensor(ctrl))
        observer = p.observer(n)
        x0 = self._sensor("pelvis_pos")[:, 0].copy()
        x_prev = x0.copy()
        rear0 = self._rear_x()
        rear_prev = rear0.copy()
        walked = RearFootDisplacement(rear0)
        last_action = np.zeros((n, p.num_actions))
        fell = np.zeros(n, dtype=bool)
        fall_time = np.full(n, np.inf)
        causes = np.zeros((n, len(FALL_CAUSES)), dtype=bool)
        x_at_fall = np.zeros(n)
        steps = int(round(duration_s / p.control_dt))
        # latency d = lag * substeps + split physics steps: in control step k the target of
        # step k - lag - 1 is held for `split` physics steps, then that of step k - lag applies
        lag, split = divmod(self.latency_steps, self.substeps)
        pending = [ctrl.copy() for _ in range(lag + 1)]  # targets of steps k - lag - 1 .. k - 1
        times, zmp_d, lateral, stance = [], [], [], []
        tilt0, height0 = self._upright_state()
        forward, tilts, heights, fallen = [x0.copy()], [tilt0], [height0], [fell.copy()]
        rears = [rear0.copy()]
        # a kick lands at the start of the first control step at or after its time; one the
        # episode never reaches stays inf
        landed = np.full(push.times.shape, np.inf) if push is not None else None
        offset = np.full(push.times.shape, np.nan) if push is not None else None
        unstable_total = 0
        gap = LegGap.empty(n) if len(self._gap_cols) else None
        for k in range(steps):
            t = k * p.control_dt
            qpos_now, qvel_now = self.sim.qpos.numpy(), self.sim.qvel.numpy()
            q, dq = qpos_now[:, 7:], qvel_now[:, 6:]
            iq, ig = self._sensor("imu_quat"), self._sensor("imu_gyro")
            r_pelvis, _ = observer.pelvis_state(iq, ig, q, dq)
            command = observer.heading_command(np.full(n, speed), r_pelvis)
            obs = observer.observe(q, dq, iq, ig, command, last_action)
            last_action = p.act(obs).astype(np.float64)
            pending.append(p.targets(last_action))
            held, due_now = pending[0], pending[1]
            pending.pop(0)
            if push is not None:
                due = (push.times <= t + 1e-9) & ~np.isfinite(landed)
                if due.any():
                    kick = (push.delta_v * due[..., None]).sum(0)
                    self.sim.qvel[:, :2] += torch.as_tensor(kick)
                    landed[due] = t
                    offset[due] = np.broadcast_to(self._sensor("pelvis_pos")[:, 1], due.shape)[due]
            bad = np.zeros(n, dtype=bool)
            for target, nstep in ((held, split), (due_now, self.substeps - split)):
                if nstep:
                    self.sim.ctrl[:] = torch.as_tensor(target)
                    bad |= self.sim.step(nstep).unstable.numpy().astype(bool)
            if bad.any():  # counted as a fall; the world restarts so NaNs do not linger
                unstable_total += int(bad.sum())
                ids = np.flatnonzero(bad)
                self.sim.reset(torch.as_tensor(ids), torch.as_tensor(qpos[ids]),
                               torch.zeros(len(ids), self.model.nv), torch.as_tensor(ctrl[ids]))
            x_now = np.where(bad, x_prev, self._sensor("pelvis_pos")[:, 0])
            rear_now = np.where(bad, rear_prev, self._rear_x())
            rear_prev = rear_now
            conditions = np.column_stack([self._fall_conditions(), bad])
            now = conditions.any(1)
            new = now & ~fell
            causes[new] = conditions[new]
            x_at_fall[new] = x_now[new] - x0[new]
            x_prev = x_now
            fall_time[new] = t + p.control_dt
            fell |= now
            walked.update(rear_now, fell)
            if gap is not None:
                gap.update(self.sim.sensordata.numpy()[:, self._gap_cols].min(1), ~fell)
            if record:
                tilt, height = self._upright_state()
                rears.append(rear_now.copy())
                times.append(t + p.control_dt)
                zmp_d.append(np.where(fell, np.nan, self._zmp_distance()))
                lateral.append(self._sensor("pelvis_pos")[:, 1].copy())
                stance.append(self._stance())
                forward.append(x_now.copy())
                tilts.append(tilt)
                heights.append(height)
                fallen.append(fell.copy())
            if on_step is not None:
                on_step(t + p.control_dt)
            if progress is not None:
                progress(1)
            if fell.all():
                if progress is not None:
                    progress(steps - k - 1)
                break
        out = EpisodeBatch(walked.value.copy(), fell, fall_time, duration_s,
                           x_at_fall=np.where(fell, x_at_fall, np.nan), spawn_qpos=qpos,
                           unstable=unstable_total,
                           pushes=None if push is None else Push(landed, push.delta_v, offset),
                           fall_causes=causes, leg_gap=gap)
        if record:
            out.times, out.zmp_distance = np.array(times), np.array(zmp_d)
            out.lateral, out.stance = np.array(lateral), np.array(stance)
            out.forward, out.tilt = np.array(forward), np.array(tilts)
            out.rear_x = np.array(rears)
            out.height, out.fallen = np.array(heights), np.array(fallen)
        return out

    def spawn_qpos(self, start_noise: float = 0.0, rng: np.random.Generator | None = None
                   ) -> np.ndarray:
        """(N, nq) spawn states: the default standing pose, its joint angles + U(-R, R) rad
        clipped to their ranges, the pelvis shifted in z so that the lowest point of the feet's
        collision boxes is as high as in the default pose."""
        check_range("start_noise", start_noise, 0.0, MAX_START_NOISE)
        qpos = np.repeat(self.qpos0[None], self.num_envs, 0)
        if start_noise == 0:
            return qpos
        rng = np.random.default_rng() if rng is None else rng
        m = self.model
        joints = np.flatnonzero(m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)
        adr = m.jnt_qposadr[joints]
        noisy = qpos[:, adr] + rng.uniform(-start_noise, start_noise, (self.num_envs, len(adr)))
        limited = m.jnt_limited[joints].astype(bool)
        lo = np.where(limited, m.jnt_range[joints, 0], -np.inf)
        hi = np.where(limited, m.jnt_range[joints, 1], np.inf)
        qpos[:, adr] = np.clip(noisy, lo, hi)
        sole_z = self._lowest_sole(self.qpos0)
        for i in range(self.num_envs):
            qpos[i, 2] += sole_z - self._lowest_sole(qpos[i])
        return qpos

    def _lowest_sole(self, qpos: np.ndarray) -> float:
        """The lowest point of the feet's collision boxes at `qpos` (world z)."""
        data = self._scratch
        data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, data)
        g = self._sole_geoms
        rot = data.geom_xmat[g].reshape(-1, 3, 3)
        return float((data.geom_xpos[g, 2] -
                      (np.abs(rot[:, 2, :]) * self.model.geom_size[g]).sum(1)).min())

    def _rear_x(self) -> np.ndarray:
        """(N,) the smaller of the two soles' x: the rear foot."""
        return self._feet("sole_pos")[..., 0].min(axis=1).astype(np.float64)

    def _stance(self) -> np.ndarray:
        """(N,) the left sole's centre minus the right's, sideways in the pelvis' heading
        frame (m): the stance width a narrow path has to hold."""
        yaw = yaw_of_matrix(quat_to_matrix(self._sensor("pelvis_quat")))
        soles = self._feet("sole_pos").astype(np.float64)
        rel = to_yaw_frame(torch.as_tensor(soles[:, 0, :2] - soles[:, 1, :2]),
                           torch.as_tensor(yaw))
        return rel[:, 1].numpy()

    def _upright_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(N,) pelvis tilt from the vertical (rad), (N,) pelvis height above the walkway top."""
        pos = self._sensor("pelvis_pos")
        cos = np.clip(quat_to_matrix(self._sensor("pelvis_quat"))[:, 2, 2], -1.0, 1.0)
        height = pos[:, 2] - self.queries.centreline_top(pos[:, 0])
        return np.arccos(cos), np.asarray(height, dtype=np.float64)

    def _fall_conditions(self) -> np.ndarray:
        """(N, 3) bool: the pelvis tilted past MAX_TILT, the pelvis below MIN_BASE_HEIGHT (or
        its state not finite), a sole FOOT_DROP below the walkway top (FALL_CAUSES' order)."""
        pos = self._sensor("pelvis_pos")
        r = quat_to_matrix(self._sensor("pelvis_quat"))
        tilt = r[:, 2, 2] < math.cos(MAX_TILT)
        low = pos[:, 2] - self.queries.centreline_top(pos[:, 0]) < MIN_BASE_HEIGHT
        soles = self._feet("sole_pos")
        tops = self.queries.centreline_top(soles[..., 0].reshape(-1)).reshape(-1, 2)
        off = (soles[..., 2] < tops - FOOT_DROP).any(1)
        finite = np.isfinite(pos).all(1)
        return np.stack([tilt, low | ~finite, off], 1)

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
