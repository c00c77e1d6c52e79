"""The DBHL environment: batched, device-agnostic torch on a simulator backend.

rsl-rl-lib's VecEnv: `get_observations()` and `step(actions)` return TensorDicts with groups
`policy` (actor) and `critic`; `extras` holds time-outs for bootstrapping, the per-term reward
vector (the reward-vector critic's targets), episode sums per term and the ZMP quantities.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace

import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from dbhl.errors import DbhlError
from dbhl.robot.build import TORSO, TOUCH_SENSORS, default_joint_angles
from dbhl.robot.config import RobotModelConfig
from dbhl.robot.figures import load_figures
from dbhl.runtime.contract import contract_conventions
from dbhl.scene import build_scene, home_qpos
from dbhl.sim import check_device, make_backend
from dbhl.task import momentum
from dbhl.task import zmp as zmp_lib
from dbhl.task.config import TaskConfig
from dbhl.task.curriculum import TrainingCurriculum, lerp_pair
from dbhl.task.math import to_yaw_frame, wrap_angle
from dbhl.task.momentum import capture_point
from dbhl.task.observations import height_scan_coords, height_scan_points
from dbhl.task.observe import make_observations
from dbhl.task.randomization import Randomizer
from dbhl.task.rewards import REWARD_TERMS, RewardContext
from dbhl.task.state import RobotState, StateReader
from dbhl.terrain import TerrainQueries, make_grid, make_track

# The capture point's edge distance (m) on planar tiles, which have no edge to keep inside:
# far past any margin, so rewards.capture_point is 0 there.
CAPTURE_EDGE_PLANAR = 10.0


@dataclass
class TerrainProbe:
    """The terrain around one state, from a single batched query (one pass over the tiles)."""

    base_ground: torch.Tensor  # (N,) surface under the pelvis
    base_ref: torch.Tensor  # (N,) walkway top on the tile's centreline at the pelvis' x
    sole_ground: torch.Tensor  # (N, 2) surface under each sole centre
    sole_ref: torch.Tensor  # (N, 2) walkway top on the centreline at each sole's x
    sole_edge: torch.Tensor  # (N, 2) signed distance of each sole centre to the walkway edge
    capture_edge: torch.Tensor  # (N,) signed distance of the capture point to the walkway edge
    capture_xy: torch.Tensor  # (N, 2) the capture point itself (world x y)
    scan: torch.Tensor  # (N, P) surface at the height-field points (base yaw frame)


@contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run the block with `n` torch intra-op threads (None: leave the setting alone)."""
    previous = torch.get_num_threads()
    if n is None or n == previous:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


class DbhlEnv(VecEnv):
    """num_envs worlds of the H1-2 on the curriculum grid (or one named track).

    `step_threads`: torch intra-op threads during `step` with the CPU backend. One: the physics
    pool already uses every core, and torch's OpenMP workers (which spin after each parallel
    op) compete with it for them. On the shared 2-core VM under load that made the task code
    up to ~5x slower and the physics ~1.3x at 512 worlds; on an idle machine one thread costs
    nothing, as the task's tensors (<= 10^5 entries) gain little from a second. None leaves
    torch's setting as it is (the default with other backends).
    """

    def __init__(self, cfg: TaskConfig, *, device: str = "cpu", backend: str = "cpu",
                 training: bool = True) -> None:
        if cfg.num_envs < 1:
            raise DbhlError(f"num_envs={cfg.num_envs} is out of range; allowed: >= 1")
        self.cfg, self.training = cfg, training
        self.device = check_device(device, backend)
        self.step_threads: int | None = 1 if backend == "cpu" and self.device.type == "cpu" \
            else None
        self.dtype = torch.float32
        self.num_envs = cfg.num_envs
        self.gen = torch.Generator(device=self.device).manual_seed(cfg.seed)
        figs = load_figures(cfg.robot)

        # ---- world ----
        self.terrain = make_track(cfg.track) if cfg.track else make_grid(cfg.curriculum.grid)
        self.model = build_scene(self.terrain, cfg.robot,
                                 RobotModelConfig(timestep=cfg.sim.timestep,
                                                  leg_collision=cfg.sim.leg_collision),
                                 sleep=backend != "warp")  # Warp: no per-tree sleep policy
        self.sim = make_backend(backend, self.model, self.num_envs, nthread=cfg.sim.nthread,
                                device=str(self.device), njmax=cfg.sim.njmax,
                                nconmax=cfg.sim.nconmax)
        self.queries = TerrainQueries(self.terrain, device=self.device, dtype=self.dtype)
        self.reader = StateReader(self.model, self.device, self.dtype)
        hs = cfg.observations.height_scan
        self.scan_points = height_scan_points(hs.num_x, hs.num_y, hs.spacing, device=self.device,
                                              dtype=self.dtype)
        self._probe_of: tuple[int, TerrainProbe] | None = None
        self.fall_touch_ids = torch.tensor(
            [list(TOUCH_SENSORS).index(n) for n in ("pelvis_touch", "upper_body_touch")],
            device=self.device)
        self.dt = cfg.sim.timestep * cfg.sim.substeps
        self.max_episode_length = math.ceil(cfg.terminations.episode_length_s / self.dt)
        self.episode_length_buf = torch.zeros(self.num_envs, dtype=torch.long, device=device)

        # ---- joints and actions ----
        motors = list(figs.motor_order)
        action_joints = cfg.control.action_joints or figs.controlled_joints
        unknown = [j for j in action_joints if j not in motors]
        if unknown:
            raise DbhlError(f"unknown action joints {unknown}; allowed: {', '.join(motors)}")
        self.action_joints = tuple(action_joints)
        self.obs_joints = figs.controlled_joints
        self.action_ids = torch.tensor([motors.index(j) for j in self.action_joints], device=device)
        self.obs_ids = torch.tensor([motors.index(j) for j in self.obs_joints], device=device)
        self.num_actions = len(self.action_joints)
        f32 = {"device": self.device, "dtype": self.dtype}
        self.default_q = torch.as_tensor(default_joint_angles(cfg.robot), **f32)
        ranges = torch.tensor([figs.joint(j).range for j in motors], **f32)
        mid, half = ranges.mean(1), 0.5 * (ranges[:, 1] - ranges[:, 0])
        soft = cfg.rewards.soft_joint_limit
        self.soft_limits = torch.stack([mid - soft * half, mid + soft * half], 1)
        n, a = self.num_envs, self.num_actions
        self.actions = torch.zeros(n, a, **f32)
        self.last_actions = torch.zeros(n, a, **f32)
        self.last_last_actions = torch.zeros(n, a, **f32)
        self.targets = self.default_q.repeat(n, 1)
        self.command = torch.zeros(n, 3, **f32)
        self.air_time = torch.zeros(n, 2, **f32)
        self.contact_time = torch.zeros(n, 2, **f32)
        self.episode_vx = torch.zeros(n, **f32)  # sum of forward speeds (yaw frame) this episode
        self.was_contact = torch.zeros(n, 2, dtype=torch.bool, device=device)
        self.prev_base_vel = torch.zeros(n, 3, **f32)
        self.prev_qd = torch.zeros(n, 27, **f32)

        # ---- curriculum: each world's tile ----
        rows = self.terrain.num_rows
        self.origins = torch.as_tensor(self.terrain.origins, **f32)  # (rows, cols, 3)
        weights = torch.as_tensor(self.terrain.column_weights, **f32)
        self.env_cols = torch.multinomial(weights, n, replacement=True, generator=self.gen)
        max_init = min(cfg.curriculum.max_init_level, rows - 1) if cfg.curriculum.enabled else 0
        self.env_levels = torch.randint(0, max_init + 1, (n,), generator=self.gen, device=device)
        if not cfg.curriculum.enabled and rows > 1:  # evaluation on a grid: every level
            self.env_levels = torch.randint(0, rows, (n,), generator=self.gen, device=device)
        self.env_origins = self.origins[self.env_levels, self.env_cols]
        self._path_tiles = torch.as_tensor(self.terrain.kinds != "planar", device=self.device)
        self._mirror_shift = self._backward_spawn_shift(cfg)
        # extras["ended"] per ending episode (dbhl.experiments.episodes); training needs none
        self.report_ended = False
        self.home_qpos = torch.as_tensor(home_qpos(self.model, cfg.robot), **f32)

        # ---- rewards ----
        self.reward_names = [k for k, w in cfg.rewards.weights.items() if w != 0.0]
        missing = [k for k in self.reward_names if k not in REWARD_TERMS]
        if missing:
            raise DbhlError(f"unknown reward terms {missing}; allowed: {', '.join(REWARD_TERMS)}")
        self.base_reward_weights = torch.tensor(
            [cfg.rewards.weights[k] for k in self.reward_names], **f32)
        self.reward_weights = self.base_reward_weights.clone()
        tc = cfg.training_curriculum
        self._penalty_cols = torch.tensor(
            [i for i, k in enumerate(self.reward_names)
             if k in tc.penalty_terms and cfg.rewards.weights[k] < 0], device=device,
            dtype=torch.long)
        self.episode_sums = torch.zeros(n, len(self.reward_names), **f32)
        self.unstable_total = 0

        self.randomizer = Randomizer(self.sim, cfg.randomization, figs,
                                     seed=cfg.seed, decimation=cfg.sim.substeps)
        self.observations = make_observations(cfg.observation_set, self)
        # evaluation runs the task as configured: s = 1
        self.curriculum = TrainingCurriculum(
            tc if training else replace(tc, enabled=False), self.max_episode_length)
        self._apply_curriculum()
        self.extras: dict = {"log": {}}
        self._reset(torch.arange(n, device=device))
        self.state = self.reader.read(self.sim)
        self._obs = self.observations.compute(self.state, reset_ids=torch.arange(n, device=device))

    # ------------------------------------------------------------------ VecEnv
    def get_observations(self) -> TensorDict:
        return self._obs

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        with torch_threads(self.step_threads):
            return self._step(actions)

    def _step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        if actions.shape != (self.num_envs, self.num_actions):
            raise DbhlError(f"actions have shape {tuple(actions.shape)}; allowed: "
                            f"({self.num_envs}, {self.num_actions})")
        clip = self.cfg.control.action_clip
        self.last_last_actions.copy_(self.last_actions)
        self.last_actions.copy_(self.actions)
        self.actions = torch.clamp(actions.to(self.device, self.dtype), -clip, clip)
        applied = self.randomizer.perturb_action(self.actions) if self.training else self.actions
        self.targets = self.default_q.repeat(self.num_envs, 1)
        self.targets[:, self.action_ids] += self.cfg.control.action_scale * applied

        unstable = self._simulate(self.targets)
        self.episode_length_buf += 1
        self.state = state = self.reader.read(self.sim)
        ctx = self._reward_context(state)
        terminated, time_out, reasons = self._terminations(state)
        ctx.terminated = terminated
        terms = torch.stack([REWARD_TERMS[k](ctx) for k in self.reward_names], dim=1)
        terms = torch.nan_to_num(terms, nan=0.0, posinf=0.0, neginf=0.0)
        terms[unstable] = 0.0
        weighted = terms * self.reward_weights * self.dt
        reward = weighted.sum(dim=1)
        if self.cfg.rewards.only_positive:
            reward = torch.clamp(reward, min=0.0)
        self.episode_sums += weighted
        self.episode_vx += ctx.body_vel_yaw[:, 0]

        reasons["unstable"] = unstable
        terminated = terminated | unstable
        dones = terminated | time_out
        reasons["time_out"] = time_out
        self.extras = {
            "time_outs": time_out.to(self.dtype),
            "reward_terms": weighted,
            "reward_names": self.reward_names,
            "zmp": {"distance": ctx.zmp_distance, "point": self._zmp.zmp, "p_csp": self._zmp.p_csp,
                    "valid": self._zmp.valid},
            "log": {},
        }
        reset_ids = dones.nonzero(as_tuple=False).flatten()
        if len(reset_ids):
            self._log_episodes(reset_ids, int(unstable.sum()), reasons)
            self.curriculum.episodes_ended(int(self.episode_length_buf[reset_ids].sum()),
                                           len(reset_ids))
            ended = self._ended_episodes(reset_ids, reasons) if self.report_ended else None
            self._reset(reset_ids)
            if ended is not None:
                ended["level_move"] = self.env_levels[reset_ids] - ended["level"]
                self.extras["ended"] = ended
            self._refresh(reset_ids)
        if self.curriculum.step():
            self._apply_curriculum()
        self._obs = self.observations.compute(self.state, reset_ids=reset_ids)
        return self._obs, reward, dones.to(self.dtype), self.extras

    # ------------------------------------------------------------------ physics
    def _simulate(self, targets: torch.Tensor) -> torch.Tensor:
        """Push, disturb, then step `substeps` in one call. The action delay is MuJoCo's own
        actuator delay (per-world `actuator_delay`, set by the randomizer): each actuator
        keeps the previous target for the world's delay, in whole substeps."""
        self.randomizer.step_pushes(self.dt)
        self.randomizer.apply_torque_rfi()  # one draw held over the control step
        self.sim.ctrl[:] = targets.to(self.sim.ctrl.device, self.sim.ctrl.dtype)
        unstable = self.sim.step(self.cfg.sim.substeps).unstable.to(self.device)
        self.unstable_total += int(unstable.sum())
        return unstable

    # ------------------------------------------------------------------ rewards
    def _reward_context(self, s: RobotState) -> RewardContext:
        contact = zmp_lib.foot_contact(s.foot_contacts)
        first = contact & ~self.was_contact
        self.air_time += self.dt
        air_at_touchdown = self.air_time * first
        self.air_time = torch.where(contact, torch.zeros_like(self.air_time), self.air_time)
        self.contact_time = torch.where(contact, self.contact_time + self.dt,
                                        torch.zeros_like(self.contact_time))
        self.was_contact = contact

        probe = self.probe(s)
        height, edge, base_ground = probe.sole_ground, probe.sole_edge, probe.base_ground
        force, torque = zmp_lib.ground_wrench(s.foot_contacts)
        self._zmp = zmp_lib.zmp_distance(force, torque, s.sole_pos, contact,
                                         ground_z=height.min(dim=1).values)
        mass = self.randomizer.total_mass.to(self.device, self.dtype)
        l_base = momentum.angular_momentum_about_base(
            s.angmom_com, mass, s.com, s.com_vel, s.base_pos, s.base_lin_vel_world)
        base_acc = (s.base_lin_vel_world - self.prev_base_vel) / self.dt
        self.prev_base_vel = s.base_lin_vel_world.clone()
        joint_acc = (s.qd - self.prev_qd) / self.dt
        self.prev_qd = s.qd.clone()
        v = s.base_lin_vel_world
        vel_yaw = torch.cat([to_yaw_frame(v[:, :2], s.yaw), v[:, 2:3]], dim=1)
        self.command[:, 2] = self._yaw_rate_command(s.yaw)
        return RewardContext(
            state=s, cfg=self.cfg.rewards, dt=self.dt, command=self.command,
            actions=self.actions, last_actions=self.last_actions,
            last_last_actions=self.last_last_actions, targets=self.targets,
            soft_limits=self.soft_limits, contact=contact, air_time=air_at_touchdown,
            first_contact=first, sole_height=s.sole_pos[:, :, 2] - height,
            base_height=s.base_pos[:, 2] - base_ground, edge_distance=edge,
            zmp_distance=self._zmp.distance, angmom_base=l_base, base_acc=base_acc,
            body_vel_yaw=vel_yaw, episode_time=self.episode_length_buf.to(self.dtype) * self.dt,
            joint_acc=joint_acc, air_time_now=self.air_time, contact_time=self.contact_time,
            path_offset=self._path_offset(s),
            capture_edge=torch.where(self._on_path(), probe.capture_edge, CAPTURE_EDGE_PLANAR),
            capture_xy=probe.capture_xy,
            since_push=self.randomizer.pushes.since_push.to(self.device, self.dtype))

    def _on_path(self, ids: torch.Tensor | slice = slice(None)) -> torch.Tensor:
        """Whether worlds `ids` stand on a path tile (not a planar one)."""
        return self._path_tiles[self.env_levels[ids], self.env_cols[ids]]

    def _path_offset(self, s: RobotState) -> torch.Tensor:
        """|y| of the pelvis from its tile's centreline (paths run along x), 0 on planar tiles."""
        return torch.abs(s.base_pos[:, 1] - self.env_origins[:, 1]) * self._on_path()

    def _yaw_rate_command(self, yaw: torch.Tensor) -> torch.Tensor:
        """clip(0.5 * heading error to +x, ±1 rad/s): keep facing along the path."""
        c = self.cfg.commands
        return torch.clamp(c.heading_gain * wrap_angle(-yaw), -c.max_yaw_rate, c.max_yaw_rate)

    # ------------------------------------------------------------------ terminations
    def _terminations(self, s: RobotState
                      ) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """(terminated, time-out, each reason's (N,) flags); a fall is never a time-out."""
        t = self.cfg.terminations
        tilt = s.projected_gravity[:, 2] > -math.cos(t.max_tilt)
        probe = self.probe(s)  # the walkway's top along the tile's centreline
        low = s.base_pos[:, 2] - probe.base_ref < t.min_base_height
        off_path = (s.sole_pos[:, :, 2] < probe.sole_ref - t.foot_drop).any(dim=1)
        non_finite = ~torch.isfinite(s.base_pos).all(dim=1)
        body = (s.touches[:, self.fall_touch_ids] > 0).any(dim=1) if t.body_contact_ends \
            else torch.zeros_like(tilt)  # knees and thighs may touch (the collision penalty)
        terminated = tilt | low | off_path | non_finite | body
        time_out = self.episode_length_buf >= self.max_episode_length
        reasons = {"tilt": tilt, "height": low, "off_path": off_path, "body_contact": body,
                   "non_finite": non_finite}
        return terminated, time_out & ~terminated, reasons

    # ------------------------------------------------------------------ resets
    def _reset(self, ids: torch.Tensor, move_levels: bool = True) -> None:
        if move_levels and self.cfg.curriculum.enabled and self.terrain.num_rows > 1:
            self._update_levels(ids)
        self.env_origins[ids] = self.origins[self.env_levels[ids], self.env_cols[ids]]
        self._ramp_randomization(ids)
        n = len(ids)
        f32 = {"device": self.device, "dtype": self.dtype}
        qpos = self.home_qpos.repeat(n, 1)  # standing at the origin, facing +x
        qpos[:, :3] += self.env_origins[ids]
        noise = self.cfg.reset.joint_noise
        qpos[:, 7:] += noise * (2 * torch.rand(n, 27, generator=self.gen, **f32) - 1)
        qvel = torch.zeros(n, self.model.nv, **f32)
        ctrl = self.default_q.repeat(n, 1)
        self.randomizer.reset(ids.to(self.randomizer.device))
        vx, vy = self.command_ranges
        lo = torch.tensor([vx[0], vy[0]], **f32).repeat(n, 1)
        hi = torch.tensor([vx[1], vy[1]], **f32).repeat(n, 1)
        commands = self.cfg.commands
        if commands.forward_on_paths:
            on_path = self._on_path(ids)
            low = vx[0] if commands.backward_on_paths else max(vx[0], 0.0)
            lo[on_path] = torch.tensor([low, 0.0], **f32)
            hi[on_path] = torch.tensor([max(vx[1], 0.0), 0.0], **f32)
        self.command[ids, :2] = lo + (hi - lo) * torch.rand(n, 2, generator=self.gen, **f32)
        if commands.stand_share > 0:
            stand = torch.rand(n, generator=self.gen, **f32) < commands.stand_share
            self.command[ids[stand], :2] = 0.0
        if self._mirror_shift is not None:  # backward on a path: from the far platform
            back = on_path & (self.command[ids, 0] < 0)
            qpos[back, 0] += self._mirror_shift
            self.env_origins[ids[back], 0] += self._mirror_shift
        self.sim.reset(ids.cpu(), qpos.cpu(), qvel.cpu(), ctrl.cpu())
        self.command[ids, 2] = 0.0
        for buf in (self.actions, self.last_actions, self.last_last_actions, self.air_time,
                    self.contact_time, self.episode_vx, self.prev_base_vel, self.prev_qd):
            buf[ids] = 0.0
        self.targets[ids] = ctrl
        self.was_contact[ids] = True
        self.episode_length_buf[ids] = 0
        self.episode_sums[ids] = 0.0

    @staticmethod
    def _backward_spawn_shift(cfg: TaskConfig) -> float | None:
        """m along x from a grid tile's spawn point to its mirror image on the far platform
        (commands.backward_on_paths); None when path worlds do not walk backward."""
        c = cfg.commands
        if c.backward_on_paths and not c.forward_on_paths:
            raise DbhlError("commands.backward_on_paths needs commands.forward_on_paths true "
                            "(without it path worlds draw the whole command range anyway)")
        if not c.backward_on_paths or cfg.track:
            return None
        tile = cfg.curriculum.grid.tile
        spawn_x = tile.spawn_local[0]
        if spawn_x > tile.end_platform_length:
            raise DbhlError(f"commands.backward_on_paths needs the mirrored spawn on the far "
                            f"platform: spawn {spawn_x} m into the tile > end_platform_length="
                            f"{tile.end_platform_length}")
        return tile.tile_length - 2.0 * spawn_x

    def _update_levels(self, ids: torch.Tensor) -> None:
        """legged_gym's rule: walked more than half the tile -> up; less than half of what the
        command asked -> down; past the last level (or, for `curriculum.random_share` of the
        resets, whatever it walked) -> a random level."""
        if not hasattr(self, "state"):
            return
        walked = self._walked(ids)
        tile_length = self.terrain.tile_size[0]
        up = walked > 0.5 * tile_length
        asked = torch.linalg.norm(self.command[ids, :2], dim=1) * self.cfg.terminations.\
            episode_length_s
        down = (walked < 0.5 * asked) & ~up
        levels = self.env_levels[ids] + up.long() - down.long()
        rows = self.terrain.num_rows
        redraw = levels >= rows
        share = self.cfg.curriculum.random_share
        if share > 0:
            redraw |= torch.rand(len(ids), generator=self.gen, device=self.device) < share
        levels[redraw] = torch.randint(0, rows, (int(redraw.sum()),), generator=self.gen,
                                       device=self.device)
        self.env_levels[ids] = levels.clamp(min=0)

    def _ramp_randomization(self, ids: torch.Tensor) -> None:
        """Scale the pushes (`curriculum.push_full_level`) and the other Table II rows
        (`curriculum.rows_full_level`) of worlds `ids` by their level; an evaluation env, or a
        run without the ramps, draws the full rows everywhere."""
        c = self.cfg.curriculum
        if not (self.training and c.enabled):
            return
        level = self.env_levels[ids].to(self.dtype)
        for full_level, start, target in ((c.push_full_level, c.push_scale_start,
                                           self.randomizer.pushes),
                                          (c.rows_full_level, c.rows_scale_start,
                                           self.randomizer)):
            if full_level > 0:
                ramp = (level / full_level).clamp(max=1.0)
                target.set_world_scale(ids, start + (1.0 - start) * ramp)

    def _walked(self, ids: torch.Tensor) -> torch.Tensor:
        """Horizontal distance of worlds `ids` from their spawn (the curriculum's measure)."""
        return torch.linalg.norm(self.state.base_pos[ids, :2] - self.env_origins[ids, :2], dim=1)

    def _ended_episodes(self, ids: torch.Tensor, reasons: dict[str, torch.Tensor]
                        ) -> dict[str, torch.Tensor | dict[str, torch.Tensor]]:
        """What each ending episode was asked and did (`extras["ended"]`, for
        dbhl.experiments.episodes): its command, tile, length, distance from the spawn and
        why it ended; `level_move` (+1 / 0 / -1) is added once the terrain curriculum moved it."""
        return {"ids": ids, "command": self.command[ids, :2].clone(),
                "level": self.env_levels[ids].clone(), "column": self.env_cols[ids].clone(),
                "length_s": self.episode_length_buf[ids].to(self.dtype) * self.dt,
                "walked": self._walked(ids), "reasons": {k: v[ids] for k, v in reasons.items()}}

    def restart_episodes(self) -> None:
        """Every world starts a new episode now, on its current level, with a command drawn at
        the current training level s (a resumed run's first episodes were drawn before its s
        was restored)."""
        ids = torch.arange(self.num_envs, device=self.device)
        self._reset(ids, move_levels=False)  # no episode was run: no level earned or lost
        self._refresh(ids)
        self._obs = self.observations.compute(self.state, reset_ids=ids)

    def _log_episodes(self, ids: torch.Tensor, unstable: int,
                      reasons: dict[str, torch.Tensor]) -> None:
        log = self.extras["log"]
        seconds = self.cfg.terminations.episode_length_s
        for i, name in enumerate(self.reward_names):
            log[f"Episode_Reward/{name}"] = self.episode_sums[ids, i].mean() / seconds
        # share of the episodes ending now by each reason (a fall may have several)
        for name, flags in reasons.items():
            log[f"Episode_Termination/{name}"] = flags[ids].float().mean()
        steps = self.episode_length_buf[ids].clamp(min=1).to(self.dtype)
        log["Episode/forward_velocity"] = (self.episode_vx[ids] / steps).mean()
        log["Episode/command_vx"] = self.command[ids, 0].mean()
        log["Curriculum/training_level"] = self.curriculum.level
        log["Curriculum/terrain_level"] = self.env_levels.float().mean()
        log["Curriculum/push_scale"] = self.randomizer.pushes.world_scale.mean() * \
            self.randomizer.pushes.strength
        if self.randomizer.world_scale is not None:
            log["Curriculum/rows_scale"] = self.randomizer.world_scale.mean()
        log["Episode/length_s"] = self.episode_length_buf[ids].float().mean() * self.dt
        log["Sim/unstable_worlds"] = float(unstable)
        log["Sim/unstable_total"] = float(self.unstable_total)
        log["Sim/overflow_total"] = float(self.sim.total_overflow)

    def _refresh(self, ids: torch.Tensor) -> None:
        """Read the state after resetting worlds `ids`; only their terrain probe is recomputed
        (the other worlds did not move)."""
        old = self.probe(self.state)
        self.state = fresh = self.reader.read(self.sim)
        part = self._probe_rows(fresh, ids)
        merged = TerrainProbe(**{k: getattr(old, k).clone() for k in vars(old)})
        for k in vars(merged):
            getattr(merged, k)[ids] = getattr(part, k)
        self._probe_of = (id(fresh), merged)

    def probe(self, s: RobotState) -> TerrainProbe:
        """Terrain heights and edge distances around state `s`, computed once per state."""
        if self._probe_of is not None and self._probe_of[0] == id(s):
            return self._probe_of[1]
        probe = self._probe_rows(s, None)
        self._probe_of = (id(s), probe)
        return probe

    def _probe_rows(self, s: RobotState, ids: torch.Tensor | None) -> TerrainProbe:
        """One terrain query for every point the step needs, as (N, P) x and y columns:
        the soles and the capture point (height and edge distance), the pelvis, the centreline
        under the pelvis and under each sole (at the tile's centre y), then the height-scan
        points."""
        rows = slice(None) if ids is None else ids
        base_pos, base_quat, sole_pos = s.base_pos[rows], s.base_quat[rows], s.sole_pos[rows]
        capture = capture_point(s.com[rows], s.com_vel[rows], sole_pos)
        yc = self.env_origins[rows, 1:2]
        scan_x, scan_y = height_scan_coords(self.scan_points, base_pos, base_quat)
        sole_x, sole_y, base_x = sole_pos[:, :, 0], sole_pos[:, :, 1], base_pos[:, 0:1]
        x = torch.cat([sole_x, capture[:, 0:1], base_x, base_x, sole_x, scan_x], dim=1)
        y = torch.cat([sole_y, capture[:, 1:2], base_pos[:, 1:2], yc, yc.expand(-1, 2), scan_y],
                      dim=1)
        heights, edge = self.queries.height_and_edge_xy(x, y, edge_cols=3)
        return TerrainProbe(base_ground=heights[:, 3], base_ref=heights[:, 4],
                            sole_ground=heights[:, 0:2], sole_ref=heights[:, 5:7],
                            sole_edge=edge[:, 0:2], capture_edge=edge[:, 2], capture_xy=capture,
                            scan=heights[:, 7:])

    def contract(self) -> dict:
        """What a deployment needs to run a policy of this task, JSON-serialisable: the joints
        in action order, default angles, action scale and clip, nominal PD gains, control and
        physics dt, command ranges, and each observation group's layout (names, slices,
        scales, noise, history length and order, mirror)."""
        figs = load_figures(self.cfg.robot)
        c = self.cfg
        return {
            "task": c.name,
            "robot": c.robot,
            "control_dt": self.dt,
            "physics_dt": c.sim.timestep,
            "substeps": c.sim.substeps,
            "actions": {
                "joints": list(self.action_joints),
                "scale": c.control.action_scale,
                "clip": c.control.action_clip,
                "target": "default_angle + scale * action",
            },
            "joints": [{"name": n, "default_angle": figs.joint(n).default_angle,
                        "kp": figs.joint(n).kp, "kd": figs.joint(n).kd,
                        "effort_limit": figs.joint(n).effort_limit}
                       for n in figs.motor_order],
            "observed_joints": list(getattr(self.observations, "observed_joints",
                                            self.obs_joints)),
            "commands": {"vx": list(c.commands.vx), "vy": list(c.commands.vy),
                         "yaw_rate": "clip(heading_gain * wrap(0 - yaw), +-max_yaw_rate)",
                         "heading_gain": c.commands.heading_gain,
                         "max_yaw_rate": c.commands.max_yaw_rate},
            "observations": self.observations.layouts(),
            "imu": self._imu_frames(),
            **contract_conventions(c),  # version, conventions (dbhl.runtime.contract)
            **({"clock": clock} if (clock := self._clock()) else {}),
        }

    def _imu_frames(self) -> dict:
        """Where the IMU is: the frames a deployment needs to turn the torso IMU's readings
        into the pelvis-frame quantities the policy observes (dbhl.runtime.observer)."""
        m = self.model
        torso = m.body(TORSO)
        joint = int(torso.jntadr[0])
        return {"body": TORSO, "site": "imu", "site_in_torso": m.site("imu").quat.tolist(),
                "torso_in_pelvis": torso.quat.tolist(), "waist_joint": m.joint(joint).name,
                "waist_axis": m.jnt_axis[joint].tolist()}

    def _clock(self) -> dict | None:
        """A gait clock the observations read (URG's), else None."""
        gait = getattr(self.observations, "gait", None)
        if gait is None:
            return None
        return {"period": gait.period, "right_offset": gait.right_offset,
                "time": "control steps since reset x control_dt"}

    # ------------------------------------------------------------------ training curriculum
    @property
    def command_ranges(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """(vx, vy) ranges new episodes draw from at the current curriculum level."""
        c, tc, s = self.cfg.commands, self.cfg.training_curriculum, self.curriculum.level
        return lerp_pair(tc.command_vx_start, c.vx, s), lerp_pair(tc.command_vy_start, c.vy, s)

    def _apply_curriculum(self) -> None:
        s, tc = self.curriculum.level, self.cfg.training_curriculum
        self.reward_weights = self.base_reward_weights.clone()
        self.reward_weights[self._penalty_cols] *= self.curriculum.penalty_factor()
        self.randomizer.set_strength(s if tc.randomization else 1.0)

    def restore_training_level(self, level: float) -> None:
        """Set the training curriculum's s (a resumed run's), held for one episode length."""
        if self.curriculum.cfg.enabled:
            self.curriculum.level = min(1.0, max(0.0, float(level)))
            self.curriculum.hold()
            self._apply_curriculum()

    def restore_levels(self, levels: torch.Tensor) -> None:
        """Set each world's curriculum level (a resumed run's); worlds move there on their
        next reset. A run with another number of worlds keeps its own levels."""
        if tuple(levels.shape) == tuple(self.env_levels.shape):
            rows = self.terrain.num_rows
            self.env_levels = levels.to(self.device, torch.long).clamp(0, rows - 1)

    @property
    def mean_terrain_level(self) -> float:
        return float(self.env_levels.float().mean())
