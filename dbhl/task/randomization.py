"""Domain randomization (paper Table II): per-episode model samples, pushes, delay, RFI, noise.

Every row is a small named function plus a frozen config with an `enabled` switch. `Randomizer`
ties them together on a `SimBackend`: `reset(ids)` draws each enabled row's per-episode values for
those worlds, writes them into the per-world model fields relative to the nominal model stored at
construction (samples never compound), commits once, and keeps the values as (N, k) tensors that
`privileged()` hands to the critic. A row that is off never touches the model: all rows off is the
nominal model exactly. Everything is batched torch over worlds on the backend's device.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import ClassVar

import mujoco
import torch

from dbhl.errors import DbhlError, check_choice, check_range
from dbhl.robot.build import ROOT, TORSO
from dbhl.robot.figures import RobotFigures, load_figures
from dbhl.sim.backend import SimBackend, actuator_delay_value
from dbhl.task.math import quat_rotate_inverse

Range = tuple[float, float]


def check_pair(param: str, pair: Range, low: float = -math.inf, high: float = math.inf, *,
               low_open: bool = False) -> Range:
    """Return (lo, hi) if it is an ordered pair with both ends in [low, high], else DbhlError."""
    if len(pair) != 2:
        raise DbhlError(f"{param}={pair}; allowed: a pair (low, high)")
    lo, hi = (float(v) for v in pair)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise DbhlError(f"{param}={pair}; allowed: finite numbers")
    if lo > hi:
        raise DbhlError(f"{param}={pair} is reversed; allowed: low <= high")
    check_range(param, lo, low, high, low_open=low_open)
    check_range(param, hi, low, high, low_open=low_open)
    return lo, hi


# ---------------------------------------------------------------------------------------------
# Configs: one frozen dataclass per row of Table II
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PushConfig:
    """External push: a velocity kick at exponentially distributed intervals (Poisson process)."""

    enabled: bool = True
    interval_mean_s: float = 6.0  # ΔT ~ Exp with this mean
    lin_vel_xy: Range = (-0.6, 0.6)  # m/s added to the base's world x and y velocity
    ang_vel: Range = (-0.8, 0.8)  # rad/s added to the base's angular velocity, world x, y, z
    # m/s for world y alone when set (lin_vel_xy then draws x only): the sideways kicks are the
    # ones a narrow path does not forgive, so they can be trained apart from the forward ones
    lin_vel_y: Range | None = None

    def __post_init__(self) -> None:
        check_range("push.interval_mean_s", self.interval_mean_s, 0.0, 1e6, low_open=True)
        check_pair("push.lin_vel_xy", self.lin_vel_xy)
        check_pair("push.ang_vel", self.ang_vel)
        if self.lin_vel_y is not None:
            check_pair("push.lin_vel_y", self.lin_vel_y)


@dataclass(frozen=True)
class ActionDelayConfig:
    """Delay of the PD target, per world per episode, rounded to whole physics substeps."""

    enabled: bool = True
    delay_ms: Range = (4.0, 20.0)

    def __post_init__(self) -> None:
        check_pair("action_delay.delay_ms", self.delay_ms, 0.0, 1e4)


@dataclass(frozen=True)
class GainScaleConfig:
    """A factor on a default PD gain, drawn per world per joint (all 27 actuators)."""

    enabled: bool = True
    scale: Range = (0.8, 1.2)
    _param: ClassVar[str] = "gain.scale"

    def __post_init__(self) -> None:
        check_pair(self._param, self.scale, 0.0, 1e3, low_open=True)


@dataclass(frozen=True)
class KpScaleConfig(GainScaleConfig):
    """P gain × U(0.8, 1.2) of default."""

    _param: ClassVar[str] = "kp.scale"


@dataclass(frozen=True)
class KdScaleConfig(GainScaleConfig):
    """D gain × U(0.8, 1.2) of default."""

    _param: ClassVar[str] = "kd.scale"


@dataclass(frozen=True)
class FrictionConfig:
    """Sliding friction of every robot collision geom, one value per world."""

    enabled: bool = True
    friction: Range = (0.1, 2.0)

    def __post_init__(self) -> None:
        check_pair("friction.friction", self.friction, 0.0, 1e3)


@dataclass(frozen=True)
class LinkMassConfig:
    """A factor on each robot link's mass, per world per link."""

    enabled: bool = True
    scale: Range = (0.8, 1.2)
    # Scale the inertia tensor by the same factor: a uniformly denser/lighter link of the same
    # shape. Without it a heavier link would get an implausibly small radius of gyration.
    scale_inertia: bool = True

    def __post_init__(self) -> None:
        check_pair("link_mass.scale", self.scale, 0.0, 1e3, low_open=True)


@dataclass(frozen=True)
class LoadMassConfig:
    """A payload added to one body (point mass at its centre of mass), per world."""

    enabled: bool = True
    mass_kg: Range = (-1.0, 3.0)
    body: str = TORSO

    def __post_init__(self) -> None:
        check_pair("load_mass.mass_kg", self.mass_kg)


@dataclass(frozen=True)
class ComOffsetConfig:
    """Offset of the base's centre of mass (body_ipos, body frame), per world per axis."""

    enabled: bool = True
    x: Range = (-0.1, 0.1)
    y: Range = (-0.1, 0.1)
    z: Range = (-0.1, 0.1)  # set (0, 0) for an xy-only offset
    body: str = ROOT

    def __post_init__(self) -> None:
        for axis in "xyz":
            check_pair(f"com_offset.{axis}", getattr(self, axis))


@dataclass(frozen=True)
class TorqueRfiConfig:
    """Random force injection: Δτ ~ U(±step_fraction) × τ_rfi × effort limit, τ_rfi per episode."""

    enabled: bool = True
    episode_scale: Range = (0.5, 1.5)  # τ_rfi
    step_fraction: float = 0.1
    controlled_only: bool = False  # False: all 27 actuated hinges (every motor has the noise)

    def __post_init__(self) -> None:
        check_pair("torque_rfi.episode_scale", self.episode_scale, 0.0, 1e3)
        check_range("torque_rfi.step_fraction", self.step_fraction, 0.0, 1.0)


@dataclass(frozen=True)
class ActionNoiseConfig:
    """Multiplicative action noise a' = a (1 + σ ε), ε ~ N(0, I) (paper Eq. 9), training only."""

    enabled: bool = True
    sigma: float = 0.03

    def __post_init__(self) -> None:
        check_range("action_noise.sigma", self.sigma, 0.0, 10.0)


# the rows of Table II, as RandomizationConfig names them
ROWS: tuple[str, ...] = ("push", "action_delay", "kp", "kd", "friction", "link_mass", "load_mass",
                         "com_offset", "torque_rfi", "action_noise")

# What the critic sees by default: the paper's "randomized PD parameters and randomized link
# masses" (21 + 21 + 22 = 64); with linear velocity 3, base height 1 and foot contacts 2 that is
# the paper's 70-dim privileged vector.
DEFAULT_PRIVILEGED_TERMS = ("kp_scale", "kd_scale", "link_mass_ratio")
PRIVILEGED_TERMS = ("kp_scale", "kd_scale", "link_mass_ratio", "load_mass", "com_offset",
                    "friction", "delay", "rfi_scale")


@dataclass(frozen=True)
class RandomizationConfig:
    push: PushConfig = field(default_factory=PushConfig)
    action_delay: ActionDelayConfig = field(default_factory=ActionDelayConfig)
    kp: GainScaleConfig = field(default_factory=KpScaleConfig)
    kd: GainScaleConfig = field(default_factory=KdScaleConfig)
    friction: FrictionConfig = field(default_factory=FrictionConfig)
    link_mass: LinkMassConfig = field(default_factory=LinkMassConfig)
    load_mass: LoadMassConfig = field(default_factory=LoadMassConfig)
    com_offset: ComOffsetConfig = field(default_factory=ComOffsetConfig)
    torque_rfi: TorqueRfiConfig = field(default_factory=TorqueRfiConfig)
    action_noise: ActionNoiseConfig = field(default_factory=ActionNoiseConfig)
    privileged_terms: tuple[str, ...] = DEFAULT_PRIVILEGED_TERMS

    def __post_init__(self) -> None:
        for term in self.privileged_terms:
            check_choice("privileged term", term, PRIVILEGED_TERMS)
        if len(set(self.privileged_terms)) != len(self.privileged_terms):
            raise DbhlError(f"privileged_terms={self.privileged_terms} lists a term twice; "
                            "allowed: each term at most once")

    @classmethod
    def off(cls) -> RandomizationConfig:
        """Every row disabled: the nominal model, no pushes, no delay, no RFI, no noise."""
        c = cls()
        return replace(c, **{name: replace(getattr(c, name), enabled=False) for name in ROWS})


# ---------------------------------------------------------------------------------------------
# Row functions (pure, batched)
# ---------------------------------------------------------------------------------------------


def uniform(lo_hi: Range, shape: tuple[int, ...], *, generator: torch.Generator | None,
            device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    lo, hi = lo_hi
    u = torch.rand(shape, generator=generator, device=device, dtype=dtype)
    return lo + (hi - lo) * u


def sample_push_intervals(n: int, mean_s: float, *, generator: torch.Generator | None,
                          device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    """(n,) waiting times ~ Exp(mean mean_s)."""
    return torch.empty(n, device=device, dtype=dtype).exponential_(1.0 / mean_s,
                                                                   generator=generator)


def delay_substeps(delay_s: torch.Tensor, dt: float) -> torch.Tensor:
    """Delay in whole physics substeps: nearest, halves up, n = floor(delay / dt + 1/2).

    Nearest keeps the mean delay (ceil would add dt/2 on average). At dt 0.005 s U(4, 20) ms gives
    1 (4-7.5 ms), 2 (7.5-12.5), 3 (12.5-17.5), 4 (17.5-20) substeps.
    """
    # 1e-9 so that a delay meant to sit on a half step (7.5 ms / 5 ms) rounds up despite float
    return torch.floor(delay_s / dt + 0.5 + 1e-9).to(torch.long)


def delayed_target(previous: torch.Tensor, current: torch.Tensor, delay: torch.Tensor,
                   substep: int) -> torch.Tensor:
    """PD target at substep k (0-based) of a control step: the previous target while k < delay.

    previous, current: (N, nu) targets of the last and this control step; delay: (N, 1) substeps.
    """
    return torch.where(substep < delay, previous, current)


def multiplicative_action_noise(actions: torch.Tensor, sigma: float, *,
                                generator: torch.Generator | None = None) -> torch.Tensor:
    """a' = a (1 + σ ε), ε ~ N(0, I): noise proportional to the action (paper Eq. 9)."""
    if sigma < 0.0:
        raise DbhlError(f"sigma={sigma} is out of range; allowed: [0, inf)")
    eps = torch.randn(actions.shape, generator=generator, device=actions.device,
                      dtype=actions.dtype)
    return actions * (1.0 + sigma * eps)


def rfi_torques(rfi_scale: torch.Tensor, effort_limit: torch.Tensor, step_fraction: float, *,
                generator: torch.Generator | None) -> torch.Tensor:
    """(N, J) torques Δτ ~ U(±step_fraction) × τ_rfi (N, 1) × effort limit (J,)."""
    n, j = rfi_scale.shape[0], effort_limit.shape[0]
    u = torch.rand((n, j), generator=generator, device=rfi_scale.device, dtype=rfi_scale.dtype)
    return (2.0 * u - 1.0) * step_fraction * rfi_scale * effort_limit


def _as_ids(ids: torch.Tensor | None, n: int, device: torch.device) -> torch.Tensor:
    if ids is None:
        return torch.arange(n, device=device)
    ids = torch.as_tensor(ids, device=device)
    if ids.dtype == torch.bool:
        return ids.nonzero().squeeze(1)
    return ids.to(torch.long).reshape(-1)


# ---------------------------------------------------------------------------------------------
# Pushes
# ---------------------------------------------------------------------------------------------


class PushScheduler:
    """Per-world next-push times; `step(dt)` kicks the base of the worlds whose time has come.

    The waiting times form a Poisson process in sim time: a world's next time is its last
    *scheduled* time plus a new Exp draw (not the step it was applied at), so quantizing to the
    control step does not bias the mean interval. Δv_xy is added to the free joint's world linear
    velocity; Δω is drawn in the world frame (as Isaac Gym's root state) and rotated into the base
    frame, where MuJoCo's free joint keeps its angular velocity.
    """

    def __init__(self, backend: SimBackend, cfg: PushConfig, *, device: torch.device | None = None,
                 generator: torch.Generator | None = None) -> None:
        self.backend, self.cfg = backend, cfg
        self.device = torch.device(device) if device is not None else backend.device
        self.generator = generator
        # draws in float32 whatever the backend's precision: the same seed gives the same
        # worlds on mujoco.batch (float64) and MuJoCo Warp (float32)
        self.dtype = torch.float32
        model = backend.model
        root = model.body(ROOT).id
        jnt = int(model.body_jntadr[root])
        if jnt < 0 or model.jnt_type[jnt] != mujoco.mjtJoint.mjJNT_FREE:
            raise DbhlError(f"body {ROOT!r} has no free joint; pushes need a floating base")
        self._qadr, self._vadr = int(model.jnt_qposadr[jnt]), int(model.jnt_dofadr[jnt])
        n = backend.num_worlds
        self.time_left = self._draw(n)  # (N,) s until each world's next push
        self.last_push = torch.zeros(n, 6, device=self.device, dtype=self.dtype)  # dv xyz, dω xyz
        self.count = torch.zeros(n, device=self.device, dtype=torch.long)
        # s since each world's last kick this episode (inf before the first): stand_still's grace
        self.since_push = torch.full((n,), math.inf, device=self.device, dtype=self.dtype)
        self.strength = 1.0  # factor on the kick's ranges (the training curriculum's)
        # a per-world factor on top (the terrain curriculum's push ramp, dbhl.task.env)
        self.world_scale = torch.ones(n, device=self.device, dtype=self.dtype)

    def _draw(self, n: int) -> torch.Tensor:
        return sample_push_intervals(n, self.cfg.interval_mean_s, generator=self.generator,
                                     device=self.device, dtype=self.dtype)

    def reset(self, ids: torch.Tensor | None = None) -> None:
        ids = _as_ids(ids, self.backend.num_worlds, self.device)
        self.time_left[ids] = self._draw(ids.numel())
        self.last_push[ids] = 0.0
        self.since_push[ids] = math.inf

    def step(self, dt: float) -> torch.Tensor:
        """Advance by dt; push the worlds that are due and return their ids."""
        if not self.cfg.enabled:
            return torch.zeros(0, device=self.device, dtype=torch.long)
        self.time_left -= dt
        self.since_push += dt
        ids = (self.time_left <= 0.0).nonzero().squeeze(1)
        if ids.numel() == 0:
            return ids
        self.push(ids)
        self.time_left[ids] += self._draw(ids.numel())
        return ids

    def set_world_scale(self, ids: torch.Tensor, scale: torch.Tensor) -> None:
        """The per-world factor on the kicks of worlds `ids` (the terrain curriculum's ramp)."""
        self.world_scale[_as_ids(ids, self.backend.num_worlds, self.device)] = \
            scale.to(self.device, self.dtype)

    def push(self, ids: torch.Tensor) -> None:
        """Kick worlds `ids` now with a fresh draw (also for scripted pushes in evaluation)."""
        n, kw = ids.numel(), {"generator": self.generator, "device": self.device,
                              "dtype": self.dtype}
        dv = torch.zeros(n, 3, device=self.device, dtype=self.dtype)
        scale = self.strength * self.world_scale[ids].unsqueeze(1)
        dv[:, :2] = scale * uniform(self.cfg.lin_vel_xy, (n, 2), **kw)
        dw = scale * uniform(self.cfg.ang_vel, (n, 3), **kw)
        if self.cfg.lin_vel_y is not None:  # drawn after the rest: a run without it is unchanged
            dv[:, 1:2] = scale * uniform(self.cfg.lin_vel_y, (n, 1), **kw)
        qpos, qvel, v = self.backend.qpos, self.backend.qvel, self._vadr
        rows = ids.to(qvel.device)
        quat = qpos[rows, self._qadr + 3 : self._qadr + 7].to(self.device, self.dtype)
        kick = torch.cat([dv, quat_rotate_inverse(quat, dw)], dim=1)
        qvel[rows, v : v + 6] += kick.to(qvel.device, qvel.dtype)
        self.last_push[ids] = torch.cat([dv, dw], dim=1)
        self.since_push[ids] = 0.0
        self.count[ids] += 1


# ---------------------------------------------------------------------------------------------
# The randomizer
# ---------------------------------------------------------------------------------------------


class Randomizer:
    """Per-episode domain randomization of a backend's worlds, and the values the critic sees.

    Call `reset(ids)` before `backend.reset(ids, ...)` so that the reset's forward pass already
    uses the new model; call `step_pushes(control_dt)` once per control step, `apply_torque_rfi()`
    once per physics substep, `delayed_target` per substep, `perturb_action` on training actions.
    `decimation`, when given, checks that the longest delay fits in one control step.
    """

    def __init__(self, backend: SimBackend, cfg: RandomizationConfig | None = None,
                 figures: RobotFigures | None = None, *, device: torch.device | str | None = None,
                 seed: int | None = None, generator: torch.Generator | None = None,
                 decimation: int | None = None) -> None:
        self.backend = backend
        self.cfg = cfg = cfg or RandomizationConfig()
        self.figures = figures = figures or load_figures()
        self.device = torch.device(device) if device is not None else backend.device
        # draws in float32 whatever the backend's precision: the same seed gives the same
        # worlds on mujoco.batch (float64) and MuJoCo Warp (float32)
        self.dtype = torch.float32
        if generator is None:
            generator = torch.Generator(device=self.device)
            generator.manual_seed(0 if seed is None else int(seed))
        self.generator = generator
        self.n = n = backend.num_worlds
        model = backend.model
        self.dt = float(model.opt.timestep)
        self._index(model, figures)
        self._store_nominal(model)
        self._check_against_model(decimation)

        z = {"device": self.device, "dtype": self.dtype}
        na = len(self._act)
        self.kp_scale_all = torch.ones(n, na, **z)  # motor order, all 27 actuators
        self.kd_scale_all = torch.ones(n, na, **z)
        self.mass_scale = torch.ones(n, len(self._bodies), **z)  # every robot body, body order
        self.load_mass = torch.zeros(n, 1, **z)
        self.com_offset = torch.zeros(n, 3, **z)
        self.friction = self._nom_friction.expand(n, 1).clone()
        self.delay = torch.zeros(n, 1, device=self.device, dtype=torch.long)  # substeps
        self.rfi_scale = torch.zeros(n, 1, **z)  # zero while the row is off: no injection
        self.pushes = PushScheduler(backend, cfg.push, device=self.device, generator=generator)
        self.strength = 1.0
        # each world's factor on the rows other than the pushes (the level ramp,
        # curriculum.rows_full_level); None until set: every draw is then the configured one
        self.world_scale: torch.Tensor | None = None
        self._refresh_total_mass()

    def set_strength(self, s: float) -> None:
        """Scale the hard rows (pushes, payload, CoM offset, friction, torque RFI) toward their
        nominal values: s = 1 is the configured Table II range, s = 0 the nominal model. Applies
        from the next draw (a world's next reset, the next push)."""
        check_range("randomization strength", s, 0.0, 1.0)
        self.strength = self.pushes.strength = float(s)

    def set_world_scale(self, ids: torch.Tensor, scale: torch.Tensor) -> None:
        """Scale every row but the pushes of worlds `ids` toward the nominal model by `scale`
        (n,) in [0, 1], on top of the strength s; applies from their next reset."""
        if self.world_scale is None:
            self.world_scale = torch.ones(self.n, 1, device=self.device, dtype=self.dtype)
        self.world_scale[_as_ids(ids, self.n, self.device), 0] = scale.to(self.device,
                                                                          self.dtype)

    def _toward_nominal(self, lo_hi: Range, nominal: float) -> Range:
        s = self.strength
        return (nominal + s * (lo_hi[0] - nominal), nominal + s * (lo_hi[1] - nominal))

    # ---- indices and nominal values ----
    def _index(self, model: mujoco.MjModel, figs: RobotFigures) -> None:
        def body_id(name: str) -> int:
            i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
            if i < 0:
                raise DbhlError(f"unknown body {name!r} in the model")
            return i

        def joint_id(name: str) -> int:
            i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if i < 0:
                raise DbhlError(f"unknown joint {name!r} in the model")
            return i

        dev = self.device
        bodies = [body_id(link.name) for link in figs.links]
        self._bodies = torch.tensor(bodies, device=dev)
        self.body_names = [link.name for link in figs.links]
        # actuators in the model's order; the joint each drives
        act_joint = [int(model.actuator_trnid[a, 0]) for a in range(model.nu)]
        self._act = torch.arange(model.nu, device=dev)
        controlled = [act_joint.index(joint_id(j)) for j in figs.controlled_joints]
        self._controlled_act = torch.tensor(controlled, device=dev)
        self.controlled_joints = list(figs.controlled_joints)
        self._act_dofs = torch.tensor([int(model.jnt_dofadr[j]) for j in act_joint], device=dev)
        # links whose mass the critic sees: the base and the child link of each controlled joint
        ratio_bodies = [body_id(ROOT)] + [int(model.jnt_bodyid[joint_id(j)])
                                          for j in figs.controlled_joints]
        self._ratio_cols = torch.tensor([bodies.index(b) for b in ratio_bodies], device=dev)
        self.ratio_body_names = [model.body(b).name for b in ratio_bodies]
        self._load_col = bodies.index(body_id(self.cfg.load_mass.body))
        self._com_body = body_id(self.cfg.com_offset.body)
        # robot collision geoms (visual geoms have contype 0 and never touch anything)
        robot = set(bodies)
        geoms = [g for g in range(model.ngeom)
                 if int(model.geom_bodyid[g]) in robot and
                 (model.geom_contype[g] or model.geom_conaffinity[g])]
        if not geoms:
            raise DbhlError("the robot has no collision geoms to randomize the friction of")
        self._geoms = torch.tensor(geoms, device=dev)

    def _store_nominal(self, model: mujoco.MjModel) -> None:
        def t(x) -> torch.Tensor:
            return torch.as_tensor(x, device=self.device, dtype=self.dtype).clone()

        b, a, g = self._bodies.cpu(), self._act.cpu(), self._geoms.cpu()
        self._nom_mass = t(model.body_mass[b])  # (nb,)
        self._nom_inertia = t(model.body_inertia[b])  # (nb, 3)
        self._nom_com = t(model.body_ipos[self._com_body])  # (3,)
        self._nom_kp = t(model.actuator_gainprm[a, 0])  # (nu,)
        self._nom_kv = t(-model.actuator_biasprm[a, 2])
        fr = model.geom_friction[g, 0]
        if (fr != fr[0]).any():
            raise DbhlError("robot collision geoms have different nominal frictions; the friction "
                            "row needs one nominal value")
        self._nom_friction = t(fr[:1]).reshape(1, 1)
        lim = model.actuator_forcerange[a]
        self.effort_limit = t(abs(lim).max(axis=1))  # (nu,) N·m, motor order

    def _check_against_model(self, decimation: int | None) -> None:
        cfg = self.cfg
        lo = float(self._nom_mass[self._load_col]) * (
            cfg.link_mass.scale[0] if cfg.link_mass.enabled else 1.0)
        if cfg.load_mass.enabled and lo + cfg.load_mass.mass_kg[0] <= 0.0:
            raise DbhlError(f"load_mass.mass_kg={cfg.load_mass.mass_kg} can make "
                            f"{cfg.load_mass.body} massless; allowed: low > {-lo:.3f} kg")
        if not cfg.action_delay.enabled:
            return
        delay_ms = cfg.action_delay.delay_ms
        longest = int(delay_substeps(torch.tensor(delay_ms[1] / 1e3), self.dt))
        if decimation is not None and longest > decimation:
            raise DbhlError(f"action_delay.delay_ms={delay_ms} reaches {longest} substeps; "
                            f"allowed: at most decimation={decimation}")
        room = int(self.backend.model.actuator_history[:, 0].min()) - 2
        if longest > room:
            raise DbhlError(f"action_delay.delay_ms={delay_ms} needs {longest} substeps of "
                            f"actuator history; allowed: at most {room} "
                            "(RobotModelConfig.delay_samples - 2)")

    # ---- per-episode sampling ----
    def reset(self, ids: torch.Tensor | None = None) -> None:
        """Draw every enabled row's per-episode values for worlds `ids` and write the model."""
        ids = _as_ids(ids, self.n, self.device)
        k = ids.numel()
        if k == 0:
            return
        cfg, kw = self.cfg, {"generator": self.generator, "device": self.device,
                             "dtype": self.dtype}
        w = None if self.world_scale is None else self.world_scale[ids]

        def ramp(values: torch.Tensor, nominal: float) -> torch.Tensor:  # the level ramp
            return values if w is None else nominal + w * (values - nominal)

        if cfg.kp.enabled:
            self.kp_scale_all[ids] = ramp(uniform(cfg.kp.scale, (k, len(self._act)), **kw), 1.0)
        if cfg.kd.enabled:
            self.kd_scale_all[ids] = ramp(uniform(cfg.kd.scale, (k, len(self._act)), **kw), 1.0)
        if cfg.link_mass.enabled:
            self.mass_scale[ids] = ramp(uniform(cfg.link_mass.scale, (k, len(self._bodies)),
                                                **kw), 1.0)
        if cfg.load_mass.enabled:
            self.load_mass[ids] = ramp(uniform(self._toward_nominal(cfg.load_mass.mass_kg, 0.0),
                                               (k, 1), **kw), 0.0)
        if cfg.com_offset.enabled:
            c = cfg.com_offset
            self.com_offset[ids] = ramp(torch.cat([uniform(self._toward_nominal(r, 0.0), (k, 1),
                                                           **kw) for r in (c.x, c.y, c.z)],
                                                  dim=1), 0.0)
        if cfg.friction.enabled:
            nominal = float(self._nom_friction)
            self.friction[ids] = ramp(uniform(self._toward_nominal(cfg.friction.friction,
                                                                   nominal), (k, 1), **kw),
                                      nominal)
        if cfg.action_delay.enabled:
            delay_s = uniform(tuple(v / 1e3 for v in cfg.action_delay.delay_ms), (k, 1), **kw)
            self.delay[ids] = delay_substeps(ramp(delay_s, 0.0), self.dt)
        if cfg.torque_rfi.enabled:
            self.rfi_scale[ids] = ramp(self.strength * uniform(cfg.torque_rfi.episode_scale,
                                                               (k, 1), **kw), 0.0)
        if cfg.push.enabled:
            self.pushes.reset(ids)
        self._write_model(ids)
        self._refresh_total_mass()

    def _write_model(self, ids: torch.Tensor) -> None:
        cfg, be = self.cfg, self.backend
        written = False
        be_ids = ids.to(be.device)
        rows = be_ids[:, None]

        def put(field: torch.Tensor, cols: torch.Tensor, value: torch.Tensor, *rest) -> None:
            field[(rows, cols.to(be.device)[None, :], *rest)] = value.to(be.device, field.dtype)

        if cfg.kp.enabled or cfg.kd.enabled:
            gain, bias = be.model_field("actuator_gainprm"), be.model_field("actuator_biasprm")
            kp = self._nom_kp * self.kp_scale_all[ids]
            kv = self._nom_kv * self.kd_scale_all[ids]
            put(gain, self._act, kp, 0)  # position actuator: force = kp (ctrl - q) - kv qdot
            put(bias, self._act, -kp, 1)
            put(bias, self._act, -kv, 2)
            written = True
        if cfg.link_mass.enabled or cfg.load_mass.enabled:
            mass = self._nom_mass * self.mass_scale[ids]
            mass[:, self._load_col] += self.load_mass[ids, 0]
            put(be.model_field("body_mass"), self._bodies, mass)
            if cfg.link_mass.enabled and cfg.link_mass.scale_inertia:
                # the load is a point mass at the body's COM: it adds no inertia about it
                inertia = self._nom_inertia * self.mass_scale[ids][:, :, None]
                put(be.model_field("body_inertia"), self._bodies, inertia)
            written = True
        if cfg.com_offset.enabled:
            ipos = be.model_field("body_ipos")
            ipos[be_ids, self._com_body] = (self._nom_com + self.com_offset[ids]).to(be.device,
                                                                                 ipos.dtype)
            written = True
        if cfg.action_delay.enabled:  # MuJoCo's own actuator delay, per world, whole substeps
            delay = actuator_delay_value(self.delay[ids], self.dt).expand(-1, len(self._act))
            put(be.model_field("actuator_delay"), self._act, delay)
        if cfg.friction.enabled:
            value = self.friction[ids].expand(-1, len(self._geoms))
            put(be.model_field("geom_friction"), self._geoms, value, 0)  # sliding only
            written = True
        if written:
            be.commit_model_fields(be_ids)

    def switch_off(self, rows: tuple[str, ...] | list[str]) -> None:
        """Turn the named rows (`ROWS`) off in every world now, for a what-if such as an
        episode census: their values go back to the nominal model's, which is written to the
        backend, and no later reset, step or action draws them again. The other rows keep
        what they drew."""
        for row in rows:
            check_choice("randomization row", row, ROWS)
        if not rows:  # nothing to write: the census without --randomization-off
            return
        nominal = {"kp": (self.kp_scale_all, 1.0), "kd": (self.kd_scale_all, 1.0),
                   "link_mass": (self.mass_scale, 1.0), "load_mass": (self.load_mass, 0.0),
                   "com_offset": (self.com_offset, 0.0), "action_delay": (self.delay, 0),
                   "torque_rfi": (self.rfi_scale, 0.0)}
        for row in rows:
            if row in nominal:
                buf, value = nominal[row]
                buf.fill_(value)
        if "friction" in rows:
            self.friction[:] = self._nom_friction
        self._write_model(_as_ids(None, self.n, self.device))  # while the rows are still on
        self.cfg = replace(self.cfg, **{row: replace(getattr(self.cfg, row), enabled=False)
                                        for row in rows})
        if "push" in rows:
            self.pushes.cfg = replace(self.pushes.cfg, enabled=False)
        if "torque_rfi" in rows:  # the last substep's injection would otherwise stay applied
            qfrc = self.backend.qfrc_applied
            qfrc[:, self._act_dofs.to(qfrc.device)] = 0.0
        self._refresh_total_mass()

    # ---- per-step rows ----
    def step_pushes(self, dt: float) -> torch.Tensor:
        """Advance the push clocks by dt (the control step); returns the ids pushed."""
        return self.pushes.step(dt)

    def apply_torque_rfi(self) -> None:
        """Write a fresh RFI draw into qfrc_applied of the actuated hinges (call per substep).

        It overwrites those dofs' qfrc_applied: nothing else in the task writes them.
        """
        cfg = self.cfg.torque_rfi
        if not cfg.enabled:
            return
        cols = self._controlled_act if cfg.controlled_only else self._act
        tau = rfi_torques(self.rfi_scale, self.effort_limit[cols], cfg.step_fraction,
                          generator=self.generator)
        qfrc = self.backend.qfrc_applied
        qfrc[:, self._act_dofs[cols].to(qfrc.device)] = tau.to(qfrc.device, qfrc.dtype)

    def delayed_target(self, previous: torch.Tensor, current: torch.Tensor,
                       substep: int) -> torch.Tensor:
        """PD target for substep k of this control step, with each world's sampled delay."""
        delay = self.delay.to(current.device)
        return delayed_target(previous, current, delay, substep)

    def perturb_action(self, actions: torch.Tensor) -> torch.Tensor:
        """Training actions with multiplicative noise; unchanged when the row is off."""
        if not self.cfg.action_noise.enabled:
            return actions
        return multiplicative_action_noise(actions, self.cfg.action_noise.sigma,
                                           generator=self.generator)

    # ---- what the critic sees ----
    @property
    def kp_scale(self) -> torch.Tensor:
        """(N, 21) kp factors of the controlled joints, in action order."""
        return self.kp_scale_all[:, self._controlled_act]

    @property
    def kd_scale(self) -> torch.Tensor:
        return self.kd_scale_all[:, self._controlled_act]

    @property
    def link_mass_ratio(self) -> torch.Tensor:
        """(N, 22) actual / nominal mass of the base and the 21 controlled joints' links.

        The load is included (the torso's ratio is (scale m + load) / m): the critic sees the
        mass the physics uses.
        """
        ratio = self.mass_scale.clone()
        ratio[:, self._load_col] += self.load_mass[:, 0] / self._nom_mass[self._load_col]
        return ratio[:, self._ratio_cols]

    @property
    def total_mass(self) -> torch.Tensor:
        """(N,) the robot's total mass per world (links x scale + load), for momenta and ZMP.

        Cached: the env reads it every step, the masses change only in `reset`, which refreshes
        it (the only writer of `mass_scale` and `load_mass`). Do not modify it in place.
        """
        return self._total_mass

    def _refresh_total_mass(self) -> None:
        # every world, not just the reset ones: the same numbers as a fresh product
        self._total_mass = self.mass_scale @ self._nom_mass + self.load_mass[:, 0]

    @property
    def delay_s(self) -> torch.Tensor:
        """(N, 1) applied delay in seconds (whole substeps)."""
        return self.delay.to(self.dtype) * self.dt

    def _term(self, name: str) -> tuple[torch.Tensor, list[str]]:
        joints, axes = self.controlled_joints, ("x", "y", "z")
        return {
            "kp_scale": lambda: (self.kp_scale, [f"kp_scale/{j}" for j in joints]),
            "kd_scale": lambda: (self.kd_scale, [f"kd_scale/{j}" for j in joints]),
            "link_mass_ratio": lambda: (self.link_mass_ratio,
                                        [f"link_mass_ratio/{b}" for b in self.ratio_body_names]),
            "load_mass": lambda: (self.load_mass, ["load_mass"]),
            "com_offset": lambda: (self.com_offset, [f"com_offset/{a}" for a in axes]),
            "friction": lambda: (self.friction, ["friction"]),
            "delay": lambda: (self.delay_s, ["delay"]),
            "rfi_scale": lambda: (self.rfi_scale, ["rfi_scale"]),
        }[name]()

    def privileged(self, dtype: torch.dtype | None = None) -> torch.Tensor:
        """(N, D) the configured terms, concatenated in `cfg.privileged_terms` order."""
        out = torch.cat([self._term(t)[0] for t in self.cfg.privileged_terms], dim=1)
        return out if dtype is None else out.to(dtype)

    def privileged_names(self) -> list[str]:
        """One name per column of `privileged()`."""
        return [n for t in self.cfg.privileged_terms for n in self._term(t)[1]]

    @property
    def privileged_dim(self) -> int:
        return len(self.privileged_names())
