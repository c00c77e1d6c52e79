"""`dbhl ship`: a lineage's newest evaluated export becomes a package policy — never silently worse.

The lineage record (`LINEAGE.json`, dbhl.experiments.lineage) holds the fixed evaluation suite of
its newest segment; the policy shipped now holds the same suite in its `RESULTS.json`. Shipping
compares the two setting by setting and refuses a regression unless it is accepted with a reason,
which then travels in the new `RESULTS.json` (and the demo's report). It writes:

    policy.onnx, policy.json   the lineage's export (its `source` names run, iteration, env steps)
    RESULTS.json               the suite, the milestones with their figures, the comparison
    TRAINING.md                the lineage's segments and the commands that continue it
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

from dbhl.errors import DbhlError
from dbhl.experiments.lineage import (
    LINEAGE_FILE,
    NARROW_BARS,
    STAND_DRIFT,
    WALK_BAR,
    narrow,
    report_metrics,
    stand_summary,
    suite,
    walks,
)
from dbhl.files import atomic_path, check_writable_dir, write_json, write_text

RESULTS_FILE = "RESULTS.json"
# a setting regresses when its success rate drops by more than SUCCESS_TOL, or its MXD by more
# than MXD_TOL (fraction, and at least MXD_MIN m; standing: its drift grows by that much), or
# its falls rise by more than FALLS_TOL of the episodes: about one episode in 20 either way is
# noise at these episode counts
SUCCESS_TOL = 0.05
MXD_TOL, MXD_MIN = 0.05, 0.05
FALLS_TOL = 0.05
DRIFT_SUITES = ("stand",)  # at a zero command the x-displacement is drift: less is better
REQUIRED = tuple(suite(full=False))  # what a shipped policy must have been evaluated on


def compare(new: dict[str, Any], old: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per (suite entry, setting) evaluated in both: old and new figures and whether
    the new one regressed."""
    rows = []
    for name, entry in new.items():
        old_settings = old.get(name, {}).get("settings", {})
        for setting, m in entry["settings"].items():
            if setting not in old_settings:
                continue
            o = old_settings[setting]
            n_eps = max(int(m.get("episodes", 1)), 1)
            worse = []
            if m["success_rate"] < o["success_rate"] - SUCCESS_TOL:
                worse.append("success")
            tol = max(MXD_TOL * abs(o["mxd"]), MXD_MIN)
            if name in DRIFT_SUITES:
                if abs(m["mxd"]) > abs(o["mxd"]) + tol:
                    worse.append("drift")
            elif m["mxd"] < o["mxd"] - tol:
                worse.append("MXD")
            if m.get("falls", 0) - o.get("falls", 0) > FALLS_TOL * n_eps:
                worse.append("falls")
            rows.append({"suite": name, "setting": setting,
                         "old": {k: o.get(k) for k in ("success_rate", "mxd", "falls")},
                         "new": {k: m.get(k) for k in ("success_rate", "mxd", "falls")},
                         "episodes": m.get("episodes"), "worse": worse})
    return rows


def format_rows(rows: list[dict[str, Any]]) -> str:
    lines = [f"{'suite':<11} {'setting':<15} {'success old→new':>16} {'MXD old→new (m)':>17} "
             f"{'falls old→new':>14}  verdict"]
    for r in rows:
        o, n = r["old"], r["new"]
        lines.append(f"{r['suite']:<11} {r['setting']:<15} "
                     f"{o['success_rate']:>7.2f} → {n['success_rate']:<6.2f} "
                     f"{o['mxd']:>7.2f} → {n['mxd']:<7.2f} "
                     f"{o.get('falls', 0):>5} → {n.get('falls', 0):<6} "
                     f" {'WORSE: ' + ', '.join(r['worse']) if r['worse'] else 'ok'}")
    return "\n".join(lines)


def _fmt(metrics: dict[str, Any], names: dict[str, str]) -> str:
    return ", ".join(f"{names.get(k, k)} {m['success_rate']:.2f} (MXD {m['mxd']:.2f} m, "
                     f"{m.get('falls', 0)}/{m.get('episodes', '?')} falls)"
                     for k, m in metrics["settings"].items())


def milestone_details(results: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The demo's milestone lines, composed from the suite's figures."""
    names = {"planar_1.00": "open ground", "flat_1.00": "flat 1.0 m path",
             "flat_0.35": "flat 0.35 m", "flat_0.30": "flat 0.30 m"}
    names |= {k: "real-world track" for k in results["realworld"]["settings"]}
    walk = (f"needs >= {WALK_BAR} on open ground and the 1.0 m path at 0.3 and 0.5 m/s and no "
            f"fall and at most {STAND_DRIFT} m of drift standing. 0.5 m/s: "
            f"{_fmt(results['walk'], names)}; 0.3 m/s: "
            f"{_fmt(results['walk_0.3'], names)}; 0.5 m/s with 10 ms latency and ±0.02 rad "
            f"start noise: {_fmt(results['walk_10ms'], names)}; zero command 25 s: "
            f"{stand_summary(results['stand'])} (training simulator, pushes off)")
    nar = (f"needs flat 0.35 m >= {NARROW_BARS['narrow']}, 0.30 m >= "
           f"{NARROW_BARS['narrow_30']}, real-world track >= {NARROW_BARS['realworld']}. "
           f"With the paper's pushes (0.3 m/s, 25 s, dt 0.002 x 10): "
           f"{_fmt(results['narrow'], names)}; {_fmt(results['narrow_30'], names)}; "
           f"{_fmt(results['realworld'], names)}")
    return {"walks": {"reached": walks(results), "detail": walk},
            "narrow": {"reached": narrow(results), "detail": nar}}


def training_md(record: dict[str, Any], lineage_name: str) -> str:
    lines = [f"# {lineage_name}: the shipped policy's training", "",
             f"The export of the training lineage `{lineage_name}` at the end of its newest "
             f"segment (iteration {record['iterations']:,}, {record['env_steps']:,} env steps). "
             f"Its record is `{lineage_name}/{LINEAGE_FILE}` (every segment's evaluation), its "
             f"curves `{lineage_name}/curves.png`, every iteration's scalars "
             f"`{lineage_name}/train_log.csv`.", "",
             "| segment | iterations | env steps | wall min | env steps/s | device | load (1 min) "
             "| code | stopped by |", "|---|---|---|---|---|---|---|---|---|"]
    for i, s in enumerate(record["segments"], 1):
        load = s.get("host", {}).get("load_avg_1_5_15", ["?"])[0]
        lines.append(f"| {i} | {s['start_iteration']:,}–{s['end_iteration']:,} | "
                     f"{s['env_steps']:,} | {s['wall_minutes']:.1f} | "
                     f"{s['env_steps_per_s']:,.0f} | {s.get('device', '?')} | {load} | "
                     f"{str(s.get('code', '?'))[:12]} | {s.get('stopped_by', '?')} |")
    lines += [""] + [f"- segment {i}: {s['notes']}" for i, s in
                     enumerate(record["segments"], 1) if s.get("notes")]
    lines += ["", "Continue, record and ship it again:", "", "```bash",
              f"dbhl train --resume {lineage_name} --max-minutes 140   # one more segment",
              f"dbhl lineage {lineage_name}                            # record + evaluation",
              f"dbhl ship {lineage_name}                               # compared with this one",
              "```", "", "- `policy.onnx` + `policy.json`: the export (`source`: run, "
              "iteration, env steps, checkpoint)",
              "- `RESULTS.json`: the evaluation of this iteration, its milestones and the "
              "comparison with the policy it replaced, which `dbhl demo` reports", ""]
    return "\n".join(lines)


def ship(lineage_dir: str | os.PathLike, to: str | os.PathLike, *,
         accept_regression: str | None = None, log=print) -> dict[str, Any]:
    """Copy the lineage's export to `to` with its RESULTS.json and TRAINING.md; refuse a
    regression against the policy already in `to` unless `accept_regression` says why."""
    lineage_dir, to = Path(lineage_dir), Path(to)
    name = _lineage_name(lineage_dir)
    record_path = lineage_dir / LINEAGE_FILE
    if not record_path.is_file():
        raise DbhlError(f"{str(lineage_dir)!r} has no {LINEAGE_FILE} (run `dbhl lineage` first)")
    record = _read_json(record_path)
    try:
        last = record["segments"][-1]
    except (KeyError, IndexError, TypeError) as err:
        raise DbhlError(f"{record_path} is not a lineage record with segments") from err
    results = last.get("eval") or {}
    missing = [n for n in REQUIRED if n not in results]
    if missing:
        raise DbhlError(f"the newest segment of {record_path} lacks the evaluation "
                        f"{', '.join(missing)}: run `dbhl lineage {lineage_dir}` first")
    contract_path = lineage_dir / "policy.json"
    if not contract_path.is_file() or not (lineage_dir / "policy.onnx").is_file():
        raise DbhlError(f"{str(lineage_dir)!r} holds no exported policy (policy.onnx + .json)")
    it = _read_json(contract_path).get("source", {}).get("iteration")
    if it != last["end_iteration"]:
        raise DbhlError(f"{contract_path} is iteration {it}, the record's newest segment ends "
                        f"at {last['end_iteration']}: export and evaluate the same iteration")
    check_writable_dir(to)  # before any evaluation, not after it
    old_path = to / RESULTS_FILE
    old = _read_json(old_path) if old_path.is_file() else None
    if old is not None:
        _evaluate_missing(to, old, results,
                          record if old.get("lineage") == name else {"segments": []}, log)
    rows = compare(results, old.get("eval", {})) if old else []
    if rows:
        log(f"against the shipped iteration {old.get('iteration')} "
            f"({old.get('env_steps', 0):,} env steps):\n{format_rows(rows)}")
    worse = [f"{r['suite']}/{r['setting']} ({', '.join(r['worse'])})" for r in rows
             if r["worse"]]
    if worse and not accept_regression:
        raise DbhlError(f"not shipped: worse than the shipped policy on {'; '.join(worse)}. "
                        "Ship it anyway only with --accept-regression 'REASON' (kept in "
                        f"{RESULTS_FILE})")
    to.mkdir(parents=True, exist_ok=True)
    # shipping the iteration already shipped refreshes its results; it replaces nothing
    same = old is not None and old.get("lineage") == name and \
        old.get("iteration") == last["end_iteration"]
    shipped = {"lineage": name, "iteration": last["end_iteration"],
               "env_steps": last["end_env_steps"], "milestones": milestone_details(results),
               "eval": results, "tracking": last.get("tracking"),
               "replaced": old.get("replaced") if same else None if old is None else {
                   "iteration": old.get("iteration"), "env_steps": old.get("env_steps"),
                   "lineage": old.get("lineage"), "comparison": rows,
                   "regressions": worse, "accepted_because": accept_regression if worse
                   else None}}
    for f in ("policy.onnx", "policy.json"):
        with atomic_path(to / f) as tmp:
            shutil.copyfile(lineage_dir / f, tmp)
    write_json(old_path, shipped)
    write_text(to / "TRAINING.md", training_md(record, name))
    log(f"shipped iteration {last['end_iteration']} ({last['end_env_steps']:,} env steps) to "
        f"{_lineage_name(to)}" + (f"; accepted regressions: {'; '.join(worse)}" if worse else ""))
    return shipped


def _evaluate_missing(policy_dir: Path, old: dict[str, Any], results: dict[str, Any],
                      record: dict[str, Any], log) -> None:
    """Suite entries the new policy has and the shipped one lacks (the suite grew since it
    shipped): taken from the lineage record when a segment of it ends at the shipped iteration
    and has them, else evaluated on the shipped policy with the same settings and seeds."""
    from dbhl.eval.evaluate import evaluate

    configs = suite(full=True)
    old_eval = old.setdefault("eval", {})
    same = [s.get("eval", {}) for s in record["segments"]
            if s.get("end_iteration") == old.get("iteration")
            and s.get("end_env_steps") == old.get("env_steps")]
    for name in results:
        if name in old_eval or name not in configs:
            continue
        if same and name in same[0]:
            old_eval[name] = same[0][name]
            continue
        cfg, track = configs[name]
        episodes = next(iter(results[name]["settings"].values())).get("episodes")
        if episodes:
            cfg = replace(cfg, episodes=int(episodes))
        log(f"the shipped policy has no {name!r} evaluation: running it")
        old_eval[name] = report_metrics(evaluate(policy_dir, cfg, track=track, progress=False))


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DbhlError(f"{path} cannot be read as JSON ({err})") from err
    if not isinstance(data, dict):
        raise DbhlError(f"{path} holds no JSON object")
    return data


def _lineage_name(path: Path) -> str:
    """The lineage as the repository names it (relative), never this machine's layout."""
    rel = Path(os.path.relpath(path.resolve(), Path.cwd()))
    return path.name if rel.parts[:1] == ("..",) else rel.as_posix()
