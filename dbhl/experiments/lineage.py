"""A training lineage: one run grown by resuming, and its record `LINEAGE.json`.

The run directory keeps its own `segments.json` (one entry per start or resume: iterations, env
steps, wall minutes, throughput, the host's load and CPU steal, the code's commit;
`dbhl.learner.segments`). `update_lineage` copies those entries into the record and evaluates
the run's exported policy (the state at the end of the newest segment) with the same suite each
time:

    walk         the training sim, open ground and the 1.0 m flat path, 0.5 m/s, pushes off
    walk_0.3     the same at 0.3 m/s
    walk_10ms    0.5 m/s with a 10 ms observation-to-action latency and ±0.02 rad start noise
    stand        open ground at a zero command, 25 s (falls are what counts)
    (tracking)   the forward speed walked at each command 0-1 m/s (dbhl.eval.tracking), stored
                 beside the suite as the segment's `tracking`
    (kicks)      the kick sweep on open ground and the flat 0.35 m path (dbhl.eval.kicks): how
                 the policy catches one sideways kick of each size, the segment's `kicks`
    narrow       the paper's sim-to-sim, flat 0.35 m with the paper's pushes
    narrow_30    the paper's sim-to-sim, flat 0.30 m with the paper's pushes
    realworld    the real-world track (paper Fig. 8's course)
                 (these three also measure the legs' gap: how much of the walking needs the
                 legs to pass through each other, docs/eval.md --leg-gap)
    *_legs       the same three with the legs colliding
    table1       the nine Table I settings       } once the "walks" milestone is
    table1_10ms  the same with latency and noise } reached, or with `full=True`

and stores each setting's success rate, MXD and falls with the segment. `milestones` says which
of "walks" and "narrow" a segment's evaluation reached.
"""

from __future__ import annotations

import json
import os
from dataclasses import replace
from pathlib import Path
from typing import Any

from dbhl.errors import DbhlError
from dbhl.eval.settings import NO_PUSH, EvalConfig
from dbhl.files import write_json
from dbhl.learner.segments import read_segments

LINEAGE_FILE = "LINEAGE.json"
WALK_BAR = 0.9  # milestone "walks": success on open ground and the 1.0 m path at 0.3 and 0.5 m/s
# ... and standing at a zero command: no fall, and it stays put — a policy that walks off at a
# zero command (5.8 m in 25 s) does not stand, however upright it stays
STAND_DRIFT = 1.0  # m, mean x-displacement in the 25 s standing episodes
NARROW_BARS = {"narrow": 0.9, "narrow_30": 0.8, "realworld": 0.8}  # milestone "narrow"
LEGS = "_legs"  # suite entries of the narrow settings with the legs colliding
KICK_WIDTHS = (None, 0.35)  # the kick sweep's open ground, and the pushed test's narrowest bar
KICK_SHOWN = 0.3  # m/s, the kick whose catch the markdown table shows: where the falls begin


def suite(episodes: int | None = None, *, full: bool = False
          ) -> dict[str, tuple[EvalConfig, str | None]]:
    """name -> (EvalConfig, named track or None); the Table I entries only with `full`."""
    def ep(n: int) -> int:
        return n if episodes is None else episodes

    walk = EvalConfig(terrains=("planar", "flat"), widths=(1.0,), sim="train", push=NO_PUSH,
                      episodes=ep(20))
    out: dict[str, tuple[EvalConfig, str | None]] = {
        "walk": (walk, None),
        "walk_0.3": (replace(walk, speed=0.3), None),
        "walk_10ms": (replace(walk, latency_ms=10.0, start_noise=0.02), None),
        "stand": (EvalConfig(terrains=("planar",), widths=(1.0,), sim="train", push=NO_PUSH,
                             speed=0.0, duration_s=25.0, episodes=ep(10)), None),
        "narrow": (EvalConfig(terrains=("flat",), widths=(0.35,), episodes=ep(100),
                              leg_gap=True), None),
        "narrow_30": (EvalConfig(terrains=("flat",), widths=(0.30,), episodes=ep(100),
                                 leg_gap=True), None),
        "realworld": (EvalConfig(episodes=ep(20), leg_gap=True), "realworld"),
    }
    # the milestone's settings again with the legs colliding: whether its walking needs the
    # soles to pass through each other (docs/eval.md, --leg-collision)
    for name in NARROW_BARS:
        cfg, track = out[name]
        out[f"{name}{LEGS}"] = (replace(cfg, leg_collision=True, leg_gap=False), track)
    if full:
        out["table1"] = (EvalConfig(episodes=ep(100)), None)
        out["table1_10ms"] = (EvalConfig(episodes=ep(100), latency_ms=10.0, start_noise=0.02),
                              None)
    return out


def evaluate_suite(policy_dir: str | os.PathLike, episodes: int | None = None, *,
                   full: bool = False, log=print, done: dict[str, Any] | None = None
                   ) -> dict[str, Any]:
    """The suite; Table I too when `full` or once the policy walks (milestone 1). Entries in
    `done` (an earlier evaluation of the same policy) are kept, not run again."""
    from dbhl.eval.evaluate import evaluate

    results: dict[str, Any] = dict(done or {})
    for stage in (False, True):
        if stage and not (full or walks(results)):
            break
        for name, (cfg, track) in suite(episodes, full=stage).items():
            if name in results:
                continue
            results[name] = report_metrics(evaluate(policy_dir, cfg, track=track, progress=False))
            log(f"  {name}: {_short(results[name])}")
    return results


def setting_metrics(report: dict) -> dict[str, dict[str, Any]]:
    """`terrain_width` -> success rate, MXD, falls, what ended them and episodes of an
    evaluation report, a pushed setting's push_falls (which pushes its falls followed,
    dbhl.eval.push_falls) and the legs' gap where it was measured."""
    return {f"{terrain}_{width}": {k: m[k] for k in ("success_rate", "mxd", "falls",
                                                     "fall_causes", "episodes", "push_falls",
                                                     "leg_gap")
                                   if k in m}
            for terrain, by_width in report["results"].items() for width, m in by_width.items()}


def report_metrics(report: dict) -> dict[str, Any]:
    """What a suite entry keeps of an evaluation report: its sim and per-setting figures."""
    return {"sim": report["sim"], "settings": setting_metrics(report)}


def _short(metrics: dict) -> str:
    return ", ".join(f"{k} {v['success_rate']:.2f} (MXD {v['mxd']:.2f}, falls {v.get('falls')})"
                     for k, v in metrics["settings"].items())


def walks(results: dict[str, Any]) -> bool:
    """Milestone 1: >= 0.9 on open ground and the 1.0 m path at 0.5 and 0.3 m/s; no fall
    standing at a zero command and at most STAND_DRIFT of drift."""
    for name in ("walk", "walk_0.3"):
        if name not in results or any(m["success_rate"] < WALK_BAR
                                      for m in results[name]["settings"].values()):
            return False
    stand = results.get("stand", {}).get("settings", {})
    return bool(stand) and all(m.get("falls", 1) == 0 and abs(m["mxd"]) <= STAND_DRIFT
                               for m in stand.values())


def narrow(results: dict[str, Any]) -> bool:
    """Milestone 2: flat 0.35 m with pushes >= 0.9, flat 0.30 m >= 0.8, real-world track >= 0.8."""
    for name, bar in NARROW_BARS.items():
        if name not in results or any(m["success_rate"] < bar
                                      for m in results[name]["settings"].values()):
            return False
    return True


def update_lineage(run_dir: str | os.PathLike, record_path: str | os.PathLike | None = None, *,
                   evaluate: bool = True, episodes: int | None = None, full: bool = False,
                   notes: str | None = None, policy: str | os.PathLike | None = None,
                   log=print) -> dict[str, Any]:
    """Copy the run's new segments into the record; evaluate `policy` (default: the run's own
    export), which must be the newest segment's end, when that segment has no evaluation."""
    run_dir = Path(run_dir)
    policy_dir = Path(policy) if policy is not None else run_dir
    record_path = Path(record_path) if record_path else run_dir / LINEAGE_FILE
    if not (run_dir / "run.json").is_file():
        raise DbhlError(f"{str(run_dir)!r} is not a dbhl run directory (no run.json)")
    record = _read(record_path)
    from dbhl.learner.run import forked_from_of  # the learner (torch) only when recording

    if (origin := forked_from_of(run_dir)) is not None:  # its first segment: another's
        record["forked_from"] = origin
    known = {(s["start_iteration"], s["end_iteration"]) for s in record["segments"]}
    for seg in read_segments(run_dir):
        if (seg["start_iteration"], seg["end_iteration"]) not in known:
            record["segments"].append(dict(seg))
    record["segments"].sort(key=lambda s: s["start_iteration"])
    if not record["segments"]:
        raise DbhlError(f"{str(run_dir)!r} has no segments.json entries yet (train it first)")
    last = record["segments"][-1]
    if notes:
        last["notes"] = notes
    run_suite = evaluate and _lacking(last, full)
    run_tracking = evaluate and "tracking" not in last
    run_kicks = evaluate and "kicks" not in last
    if run_suite or run_tracking or run_kicks:
        if not (policy_dir / "policy.json").is_file():
            raise DbhlError(f"{str(policy_dir)!r} holds no exported policy (policy.json)")
        contract = json.loads((policy_dir / "policy.json").read_text())
        it = contract.get("source", {}).get("iteration")
        if it != last["end_iteration"]:
            raise DbhlError(f"{policy_dir / 'policy.json'} is iteration {it}, the newest "
                            f"segment ends at {last['end_iteration']}: export it first")
        log(f"evaluating iteration {it} ({last['end_env_steps']:,} env steps)")
    if run_suite:
        # an evaluated segment keeps its figures; settings added to the suite since are run
        last["eval"] = evaluate_suite(policy_dir, episodes, full=full, log=log,
                                      done=last.get("eval"))
    if "eval" in last:  # from the stored figures, by today's bars
        last["milestones"] = {"walks": walks(last["eval"]), "narrow": narrow(last["eval"])}
    if run_tracking:
        from dbhl.eval.tracking import format_speed_map, speed_map

        last["tracking"] = speed_map(policy_dir, episodes=episodes or 4)
        log("  tracking (docs/eval.md):\n" + format_speed_map(last["tracking"]))
    if run_kicks:
        from dbhl.eval.kicks import format_kick_sweep, kick_sweep

        last["kicks"] = [kick_sweep(policy_dir, width=w, phases=episodes or 8)
                         for w in KICK_WIDTHS]
        log("  kick sweep (docs/eval.md):\n"
            + "\n\n".join(format_kick_sweep(k) for k in last["kicks"]))
    record["env_steps"] = last["end_env_steps"]
    record["iterations"] = last["end_iteration"]
    write_json(record_path, record)
    # the whole lineage's curves travel with it as train_log.csv (events stay local)
    from dbhl.learner.curves import plot_curves, write_log_csv

    write_log_csv(run_dir)
    plot_curves(run_dir, run_dir / "curves.png")
    return record


def markdown_tables(record: dict[str, Any]) -> str:
    """The record as two markdown tables: how each segment trained, what it then did."""
    train = ["| segment | iterations | env steps (end) | wall min | env steps/s | device | "
             "load avg (1/5/15) | steal | code |", "|---|---|---:|---:|---:|---|---|---:|---|"]
    evals = ["| segment | env steps | walk 0.5 m/s open / path | walk 0.3 m/s open / path | "
             "walk 0.5 m/s, 10 ms + start noise | zero command 25 s | flat 0.35 m, pushes | "
             "flat 0.30 m, pushes | real-world track | legs colliding: flat 0.35 / 0.30 m, "
             "real-world | walked at 0.3 / 0.5 m/s | "
             f"{KICK_SHOWN:g} m/s kick: CoM travel / capture offset, stance; falls on "
             f"{KICK_WIDTHS[-1]:g} m |",
             "|---|---:|---|---|---|---|---|---|---|---|---|---|"]
    for i, seg in enumerate(record["segments"], 1):
        host = seg.get("host", {})
        load = " / ".join(f"{x:.1f}" for x in host.get("load_avg_1_5_15", []))
        steal = f"{100 * host['steal']:.1f} %" if host.get("steal") is not None else "—"
        code = str(seg.get("code", "?"))
        code = code[:7] + (" + local changes" if code.endswith("+dirty") else "")
        train.append(f"| {i} | {seg['start_iteration']:,}–{seg['end_iteration']:,} | "
                     f"{seg['end_env_steps']:,} | {seg['wall_minutes']:.1f} | "
                     f"{seg['env_steps_per_s']:,.0f} | {seg.get('device', '?')} | {load} | "
                     f"{steal} | {code} |")
        ev = seg.get("eval")
        if not ev:
            continue
        cells = [_cell(ev.get(k)) for k in ("walk", "walk_0.3", "walk_10ms")]
        cells.append(stand_summary(ev["stand"]) if "stand" in ev else "—")
        cells += [_cell(ev.get(k), falls=True) for k in NARROW_BARS]
        cells.append(legs_summary(ev))
        speeds = {r["command"]: r["speed"] for r in seg.get("tracking", {}).get("rows", [])}
        cells.append(" / ".join("—" if speeds.get(c) is None else f"{speeds[c]:.2f}"
                                for c in (0.3, 0.5)) if speeds else "—")
        cells.append(kick_summary(seg.get("kicks", [])))
        evals.append(f"| {i} | {seg['end_env_steps'] / 1e6:.2f}M | " + " | ".join(cells) + " |")
    return "\n".join(train) + "\n\n" + "\n".join(evals) + "\n"


def legs_summary(results: dict[str, Any]) -> str:
    """The narrow settings with the legs colliding: success (falls) each, or — if not run."""
    parts = []
    for name in NARROW_BARS:
        entry = results.get(f"{name}{LEGS}")
        parts.append("—" if not entry else " / ".join(
            f"{m['success_rate']:.2f} ({m.get('falls')}/{m.get('episodes')})"
            for m in entry["settings"].values()))
    return "—" if set(parts) == {"—"} else " / ".join(parts)


def stand_summary(entry: dict[str, Any]) -> str:
    """Standing at a zero command: falls, and the x-displacement as what it is there, drift."""
    return "; ".join(f"{m.get('falls', 0)}/{m.get('episodes', '?')} falls, drift {m['mxd']:.2f} m"
                     for m in entry["settings"].values())


def kick_summary(sweeps: list[dict[str, Any]]) -> str:
    """The catch of a KICK_SHOWN kick: on open ground the CoM's travel over the LIP's capture
    offset and the stance (the outermost sole's reach past the travel); on the 0.35 m path the
    falls among the episodes kicked."""
    def row(width: float | None) -> dict[str, Any] | None:
        for sweep in sweeps:
            if sweep["width"] == width:
                return next((r for r in sweep["rows"] if abs(r["delta_vy"] - KICK_SHOWN) < 1e-9),
                            None)
        return None

    from dbhl.eval.kicks import catch_ratio, falls_of_kicked

    parts = []
    if (r := row(None)) is not None:
        ratio = catch_ratio(r)
        parts.append(f"{falls_of_kicked(r)} fell on open ground" if ratio is None else
                     f"{ratio:.2f}, {r['foot_reach'] - r['com_travel']:.3f} m")
    if (r := row(KICK_WIDTHS[-1])) is not None:
        parts.append(falls_of_kicked(r))
    return "; ".join(parts) or "—"


def _cell(entry: dict[str, Any] | None, falls: bool = False) -> str:
    if not entry:
        return "—"
    ms = list(entry["settings"].values())
    out = " / ".join(f"{m['success_rate']:.2f}" for m in ms)
    out += " (MXD " + " / ".join(f"{m['mxd']:.2f}" for m in ms) + " m"
    if falls:
        out += ", " + " / ".join(f"{m.get('falls')}/{m.get('episodes')}" for m in ms) + " falls"
    if all("leg_gap" in m for m in ms):
        out += "; legs overlapping in " + " / ".join(
            f"{100 * m['leg_gap']['overlap_step_share']:.0f} %" for m in ms) + " of the steps"
    return out + ")"


def _lacking(segment: dict[str, Any], full: bool) -> bool:
    """Whether the segment misses part of the suite (never evaluated, or the suite grew)."""
    done = segment.get("eval")
    if done is None:
        return True
    wanted = suite(full=full or walks(done))
    return any(name not in done for name in wanted)


def _read(path: Path) -> dict[str, Any]:
    if not path.is_file():
        return {"format": "dbhl-lineage/1", "segments": []}
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise DbhlError(f"{path} is not valid JSON ({err.msg})") from err
    if not isinstance(data, dict) or not isinstance(data.get("segments"), list):
        raise DbhlError(f"{path} is not a lineage record (needs a 'segments' list)")
    return data
