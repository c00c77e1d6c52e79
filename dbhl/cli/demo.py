"""`dbhl demo` (what `make demo` runs): the shipped trained policy, evaluated sim-to-sim on the
real-world track and the 0.35 m flat path, with a short report (table, plots, a video).

Where no trained policy ships (or `--train-minutes` is given), a few minutes of training on
this machine come first and their policy is used instead.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from dbhl.errors import DbhlError
from dbhl.files import check_writable_dir, save_figure

PACKAGE = Path(__file__).resolve().parents[1]
SHIPPED = PACKAGE / "assets" / "policies" / "dbhl"  # the lineage's policy (docs/results.md)
PREVIOUS = PACKAGE / "assets" / "policies" / "dbhl-cpu"  # the former one, with its checkpoint
DEMO_TRACKS = ("realworld", "flat_0.35")
RESULTS_FILE = "RESULTS.json"  # beside a shipped policy: its milestones, from its lineage


def add_parser(sub: argparse._SubParsersAction) -> None:
    d = sub.add_parser("demo", help="the main job: the shipped policy evaluated sim-to-sim, with "
                       "a report (table, plots, video)")
    d.add_argument("--out", default="out/demo")
    d.add_argument("--policy", default=None,
                   help="a policy directory (default: the shipped one, dbhl/assets/policies)")
    d.add_argument("--episodes", type=int, default=100, help="per track (default 100)")
    d.add_argument("--train-minutes", type=float, default=None,
                   help="train this long first and use that policy (default: only when no "
                   "policy ships)")
    d.add_argument("--no-video", action="store_true")
    d.add_argument("--worlds", type=int, default=256, help="physics benchmark worlds")
    d.set_defaults(func=demo)


def demo(args: argparse.Namespace) -> int:
    if not args.no_video:  # MuJoCo reads MUJOCO_GL once, when first imported: choose it first
        from dbhl.viz.gl import choose_gl_backend

        choose_gl_backend()
    from dbhl.eval.evaluate import evaluate, write_outputs
    from dbhl.eval.settings import EvalConfig, sim_settings
    from dbhl.runtime.contract import load_policy

    began = time.perf_counter()
    out = check_writable_dir(args.out)
    out.mkdir(parents=True, exist_ok=True)
    _scene_files(out)
    policy, origin = _choose_policy(args, out)
    load_policy(policy)
    contract = json.loads((Path(policy) / "policy.json").read_text())
    shown = shown_path(policy, out)
    lines = ["# dbhl demo", "", f"Policy: `{shown}` ({origin}).", ""]
    src = contract.get("source", {})
    if src:
        lines += [f"Trained: task `{contract.get('task')}`, {src.get('iteration', '?')} PPO "
                  f"iterations, {src.get('env_steps', 0):,} env steps "
                  f"(run `{src.get('run', '?')}`).", ""]
    lines += _milestones(Path(policy))
    cfg = EvalConfig(episodes=args.episodes)
    sim = sim_settings(cfg.sim, contract, duration_s=cfg.duration_s, speed=cfg.speed)
    lines += [f"## Sim-to-sim (native MuJoCo, dt {sim.timestep:g} x {sim.substeps}, "
              f"{sim.duration_s:g} s at a {sim.speed:g} m/s heading command)",
              "", "The named tracks, pushes off (the milestones above give the paper's pushed "
              "flat paths).", "",
              "| track | episodes | success (x >= 4 m) | MXD (m) | falls |", "|---|---:|---:|"
              "---:|---:|"]
    reports = {}
    for track in DEMO_TRACKS:
        print(f"evaluating {shown} on {track} ({args.episodes} episodes) ...", flush=True)
        report = {**evaluate(policy, cfg, track=track), "policy": shown}
        write_outputs(report, out / "eval" / track)
        (m,) = report["results"][track].values()
        reports[track] = report
        lines.append(f"| {track} | {m['episodes']} | {m['success_rate']:.2f} ± "
                     f"{m['success_std']:.2f} | {m['mxd']:.2f} ± {m['mxd_std']:.2f} | "
                     f"{m['falls']} |")
    lines += ["", f"Per track: `eval/<track>/eval.json`, `table1.md`. Evaluation took "
              f"{sum(r['seconds'] for r in reports.values()):.0f} s.", ""]
    lines += _plots(reports, out)
    if not args.no_video:
        lines += _video(policy, out, sim.speed)
    lines += _bench(out, args.worlds)
    lines += ["## Scene files", "",
              "- `h1_2.xml`: the H1-2 on a flat floor, keyframe `home` "
              "(`python -m mujoco.viewer --mjcf h1_2.xml`)",
              "- `realworld.xml`, `realworld.png`: the robot at the start of the real-world track",
              "- `grid.png`: the 20-level narrow-terrain curriculum", ""]
    lines.append(f"Demo wall time: {time.perf_counter() - began:.0f} s.")
    (out / "README.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines[:20]))
    print(f"\ndemo report: {out / 'README.md'}")
    return 0


def _milestones(policy: Path) -> list[str]:
    """What the policy has reached, from the RESULTS.json shipped beside it (if any)."""
    path = policy / RESULTS_FILE
    if not path.is_file():
        return []
    results = json.loads(path.read_text())
    lines = ["## Milestones (docs/results.md)", ""]
    for name, m in results.get("milestones", {}).items():
        lines.append(f"- **{name}**: {'reached' if m['reached'] else 'not yet'} — {m['detail']}")
    return lines + [""]


def shown_path(policy: str | Path, out: Path) -> str:
    """A policy's path as the report and eval.json name it, never this machine's layout: the
    shipped one inside the package (dbhl/assets/...), one this demo trained relative to the
    report, any other as it was given."""
    path = Path(policy).resolve()
    for base in (out.resolve(), PACKAGE.parent):
        if path.is_relative_to(base):
            return str(path.relative_to(base))
    return str(policy)


def _scene_files(out: Path) -> None:
    from dbhl.cli.commands import _write_mjcf
    from dbhl.scene import build_scene_spec
    from dbhl.terrain import GridConfig, draw_preview, make_grid, make_track

    _write_mjcf(build_scene_spec(), str(out / "h1_2.xml"))
    track = make_track("realworld")
    _write_mjcf(build_scene_spec(track), str(out / "realworld.xml"))
    draw_preview(track, str(out / "realworld.png"), title="realworld")
    draw_preview(make_grid(GridConfig()), str(out / "grid.png"), title="curriculum grid")


def _choose_policy(args: argparse.Namespace, out: Path) -> tuple[str, str]:
    if args.policy is not None:
        return args.policy, "given with --policy"
    if args.train_minutes is None and (SHIPPED / "policy.onnx").is_file():
        return str(SHIPPED), "shipped with dbhl; its training log is beside it"
    minutes = args.train_minutes if args.train_minutes is not None else 4.0
    if minutes <= 0:
        raise DbhlError(f"--train-minutes {minutes}; allowed: > 0")
    from dbhl.learner.run import TrainingRun, TrainSettings

    run_dir = out / "train"
    print(f"no shipped policy: training dbhl for {minutes:g} minutes into {run_dir} ...")
    run = TrainingRun.resume(run_dir, max_minutes=minutes) if (run_dir / "run.json").is_file() \
        else TrainingRun.start(TrainSettings(task="dbhl", max_minutes=minutes,
                                             max_iterations=100_000), run_dir)
    run.train(progress=True, export=True)
    return str(run_dir), f"trained by this demo for {minutes:g} minutes"


def _plots(reports: dict, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(reports), figsize=(4.5 * len(reports), 3), squeeze=False)
    for ax, (track, report) in zip(axes[0], reports.items(), strict=True):
        (m,) = report["results"][track].values()
        ax.bar(["success", "MXD / 4 m"], [m["success_rate"], m["mxd"] / 4.0],
               yerr=[m["success_std"], m["mxd_std"] / 4.0], capsize=4,
               color=["tab:green", "tab:blue"])
        ax.set_ylim(0, 1.2)
        ax.set_title(track)
        ax.grid(alpha=0.3, axis="y")
    save_figure(fig, out / "tracks.png")
    return ["![success and MXD per track](tracks.png)", ""]


def _video(policy: str, out: Path, speed: float) -> list[str]:
    from dbhl.errors import DbhlError as Error
    from dbhl.viz.play import PlayConfig, run_play

    path = out / "realworld.mp4"
    try:
        res = run_play(PlayConfig(policy=policy, track="realworld", video=str(path),
                                  seconds=12.0, speed=speed, nominal=True))
    except Error as err:  # no offscreen GL on this machine: the report says so
        return [f"(no video: {err})", ""]
    return [f"Video: [`realworld.mp4`](realworld.mp4) — world 0 on the real-world track at "
            f"{speed:g} m/s in the training simulator, nominal model (no pushes), "
            f"{res.seconds:.0f} s, walked "
            f"{res.distance_x:+.2f} m, {res.falls} falls (ZMP overlay: p_csp green, ZMP red, "
            "ZML yellow).", ""]


def _bench(out: Path, worlds: int) -> list[str]:
    from dbhl.bench.physics import BenchConfig, format_table, run_physics_bench

    print("running the physics benchmark ...", flush=True)
    result = run_physics_bench(BenchConfig(num_worlds=worlds, control_steps=100))
    table = format_table(result)
    (out / "bench.md").write_text(table + "\n")
    (out / "bench.json").write_text(json.dumps(result, indent=1) + "\n")
    return ["## Physics benchmark", "", table, ""]
