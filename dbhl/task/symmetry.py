"""The mirror G across the robot's x–z plane, on observations and actions (paper Eq. 12).

G reflects y -> -y. What that does to a quantity depends on its kind (`MIRROR_KINDS`):

- `joint`: angles / velocities / actions of the 21 controlled joints, action order: swap
  left/right, negate roll and yaw joints (`MirrorMap`).
- `joint_swap`: positive per-joint parameters (PD gains, limits): swap left/right only.
- `polar`: linear 3-vectors (velocity, projected gravity, positions, forces), or stacks of
  them: negate y.
- `axial`: angular 3-vectors (angular velocity, angular momentum, torques), or stacks of them:
  negate x and z.
- `command`: [v_x, v_y, w_z] -> [v_x, -v_y, -w_z].
- `scalar`: mirror-invariant values (heights, norms, the trunk's mass): unchanged.
- `signed`: pseudo-scalars (a yaw angle, a lateral offset): negated.
- `pair`: per-foot blocks, shape (2, k) = [left, right]: blocks swapped, each block mirrored by
  the term's `inner` kind (e.g. `polar` for foot forces).
- `heightfield`: a grid of shape (nx, ny), x-major (entry ix * ny + iy, y ascending), symmetric
  about y = 0: flipped along y.
- `custom`: the term's own `perm` and `sign` (see `name_mirror` for per-link values).

Every kind is a signed permutation of the entries, `mirrored[i] = sign[i] * x[perm[i]]`. A group of
terms becomes one permutation + one sign vector over the whole observation (each history step
mirrored the same way), so applying G is one gather and one multiply (`ObsMirror`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from functools import lru_cache
from typing import Any, Protocol

import torch
from tensordict import TensorDict

from dbhl.errors import DbhlError, check_choice
from dbhl.robot.mirror import MirrorMap, controlled_mirror_map

MIRROR_KINDS: tuple[str, ...] = ("joint", "joint_swap", "polar", "axial", "command", "scalar",
                                 "signed", "pair", "heightfield", "custom")
PAIR_INNER_KINDS: tuple[str, ...] = ("scalar", "signed", "polar", "axial", "command")

SignedPerm = tuple[tuple[int, ...], tuple[float, ...]]


class LaidOutGroup(Protocol):
    """What the mirror reads of an observation group (a `dbhl.task.observations.ObsGroup`):
    its layout. Groups are hashable, so their mirrors are cached."""

    def layout(self) -> list[dict[str, Any]]: ...


def _vector3(dim: int, sign3: tuple[float, float, float], kind: str) -> SignedPerm:
    if dim % 3:
        raise DbhlError(f"a {kind!r} term has dim {dim}; allowed: a multiple of 3")
    return tuple(range(dim)), sign3 * (dim // 3)


def basic_mirror(kind: str, dim: int) -> SignedPerm:
    """Signed permutation of a term kind that needs no extra data (not joint/pair/grid/custom)."""
    if kind == "polar":
        return _vector3(dim, (1.0, -1.0, 1.0), kind)
    if kind == "axial":
        return _vector3(dim, (-1.0, 1.0, -1.0), kind)
    if kind == "command":
        if dim != 3:
            raise DbhlError(f"a 'command' term has dim {dim}; allowed: 3 ([vx, vy, wz])")
        return (0, 1, 2), (1.0, -1.0, -1.0)
    if kind == "scalar":
        return tuple(range(dim)), (1.0,) * dim
    if kind == "signed":
        return tuple(range(dim)), (-1.0,) * dim
    raise DbhlError(f"mirror kind {kind!r} needs more than a dim; allowed here: "
                    "polar, axial, command, scalar, signed")


def pair_mirror(block: int, inner: str = "scalar") -> SignedPerm:
    """[left block, right block] -> [G right block, G left block], blocks of `block` values."""
    check_choice("pair inner mirror kind", inner, PAIR_INNER_KINDS)
    p, s = basic_mirror(inner, block)
    perm = tuple(block + i for i in p) + tuple(p)
    return perm, s + s


def heightfield_mirror(nx: int, ny: int) -> SignedPerm:
    """Flip an x-major (nx, ny) grid along y: entry (ix, iy) <- (ix, ny - 1 - iy)."""
    perm = tuple(ix * ny + (ny - 1 - iy) for ix in range(nx) for iy in range(ny))
    return perm, (1.0,) * (nx * ny)


def name_mirror(names: Sequence[str], negate: Sequence[str] = ()) -> SignedPerm:
    """Signed permutation of per-name values (links, bodies, geoms) from left_/right_ prefixes.

    Each `left_*` entry swaps with its `right_*` twin (which must be present); other names stay.
    Names in `negate` (or whose twin is listed) change sign. Use with `mirror="custom"`, e.g. for
    per-link randomized masses.
    """
    names = tuple(names)

    def twin(n: str) -> str:
        if n.startswith("left_"):
            return "right_" + n.removeprefix("left_")
        if n.startswith("right_"):
            return "left_" + n.removeprefix("right_")
        return n

    missing = [n for n in names if twin(n) not in names]
    if missing:
        raise DbhlError(f"names without a mirror twin: {', '.join(missing)}")
    neg = set(negate)
    perm = tuple(names.index(twin(n)) for n in names)
    sign = tuple(-1.0 if (n in neg or twin(n) in neg) else 1.0 for n in names)
    return perm, sign


def check_signed_perm(perm: Sequence[int], sign: Sequence[float], dim: int, what: str) -> None:
    """A mirror must be a signed permutation of `dim` entries and an involution (G∘G = id)."""
    if len(perm) != dim or len(sign) != dim:
        raise DbhlError(f"{what}: perm/sign of length {len(perm)}/{len(sign)}; allowed: {dim}")
    if sorted(perm) != list(range(dim)):
        raise DbhlError(f"{what}: perm is not a permutation of 0..{dim - 1}")
    if any(s not in (1.0, -1.0) for s in sign):
        raise DbhlError(f"{what}: signs must be +1 or -1")
    bad = [i for i in range(dim) if perm[perm[i]] != i or sign[i] * sign[perm[i]] != 1.0]
    if bad:
        raise DbhlError(f"{what}: the mirror is not an involution at entries {bad[:8]}")


def term_mirror(term: Any, joint_map: MirrorMap | None = None) -> SignedPerm:
    """Signed permutation of one step of an `ObsTerm` (its `dim` entries)."""
    kind = check_choice(f"mirror kind of term {term.name!r}", term.mirror, MIRROR_KINDS)
    if kind in ("joint", "joint_swap"):
        jm = joint_map or controlled_mirror_map()
        if term.dim != len(jm.perm):
            raise DbhlError(f"term {term.name!r} is a {kind!r} term of dim {term.dim}; "
                            f"allowed: {len(jm.perm)} (the mirror map's joints)")
        sign = jm.sign if kind == "joint" else (1.0,) * term.dim
        out = (tuple(jm.perm), tuple(float(s) for s in sign))
    elif kind == "pair":
        out = pair_mirror(term.shape[1], term.inner)
    elif kind == "heightfield":
        out = heightfield_mirror(*term.shape)
    elif kind == "custom":
        out = (tuple(term.perm), tuple(float(s) for s in term.sign))
    else:
        out = basic_mirror(kind, term.dim)
    check_signed_perm(*out, term.dim, f"term {term.name!r}")
    return out


def layout_mirror(layout: Sequence[Mapping[str, Any]]) -> SignedPerm:
    """Signed permutation of a whole group from its layout (`ObsGroup.layout()`).

    Every history step of a term is mirrored with the term's per-step map.
    """
    perm: list[int] = []
    sign: list[float] = []
    for e in layout:
        p, s, dim = e["mirror"]["perm"], e["mirror"]["sign"], e["dim"]
        if len(perm) != e["start"] or e["stop"] - e["start"] != dim * e["history"]:
            raise DbhlError(f"layout entry {e['name']!r} is not contiguous with the previous one")
        for h in range(e["history"]):
            base = e["start"] + h * dim
            perm.extend(base + i for i in p)
            sign.extend(float(x) for x in s)
    return tuple(perm), tuple(sign)


class ObsMirror:
    """G on one observation group as a gather + multiply; tensors cached per device and dtype."""

    def __init__(self, perm: Sequence[int], sign: Sequence[float]) -> None:
        check_signed_perm(perm, sign, len(perm), "observation mirror")
        self.perm, self.sign = tuple(perm), tuple(sign)
        self.dim = len(self.perm)
        self._cache: dict[tuple[torch.device, torch.dtype], tuple[torch.Tensor, torch.Tensor]] = {}

    @classmethod
    def from_layout(cls, layout: Sequence[Mapping[str, Any]]) -> ObsMirror:
        return cls(*layout_mirror(layout))

    @classmethod
    def from_group(cls, group: LaidOutGroup) -> ObsMirror:
        return _group_mirror(group)

    def _tensors(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        key = (x.device, x.dtype)
        if key not in self._cache:
            self._cache[key] = (torch.tensor(self.perm, dtype=torch.long, device=x.device),
                                torch.tensor(self.sign, dtype=x.dtype, device=x.device))
        return self._cache[key]

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        """Mirror (..., dim) observations."""
        if obs.shape[-1] != self.dim:
            raise DbhlError(f"observation has {obs.shape[-1]} entries; allowed: {self.dim}")
        perm, sign = self._tensors(obs)
        return obs.index_select(-1, perm) * sign


@lru_cache(maxsize=64)
def _group_mirror(group: LaidOutGroup) -> ObsMirror:
    return ObsMirror.from_layout(group.layout())


def as_mirror(spec: LaidOutGroup | Sequence[Mapping[str, Any]] | ObsMirror) -> ObsMirror:
    """An ObsMirror from a group, its layout (e.g. read back from a policy contract) or itself."""
    if isinstance(spec, ObsMirror):
        return spec
    if hasattr(spec, "layout"):
        return _group_mirror(spec)  # type: ignore[arg-type]
    return ObsMirror.from_layout(spec)  # type: ignore[arg-type]


def mirror_observation(group: LaidOutGroup | Sequence[Mapping[str, Any]] | ObsMirror,
                       obs: torch.Tensor) -> torch.Tensor:
    """G(obs) for (N, D) observations of one group (an ObsGroup, its layout, or an ObsMirror).

    For a layout (a list, not hashable) the permutation is rebuilt at every call; hot loops
    should hold an `ObsMirror`.
    """
    return as_mirror(group)(obs)


@lru_cache(maxsize=8)
def _action_mirror(joint_map: MirrorMap) -> ObsMirror:
    return ObsMirror(joint_map.perm, joint_map.sign)


def mirror_action(actions: torch.Tensor, joint_map: MirrorMap | None = None) -> torch.Tensor:
    """G(a) for (..., 21) actions in action order (joint targets: swap sides, negate roll/yaw)."""
    return _action_mirror(joint_map or controlled_mirror_map())(actions)


class SymmetryAugmentation:
    """Mirror augmentation in the shape rsl-rl-lib 5.5.1's `Symmetry` extension calls.

    `Symmetry` calls `data_augmentation_func(env=env, obs=obs, actions=actions)` with
    `obs` a TensorDict of observation groups with batch size [B] (or None) and `actions` a
    (B, num_actions) tensor (or None), and expects `(obs_aug, actions_aug)`: the originals followed
    by their mirrors along the batch dimension ([2B, ...]; rsl-rl reads the number of
    augmentations from that size), None where the input was None. Every group in `obs` must have
    a mirror here (an unknown group raises: silently unmirrored inputs would teach the policy a
    wrong symmetry).

    Plug it in as `symmetry_cfg = {"use_data_augmentation": True, "use_mirror_loss": ...,
    "mirror_loss_coeff": ..., "data_augmentation_func": SymmetryAugmentation(groups)}`, or by
    name "dbhl.task.symmetry:data_augmentation_func" with the env exposing it as
    `env.symmetry_augmentation`.
    """

    def __init__(self, groups: Mapping[str, LaidOutGroup | Sequence[Mapping[str, Any]] | ObsMirror],
                 joint_map: MirrorMap | None = None) -> None:
        self.mirrors = {name: as_mirror(g) for name, g in groups.items()}
        self.joint_map = joint_map or controlled_mirror_map()
        self._action = _action_mirror(self.joint_map)

    def mirror_obs(self, obs: TensorDict) -> TensorDict:
        """G on every group of a TensorDict (batch size kept)."""
        keys = list(obs.keys())  # iterating a TensorDict itself runs over its batch
        unknown = [k for k in keys if k not in self.mirrors]
        if unknown:
            raise DbhlError(f"no mirror for observation groups {unknown}; "
                            f"known: {', '.join(self.mirrors)}")
        return TensorDict({k: self.mirrors[k](obs[k]) for k in keys},
                          batch_size=obs.batch_size, device=obs.device)

    def mirror_actions(self, actions: torch.Tensor) -> torch.Tensor:
        return self._action(actions)

    def __call__(self, env: Any = None, obs: TensorDict | None = None,
                 actions: torch.Tensor | None = None
                 ) -> tuple[TensorDict | None, torch.Tensor | None]:
        obs_aug = None if obs is None else torch.cat((obs, self.mirror_obs(obs)), dim=0)
        act_aug = None if actions is None else torch.cat((actions, self._action(actions)), dim=0)
        return obs_aug, act_aug


def data_augmentation_func(env: Any, obs: TensorDict | None = None,
                           actions: torch.Tensor | None = None
                           ) -> tuple[TensorDict | None, torch.Tensor | None]:
    """rsl-rl-lib's `data_augmentation_func` by name: uses `env.symmetry_augmentation`
    (or `env.unwrapped.symmetry_augmentation`), a `SymmetryAugmentation`."""
    aug: Callable | None = getattr(env, "symmetry_augmentation", None)
    if aug is None:
        aug = getattr(getattr(env, "unwrapped", None), "symmetry_augmentation", None)
    if aug is None:
        raise DbhlError("the environment has no `symmetry_augmentation`; give it a "
                        "dbhl.task.symmetry.SymmetryAugmentation of its observation groups")
    return aug(env=env, obs=obs, actions=actions)

