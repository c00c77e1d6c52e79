"""Observation terms, groups and the tensors that fill them (paper Sec. III-C, asymmetric AC).

A term (`ObsTerm`) is a small named spec: its per-step size, how it is scaled, the training noise
added to it, its clip, how many steps of history it keeps and how the mirror G acts on it. A group
(`ObsGroup`: "policy" for the actor, "critic") is an ordered tuple of terms; its `layout()` is the
machine-readable description written into the exported policy's contract.

Processing of one term, per step (Isaac Lab / mjlab order):

    raw (physical units) -> + uniform noise in [-noise, noise]  (training, noisy groups only)
                         -> clip to [lo, hi]                    (raw units)
                         -> * scale
                         -> history (oldest first)

So `noise` and `clip` are in the raw quantity's own units (rad, rad/s, m). legged_gym adds noise
after scaling, with a half-width of noise_scale * obs_scale; with the same numbers (q 0.01, q̇ 1.5,
ω 0.2, g 0.05) both orders give the same distribution.

Layout of a group: terms in order; a term with history H takes H * dim consecutive entries,
oldest step first: [x_{t-H+1}, ..., x_t] (per-term grouping, as the paper writes
s_prop = [q_{t-3:t}, q̇_{t-3:t}, ω_{t-3:t}, g_{t-3:t}, a_{t-4:t-1}]; "last action" at step t is
a_{t-1}). The actor's 279 = command (3, no history) + 4 x [q - q0 (21), q̇ (21), ω (3), g (3),
a_prev (21)].

Height field (critic): 17 x 11 points, 1.6 m along x by 1.0 m along y at 0.1 m, centred on the
base (x in [-0.8, 0.8], y in [-0.5, 0.5], legged_gym's grid), in the base's yaw frame, flattened
x-major (index ix * 11 + iy, x and y ascending). Value: base z - terrain z - 1.0 m (the nominal
standing height, so flat ground under a standing robot reads 0), clipped to [-1, 1]: without the
offset a walkway (1.0 below the base) and the pit (2.0) would clip to the same value.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import torch
from tensordict import TensorDict

from dbhl.errors import DbhlError, check_choice
from dbhl.robot.figures import load_figures
from dbhl.robot.mirror import MirrorMap, controlled_mirror_map
from dbhl.task.history import HistoryBuffer
from dbhl.task.math import quat_rotate_inverse, yaw_of
from dbhl.task.symmetry import MIRROR_KINDS, PAIR_INNER_KINDS, name_mirror, term_mirror

HISTORY_ORDER = "oldest_first"
HISTORY_GROUPING = "per_term"
GRID_ORDER = "x_major"

# Raw term names: the keys of the dict the task hands to ObservationManager.compute.
COMMAND = "command"  # [v_x, v_y, w_z] commanded, base yaw frame
JOINT_POS = "joint_pos"  # q - q_default, 21 controlled joints, action order
JOINT_VEL = "joint_vel"  # q̇, 21 controlled joints
BASE_ANG_VEL = "base_ang_vel"  # pelvis angular velocity, pelvis frame
PROJECTED_GRAVITY = "projected_gravity"  # unit gravity direction in the pelvis frame
LAST_ACTION = "last_action"  # the previous policy action (21), before action scaling
HEIGHT_SCAN = "height_scan"  # base z - terrain z - offset at the scan points


def _floats(v: float | Sequence[float], dim: int, what: str) -> float | tuple[float, ...]:
    if isinstance(v, (int, float)):
        return float(v)
    out = tuple(float(x) for x in v)
    if len(out) != dim:
        raise DbhlError(f"{what} has {len(out)} entries; allowed: 1 or dim={dim}")
    return out


def _per_entry(v: float | tuple[float, ...], dim: int) -> tuple[float, ...]:
    return (v,) * dim if isinstance(v, float) else v


def _jsonable(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


@dataclass(frozen=True)
class ObsTerm:
    """One observation term, per step of `dim` values.

    mirror: how G acts on it, one of `dbhl.task.symmetry.MIRROR_KINDS`.
    shape: `pair` terms (2, k) ([left block, right block]; default (2, dim // 2)); `heightfield`
        terms (nx, ny), x-major (required). Others: (dim,).
    inner: for `pair`, the mirror kind of each foot's block (e.g. "polar" for foot forces).
    perm, sign: for `custom`, mirrored[i] = sign[i] * x[perm[i]] (an involution).
    scale, noise: a float or one value per entry; noise is a uniform half-width in raw units.
    clip: (lo, hi) in raw units, after noise and before scale; None = no clip.
    history: steps kept (>= 1), laid out oldest first.
    """

    name: str
    dim: int
    mirror: str
    scale: float | tuple[float, ...] = 1.0
    noise: float | tuple[float, ...] = 0.0
    clip: tuple[float, float] | None = None
    history: int = 1
    shape: tuple[int, ...] | None = None
    inner: str = "scalar"
    perm: tuple[int, ...] | None = None
    sign: tuple[float, ...] | None = None
    description: str = ""

    def __post_init__(self) -> None:
        if not self.name or self.dim < 1 or self.history < 1:
            raise DbhlError(f"term {self.name!r}: dim={self.dim}, history={self.history}; "
                            "allowed: a name, dim >= 1, history >= 1")
        check_choice(f"mirror kind of term {self.name!r}", self.mirror, MIRROR_KINDS)
        set_ = object.__setattr__
        set_(self, "scale", _floats(self.scale, self.dim, f"term {self.name!r} scale"))
        set_(self, "noise", _floats(self.noise, self.dim, f"term {self.name!r} noise"))
        if min(_per_entry(self.noise, self.dim)) < 0:
            raise DbhlError(f"term {self.name!r}: noise half-widths must be >= 0")
        if self.clip is not None:
            lo, hi = (float(x) for x in self.clip)
            if not lo < hi:
                raise DbhlError(f"term {self.name!r}: clip {self.clip}; allowed: lo < hi")
            set_(self, "clip", (lo, hi))
        shape = self.shape
        if self.mirror == "pair":
            if shape is None and self.dim % 2 == 0:
                shape = (2, self.dim // 2)
            if shape is None or len(shape) != 2 or shape[0] != 2:
                raise DbhlError(f"pair term {self.name!r}: shape {shape}; allowed: (2, k)")
            check_choice(f"inner mirror kind of term {self.name!r}", self.inner,
                         PAIR_INNER_KINDS)
        elif self.mirror == "heightfield" and (shape is None or len(shape) != 2):
            raise DbhlError(f"heightfield term {self.name!r} needs shape (nx, ny)")
        shape = (self.dim,) if shape is None else tuple(int(s) for s in shape)
        n = 1
        for s in shape:
            n *= s
        if n != self.dim:
            raise DbhlError(f"term {self.name!r}: shape {shape} holds {n} values; "
                            f"allowed: dim={self.dim}")
        set_(self, "shape", shape)
        if self.mirror == "custom":
            if self.perm is None or self.sign is None:
                raise DbhlError(f"custom-mirror term {self.name!r} needs perm and sign")
            set_(self, "perm", tuple(int(i) for i in self.perm))
            set_(self, "sign", tuple(float(s) for s in self.sign))

    @property
    def size(self) -> int:
        """Entries it takes in its group: dim * history."""
        return self.dim * self.history


@dataclass(frozen=True)
class ObsGroup:
    """An ordered group of terms: one tensor (N, dim) of the policy's or the critic's input.

    noise: whether the manager adds the terms' noise to this group in training.
    joint_map: the mirror map of `joint` / `joint_swap` terms (default: the 21 controlled joints).
    """

    name: str
    terms: tuple[ObsTerm, ...]
    noise: bool = True
    joint_map: MirrorMap = field(default_factory=controlled_mirror_map, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "terms", tuple(self.terms))
        names = [t.name for t in self.terms]
        dup = sorted({n for n in names if names.count(n) > 1})
        if not self.terms or dup:
            raise DbhlError(f"group {self.name!r}: terms {names}; allowed: at least one, "
                            "unique names")
        for t in self.terms:  # the mirror must commute with scale and clip
            perm, sign = term_mirror(t, self.joint_map)
            for what, v in (("scale", t.scale), ("noise", t.noise)):
                v = _per_entry(v, t.dim)
                if any(v[perm[i]] != v[i] for i in range(t.dim)):
                    raise DbhlError(f"term {t.name!r}: its {what} differs between entries the "
                                    "mirror swaps")
            if t.clip is not None and -1.0 in sign and t.clip[0] != -t.clip[1]:
                raise DbhlError(f"term {t.name!r}: the mirror negates entries, so its clip must "
                                f"be symmetric; got {t.clip}")

    @property
    def dim(self) -> int:
        return sum(t.size for t in self.terms)

    def term(self, name: str) -> ObsTerm:
        for t in self.terms:
            if t.name == name:
                return t
        raise DbhlError(f"group {self.name!r} has no term {name!r}; "
                        f"allowed: {', '.join(t.name for t in self.terms)}")

    def slices(self) -> dict[str, slice]:
        """Term name -> its entries in the group tensor (all history steps)."""
        out, start = {}, 0
        for t in self.terms:
            out[t.name] = slice(start, start + t.size)
            start += t.size
        return out

    def layout(self) -> list[dict[str, Any]]:
        """JSON-serialisable description, one dict per term, in order.

        Keys: name, start, stop (stop - start = dim * history), dim (per step), shape, scale,
        noise, clip, history, history_order ("oldest_first"), mirror {kind, perm, sign} (per
        step: mirrored[i] = sign[i] * x[perm[i]]; for a pair also inner), description.
        """
        out, start = [], 0
        for t in self.terms:
            perm, sign = term_mirror(t, self.joint_map)
            mirror: dict[str, Any] = {"kind": t.mirror, "perm": list(perm), "sign": list(sign)}
            if t.mirror == "pair":
                mirror["inner"] = t.inner
            if t.mirror == "heightfield":
                mirror["grid_order"] = GRID_ORDER
            out.append({
                "name": t.name, "start": start, "stop": start + t.size, "dim": t.dim,
                "shape": list(t.shape), "scale": _jsonable(t.scale), "noise": _jsonable(t.noise),
                "clip": _jsonable(t.clip), "history": t.history, "history_order": HISTORY_ORDER,
                "mirror": mirror, "description": t.description,
            })
            start += t.size
        return out

    def contract(self) -> dict[str, Any]:
        """The group's entry in a policy contract: name, dim, grouping/order and the layout."""
        return {"name": self.name, "dim": self.dim, "history_grouping": HISTORY_GROUPING,
                "history_order": HISTORY_ORDER, "noise": self.noise, "terms": self.layout()}


# ---------------------------------------------------------------- default configs


@dataclass(frozen=True)
class HeightScanConfig:
    """The critic's height field: a grid around the base, in the base's yaw frame."""

    num_x: int = 17
    num_y: int = 11
    spacing: float = 0.1  # m
    offset: float = 1.0  # m, subtracted from base z - terrain z (nominal standing height)
    clip: tuple[float, float] = (-1.0, 1.0)  # m, after the offset
    scale: float = 1.0
    noise: float = 0.1  # m (legged_gym's); only used in a noisy group

    def __post_init__(self) -> None:
        if self.num_x < 1 or self.num_y < 1 or self.spacing <= 0:
            raise DbhlError(f"height scan {self.num_x} x {self.num_y} at {self.spacing} m; "
                            "allowed: >= 1 points each way, spacing > 0")

    @property
    def num_points(self) -> int:
        return self.num_x * self.num_y


@dataclass(frozen=True)
class ObservationConfig:
    """Scales and noise of the actor's terms (Unitree RL Gym / legged_gym values)."""

    history: int = 4
    command_scale: tuple[float, float, float] = (2.0, 2.0, 0.25)
    joint_pos_scale: float = 1.0
    joint_vel_scale: float = 0.05
    ang_vel_scale: float = 0.25
    gravity_scale: float = 1.0
    action_scale: float = 1.0
    joint_pos_noise: float = 0.01  # rad
    joint_vel_noise: float = 1.5  # rad/s
    ang_vel_noise: float = 0.2  # rad/s
    gravity_noise: float = 0.05
    action_noise: float = 0.0
    height_scan: HeightScanConfig = field(default_factory=HeightScanConfig)


def actor_terms(cfg: ObservationConfig | None = None) -> tuple[ObsTerm, ...]:
    """The actor's 279: command, then the 4-step histories of q - q0, q̇, ω, g, last action."""
    cfg = cfg or ObservationConfig()
    h = cfg.history
    return (
        ObsTerm(COMMAND, 3, "command", scale=cfg.command_scale,
                description="commanded [v_x, v_y, w_z] (m/s, m/s, rad/s)"),
        ObsTerm(JOINT_POS, 21, "joint", scale=cfg.joint_pos_scale, noise=cfg.joint_pos_noise,
                history=h, description="q - q_default of the controlled joints (rad)"),
        ObsTerm(JOINT_VEL, 21, "joint", scale=cfg.joint_vel_scale, noise=cfg.joint_vel_noise,
                history=h, description="joint velocities of the controlled joints (rad/s)"),
        ObsTerm(BASE_ANG_VEL, 3, "axial", scale=cfg.ang_vel_scale, noise=cfg.ang_vel_noise,
                history=h, description="pelvis angular velocity in the pelvis frame (rad/s)"),
        ObsTerm(PROJECTED_GRAVITY, 3, "polar", scale=cfg.gravity_scale, noise=cfg.gravity_noise,
                history=h, description="unit gravity direction in the pelvis frame"),
        ObsTerm(LAST_ACTION, 21, "joint", scale=cfg.action_scale, noise=cfg.action_noise,
                history=h, description="previous policy action (unscaled network output)"),
    )


def privileged_term(name: str, robot: str = "h1_2") -> ObsTerm:
    """The spec of a known privileged term (raw values, scale 1, no noise, no history).

    State: base_lin_vel (3, pelvis frame), base_height (1, pelvis z above the terrain),
    foot_contact (2, [left, right] in {0, 1}). Randomization (names and column order of
    dbhl.task.randomization's `privileged()` terms): kp_scale, kd_scale (21 each, action order),
    link_mass_ratio (22: the pelvis, then the child link of each controlled joint), load_mass,
    com_offset (3, pelvis frame), friction, delay, rfi_scale.
    """
    joints = load_figures(robot).controlled_joints
    if name == "link_mass_ratio":
        figs = load_figures(robot)
        links = ["pelvis"] + [next(lk.name for lk in figs.links
                                   if lk.joint is not None and lk.joint.name == j) for j in joints]
        perm, sign = name_mirror(links)
        return ObsTerm(name, len(links), "custom", perm=perm, sign=sign,
                       description="actual / nominal mass: " + ", ".join(links))
    specs: dict[str, tuple[int, str, str]] = {
        "base_lin_vel": (3, "polar", "pelvis linear velocity in the pelvis frame (m/s)"),
        "base_height": (1, "scalar", "pelvis height above the terrain (m)"),
        "foot_contact": (2, "pair", "[left, right] foot in contact (0/1)"),
        "kp_scale": (len(joints), "joint_swap", "kp factor per controlled joint"),
        "kd_scale": (len(joints), "joint_swap", "kd factor per controlled joint"),
        "load_mass": (1, "scalar", "payload on the torso (kg)"),
        "com_offset": (3, "polar", "pelvis centre-of-mass offset, pelvis frame (m)"),
        "friction": (1, "scalar", "sliding friction of the robot's geoms"),
        "delay": (1, "scalar", "action delay (s)"),
        "rfi_scale": (1, "scalar", "torque RFI scale"),
    }
    check_choice("privileged term", name, (*specs, "link_mass_ratio"))
    dim, mirror, description = specs[name]
    return ObsTerm(name, dim, mirror, description=description)


DEFAULT_PRIVILEGED = ("base_lin_vel", "base_height", "foot_contact", "kp_scale", "kd_scale",
                      "link_mass_ratio")


def default_privileged_terms(names: Sequence[str] = DEFAULT_PRIVILEGED) -> tuple[ObsTerm, ...]:
    """The paper's 70: base linear velocity 3, base height 1, foot contacts 2, kp and kd factors
    21 + 21, link mass ratios 22."""
    return tuple(privileged_term(n) for n in names)


def height_scan_term(cfg: HeightScanConfig | None = None) -> ObsTerm:
    cfg = cfg or HeightScanConfig()
    return ObsTerm(HEIGHT_SCAN, cfg.num_points, "heightfield", scale=cfg.scale, noise=cfg.noise,
                   clip=cfg.clip, shape=(cfg.num_x, cfg.num_y),
                   description=f"base z - terrain z - {cfg.offset} m on a {cfg.num_x} x "
                               f"{cfg.num_y} grid at {cfg.spacing} m, base yaw frame, x-major")


def critic_terms(privileged_terms: Sequence[ObsTerm] | None = None,
                 cfg: ObservationConfig | None = None) -> tuple[ObsTerm, ...]:
    """The actor's terms (the critic group is noise-free), the caller's privileged terms
    (None: `default_privileged_terms()`, the paper's 70), then the height field."""
    cfg = cfg or ObservationConfig()
    if privileged_terms is None:
        privileged_terms = default_privileged_terms()
    return (*actor_terms(cfg), *privileged_terms, height_scan_term(cfg.height_scan))


def actor_group(cfg: ObservationConfig | None = None) -> ObsGroup:
    return ObsGroup("policy", actor_terms(cfg), noise=True)


def critic_group(privileged_terms: Sequence[ObsTerm] | None = None,
                 cfg: ObservationConfig | None = None) -> ObsGroup:
    """The critic: 279 + privileged + 187 (536 with the default privileged terms)."""
    return ObsGroup("critic", critic_terms(privileged_terms, cfg), noise=False)


# ---------------------------------------------------------------- the manager


class ObservationManager:
    """Turns the current raw terms into group tensors: noise, clip, scale, history, concat.

    One `HistoryBuffer` per (group, term) with history > 1: the critic's noise-free copy of the
    actor's terms keeps its own history. `training` (default True) enables the noise of the
    groups that have `noise=True`; noise comes from the manager's own torch.Generator.
    """

    def __init__(self, groups: Sequence[ObsGroup] | Mapping[str, ObsGroup], num_envs: int,
                 device: str | torch.device = "cpu", dtype: torch.dtype = torch.float32,
                 seed: int = 0) -> None:
        groups = list(groups.values()) if isinstance(groups, Mapping) else list(groups)
        self.groups: dict[str, ObsGroup] = {g.name: g for g in groups}
        if len(self.groups) != len(groups):
            raise DbhlError("observation groups need unique names")
        self.num_envs, self.device, self.dtype = num_envs, torch.device(device), dtype
        self.training = True
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)
        self._consts: dict[str, dict[str, tuple[ObsTerm, torch.Tensor, torch.Tensor | None]]] = {}
        self._history: dict[str, dict[str, HistoryBuffer]] = {}
        for g in groups:
            consts, hist = {}, {}
            for t in g.terms:
                scale = torch.tensor(_per_entry(t.scale, t.dim), device=self.device, dtype=dtype)
                noise = None
                if g.noise and any(_per_entry(t.noise, t.dim)):
                    noise = torch.tensor(_per_entry(t.noise, t.dim), device=self.device,
                                         dtype=dtype)
                consts[t.name] = (t, scale, noise)
                if t.history > 1:
                    hist[t.name] = HistoryBuffer(num_envs, t.history, t.dim, self.device, dtype)
            self._consts[g.name], self._history[g.name] = consts, hist

    def train(self, mode: bool = True) -> ObservationManager:
        self.training = mode
        return self

    def eval(self) -> ObservationManager:
        return self.train(False)

    @property
    def dims(self) -> dict[str, int]:
        return {name: g.dim for name, g in self.groups.items()}

    def layouts(self) -> dict[str, list[dict[str, Any]]]:
        return {name: g.layout() for name, g in self.groups.items()}

    def process(self, group: str, term: str, raw: torch.Tensor) -> torch.Tensor:
        """One step of one term, without touching the history: noise (training, noisy group),
        clip, scale."""
        return self._process(*self._consts[group][term], raw)

    def _process(self, term: ObsTerm, scale: torch.Tensor, noise: torch.Tensor | None,
                 raw: torch.Tensor) -> torch.Tensor:
        if raw.shape != (self.num_envs, term.dim):
            raise DbhlError(f"raw term {term.name!r} has shape {tuple(raw.shape)}; "
                            f"allowed: ({self.num_envs}, {term.dim})")
        x = raw.to(device=self.device, dtype=self.dtype)
        if noise is not None and self.training:
            u = torch.rand(x.shape, generator=self.generator, device=self.device, dtype=self.dtype)
            x = x + (2.0 * u - 1.0) * noise
        if term.clip is not None:
            x = x.clamp(term.clip[0], term.clip[1])
        return x * scale

    def compute(self, raw: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Push the current step and return {group name: (num_envs, group dim)}.

        `raw` maps every term name of every group to its current (num_envs, dim) value. Call it
        once per control step (each call advances the histories).
        """
        missing = sorted({t.name for g in self.groups.values() for t in g.terms} - set(raw))
        if missing:
            raise DbhlError(f"raw observation terms missing: {', '.join(missing)}")
        out = {}
        for name, consts in self._consts.items():
            hist, parts = self._history[name], []
            for term, scale, noise in consts.values():
                x = self._process(term, scale, noise, raw[term.name])
                if term.name in hist:
                    hist[term.name].push(x)
                    x = hist[term.name].flat()
                parts.append(x)
            out[name] = torch.cat(parts, dim=-1)
        return out

    def reset(self, ids: torch.Tensor | None = None) -> None:
        """Forget the histories of some worlds (None = all; ids or a bool mask): the next
        `compute` fills their whole history with its value, so no step of a previous episode
        leaks into the new one."""
        for hist in self._history.values():
            for buf in hist.values():
                buf.reset(ids)

    def compute_tensordict(self, raw: Mapping[str, torch.Tensor]) -> TensorDict:
        return make_tensordict(self.compute(raw))


def make_tensordict(groups: Mapping[str, torch.Tensor]) -> TensorDict:
    """The observation TensorDict rsl-rl-lib expects: one entry per group, batch size [N]."""
    sizes = {v.shape[0] for v in groups.values()}
    if len(sizes) != 1:
        raise DbhlError(f"observation groups have different batch sizes {sorted(sizes)}")
    first = next(iter(groups.values()))
    return TensorDict(dict(groups), batch_size=[first.shape[0]], device=first.device)


# ---------------------------------------------------------------- frames and the height scan


def projected_gravity(quat: torch.Tensor) -> torch.Tensor:
    """The unit gravity direction (0, 0, -1) in the body frame of (..., 4) quaternions."""
    down = torch.zeros(quat.shape[:-1] + (3,), dtype=quat.dtype, device=quat.device)
    down[..., 2] = -1.0
    return quat_rotate_inverse(quat, down)


def height_scan_points(num_x: int = 17, num_y: int = 11, spacing: float = 0.1, *,
                       device: str | torch.device | None = None,
                       dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """(num_x * num_y, 2) scan points in the base's yaw frame, centred on the base, x-major
    (point ix * num_y + iy), x and y ascending; symmetric about y = 0, as the mirror needs."""
    xs = (torch.arange(num_x, device=device, dtype=dtype) - (num_x - 1) / 2) * spacing
    ys = (torch.arange(num_y, device=device, dtype=dtype) - (num_y - 1) / 2) * spacing
    gx, gy = torch.meshgrid(xs, ys, indexing="ij")
    return torch.stack((gx.reshape(-1), gy.reshape(-1)), dim=-1)


def height_scan_xy(points: torch.Tensor, base_pos: torch.Tensor,
                   base_quat: torch.Tensor) -> torch.Tensor:
    """World (x, y) of the scan points: (P, 2) yaw-frame points, (N, >=2) base positions and
    (N, 4) base quaternions (w, x, y, z) -> (N, P, 2). Only the base's yaw turns the grid."""
    return torch.stack(height_scan_coords(points, base_pos, base_quat), dim=-1)


def height_scan_coords(points: torch.Tensor, base_pos: torch.Tensor,
                       base_quat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """`height_scan_xy` as separate (N, P) world x and y (what the terrain queries take)."""
    yaw = yaw_of(base_quat)
    c, s = torch.cos(yaw)[:, None], torch.sin(yaw)[:, None]
    px, py = points[None, :, 0], points[None, :, 1]
    x = c * px - s * py + base_pos[:, None, 0]
    y = s * px + c * py + base_pos[:, None, 1]
    return x, y


def height_scan_values(base_z: torch.Tensor, terrain_z: torch.Tensor,
                       offset: float = HeightScanConfig.offset) -> torch.Tensor:
    """The raw height-scan term: base z (N,) - terrain z (N, P) - offset (clip comes later)."""
    return base_z[:, None] - terrain_z - offset

