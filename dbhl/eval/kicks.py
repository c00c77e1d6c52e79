"""The kick sweep: how a policy catches one sideways kick of each size.

For each kick Δv_y the robot walks `settle_s`, is kicked once (both directions, at several
phases of its gait), and the sweep reads, from MuJoCo's whole-body centre of mass (CoM):
  - `com_travel`: how far the CoM travels toward the kick within `window_s` (episodes that fell
    not counted);
  - `capture_offset`: where the linear inverted pendulum (LIP) says a foot must take over to stop
    it, (CoM lateral velocity just after the kick) / ω with ω = sqrt(g / CoM height) — the least
    travel any catch by stepping alone (no angular momentum, constant height) can have;
  - `foot_reach`: how far past the CoM at the kick the outermost sole in contact got;
  - the falls after the kick (a policy that falls before it is not measured).
On a path of half-width h a catch from the centreline by stepping alone needs v / ω ≤ h, so
`lip_limit` = ω h is the largest kick the LIP lets a robot take there (the CoM then comes to rest
over the edge), and `lip_ceiling` the share of the test's episodes whose kicks, until a robot
walking at the command has gone the success distance, all stay within it. A policy whose
`com_travel` is well above `capture_offset` steps late; one whose `foot_reach` is well above
it catches on a wide stance.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass
from typing import Any

import mujoco
import numpy as np

from dbhl.errors import DbhlError
from dbhl.eval.evaluate import setting_terrain
from dbhl.eval.rollout import Push, SimToSim, random_pushes
from dbhl.eval.settings import SUCCESS_DISTANCE, EvalConfig, PushConfig, sim_settings
from dbhl.robot.build import ROOT
from dbhl.runtime.policy import OnnxPolicy

DEFAULT_KICKS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6)  # m/s, the paper's pushes go up to 0.6


@dataclass(frozen=True)
class KickRow:
    delta_vy: float  # m/s, the kick's size
    episodes: int
    falls: int  # after the kick
    fell_before: int  # episodes that fell before their kick landed (in nothing else here)
    com_travel: float  # m, mean over the episodes that did not fall (NaN if all fell)
    capture_offset: float  # m, mean over the episodes kicked
    foot_reach: float  # m, mean over the episodes that did not fall
    com_height: float  # m, mean CoM height above the walkway at the kick


def kick_sweep(policy_path: str | os.PathLike, kicks: tuple[float, ...] = DEFAULT_KICKS, *,
               width: float | None = None, phases: int = 8, settle_s: float = 3.0,
               window_s: float = 2.0, speed: float = 0.3, sim_name: str = "eval",
               leg_collision: bool = False) -> dict[str, Any]:
    """One batch: len(kicks) x `phases` episodes, on open ground (width None) or the flat path
    of `width`; the kick lands at settle_s + j * 0.8 s / phases (j < phases, about one gait
    cycle), toward +y for even j and -y for odd j."""
    policy = OnnxPolicy(policy_path)
    if settle_s < 2 * policy.control_dt:  # the CoM's velocity is read over the step before too
        raise DbhlError(f"settle_s {settle_s}; allowed: >= {2 * policy.control_dt:g} s")
    sim = sim_settings(sim_name, policy.contract)
    kind = "planar" if width is None else "flat"
    runner = SimToSim(policy, setting_terrain(kind, width or 1.0, EvalConfig()),
                      len(kicks) * phases, timestep=sim.timestep, substeps=sim.substeps,
                      leg_collision=leg_collision)
    size = np.repeat(np.asarray(kicks, dtype=float), phases)
    sign = np.tile(np.where(np.arange(phases) % 2 == 0, 1.0, -1.0), len(kicks))
    at = settle_s + np.tile(np.arange(phases) * 0.8 / phases, len(kicks))
    push = Push(at[None], np.stack([np.zeros_like(size), sign * size], -1)[None])
    trace = _Trace(runner)
    out = runner.run(settle_s + 0.8 + window_s, speed, push=push, on_step=trace)
    t, com, reach = trace.arrays()
    landed = out.pushes.times[0]
    rows = []
    for i, kick in enumerate(kicks):
        ids = np.arange(i * phases, (i + 1) * phases)
        travel, offset, feet, heights = [], [], [], []
        before = ~(out.fall_time[ids] > landed[ids])  # fell first, or the kick never came
        for w in ids[~before]:
            k = int(np.searchsorted(t, landed[w] + 1e-9))  # first record after the kick
            s = sign[w]
            v = s * (com[k, w, 1] - com[k - 1, w, 1]) / (t[k] - t[k - 1])
            z = com[k - 1, w, 2] - runner.queries.centreline_top(com[k - 1, w, :1])[0]
            heights.append(z)
            offset.append(v / math.sqrt(mujoco_gravity(runner.model) / z))
            after = (t > landed[w]) & (t <= landed[w] + window_s)
            if not out.fell[w]:
                travel.append(np.max(s * (com[after, w, 1] - com[k - 1, w, 1])))
                side = reach[after, w, 0 if s > 0 else 1]
                feet.append(np.nanmax(s * (side - com[k - 1, w, 1])))
        rows.append(KickRow(float(kick), phases, int(out.fell[ids[~before]].sum()),
                            int(before.sum()), _mean(travel), _mean(offset), _mean(feet),
                            _mean(heights)))
    heights = [r.com_height for r in rows if not math.isnan(r.com_height)]
    lip = None if width is None or not heights else lip_limit(width / 2, float(np.mean(heights)),
                                                                runner.model)
    return {"width": width, "speed": speed, "settle_s": settle_s, "window_s": window_s,
            "leg_collision": leg_collision,
            "phases": phases, "rows": [_nan_to_none(asdict(r)) for r in rows],
            "lip_limit": lip, "lip_ceiling": None if lip is None else lip_ceiling(lip)}


def lip_limit(half_width: float, com_height: float, model: mujoco.MjModel) -> float:
    """m/s, the largest sideways kick a LIP of `com_height` catches by stepping from the
    centreline of a path `half_width` wide each side: ω h."""
    return half_width * math.sqrt(mujoco_gravity(model) / com_height)


def lip_ceiling(limit: float, cfg: EvalConfig | None = None, duration_s: float = 25.0) -> float:
    """The share of the episodes of `dbhl eval --terrains flat --widths W` (the pushes its seed
    draws first; `duration_s` the eval sim's) in which every kick that lands before a robot
    walking at the command passes SUCCESS_DISTANCE has |Δv_y| <= `limit`: the success rate of a
    robot that catches exactly the kicks within the LIP limit from the centreline, and walks
    on unharmed otherwise."""
    cfg = cfg or EvalConfig()
    push: PushConfig = cfg.push
    pushes = random_pushes(cfg.episodes, duration_s, push.max_velocity, push.mean_interval_s,
                           np.random.default_rng(cfg.seed))
    if pushes is None:
        return 1.0
    speed = cfg.speed if cfg.speed is not None else 0.3
    early = pushes.times < SUCCESS_DISTANCE / speed
    return float(1.0 - ((np.abs(pushes.delta_v[..., 1]) > limit) & early).any(0).mean())


def mujoco_gravity(model: mujoco.MjModel) -> float:
    return float(-model.opt.gravity[2])


def catch_ratio(row: dict[str, Any]) -> float | None:
    """A sweep row's CoM travel over its capture offset (None where every episode fell)."""
    travel, offset = row["com_travel"], row["capture_offset"]
    return travel / offset if travel is not None and offset else None


def falls_of_kicked(row: dict[str, Any]) -> str:
    """A sweep row's falls among the episodes its kick landed on, "falls/kicked"."""
    return f"{row['falls']}/{row['episodes'] - row['fell_before']}"


def format_kick_sweep(result: dict[str, Any]) -> str:
    where = ("open ground" if result["width"] is None
             else f"the flat {result['width']:.2f} m path")
    if result.get("leg_collision"):  # sweeps stored before the option have no such key
        where += ", legs colliding"
    lines = [f"one sideways kick on {where} after {result['settle_s']:g} s at "
             f"{result['speed']:g} m/s ({result['phases']} phases, both directions); CoM travel "
             f"within {result['window_s']:g} s, the LIP capture offset v/ω, the outermost sole "
             "in contact past the CoM at the kick",
             "| Δv_y (m/s) | falls | CoM travel (m) | capture offset (m) | travel / offset "
             "| foot reach (m) | CoM height (m) |",
             "|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        falls = falls_of_kicked(r) + (
            f" ({r['fell_before']} before it)" if r["fell_before"] else "")
        lines.append(f"| {r['delta_vy']:.2f} | {falls} | {_f(r['com_travel'])} | "
                     f"{_f(r['capture_offset'])} | {_f(catch_ratio(r), 2)} | "
                     f"{_f(r['foot_reach'])} | {_f(r['com_height'])} |")
    if result["lip_limit"] is not None:
        lines.append(f"LIP limit from the centreline (stepping alone): Δv_y ≤ "
                     f"{result['lip_limit']:.2f} m/s; the test's pushes (seed 0) within it "
                     f"until {SUCCESS_DISTANCE:g} m at 0.3 m/s: {result['lip_ceiling']:.2f} of "
                     "the episodes")
    return "\n".join(lines)


class _Trace:
    """After every control step: the time, the robot's CoM (MuJoCo's subtree_com of its root
    body) and, of the soles in contact, the largest and the smallest y (NaN where none
    touches)."""

    def __init__(self, runner: SimToSim) -> None:
        self.runner = runner
        self.root = runner.model.body(ROOT).id
        self.t: list[float] = []
        self.com: list[np.ndarray] = []
        self.reach: list[np.ndarray] = []

    def __call__(self, t: float) -> None:
        r = self.runner
        y = r._feet("sole_pos")[..., 1]
        touching = (r._feet("foot_contact") > 0).any(-1)
        sides = np.stack([np.where(touching, y, -np.inf).max(1),
                          np.where(touching, y, np.inf).min(1)], 1)
        self.t.append(t)
        self.com.append(r.sim.data_field("subtree_com").numpy()[:, self.root].copy())
        self.reach.append(np.where(np.isfinite(sides), sides, np.nan))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(T,) s, (T, N, 3) m, (T, N, 2) m."""
        return np.array(self.t), np.array(self.com), np.array(self.reach)


def _f(value: float | None, digits: int = 3) -> str:
    return "—" if value is None else f"{value:.{digits}f}"  # —: no episode to measure


def _nan_to_none(row: dict[str, Any]) -> dict[str, Any]:
    return {k: None if isinstance(v, float) and math.isnan(v) else v for k, v in row.items()}


def _mean(values: list[float]) -> float:
    return float(np.mean(values)) if values else math.nan
