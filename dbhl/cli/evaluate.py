"""`dbhl eval`: sim-to-sim evaluation of an exported policy (policy.onnx + policy.json)."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from dbhl.errors import DbhlError
from dbhl.files import check_writable_dir

PACKAGE_DIR = Path(__file__).resolve().parents[1]  # the installed dbhl package
FALLBACK_OUT = Path("out") / "eval"  # relative to the working directory


def add_parser(sub: argparse._SubParsersAction) -> None:
    e = sub.add_parser(
        "eval", help="sim-to-sim evaluation of policy.onnx + policy.json (the paper's Table I)",
        description="Run an exported policy in native MuJoCo the way a robot runs it (its own "
        "observation builder from joint and IMU readings, onnxruntime), on the paper's hard "
        "settings: narrow flat path with pushes (0.6 m/s), slope 0.2, stairs 0.08 m, at widths "
        "0.25/0.30/0.35 m; 100 episodes of 25 s at 0.3 m/s (dt 0.002 x 10). Writes eval.json, "
        "table1.md and width.png into --out.")
    e.add_argument("policy", help="a policy directory (policy.onnx + policy.json) or either file")
    e.add_argument("--out", default=None,
                   help="output directory (default: <policy>/eval; ./out/eval/<policy name> "
                   "when the policy is inside the installed package or its directory is not "
                   "writable)")
    e.add_argument("--episodes", type=int, default=None,
                   help="per setting (default 100; --speed-map 4 per command)")
    e.add_argument("--duration", type=float, default=None, help="s (default 25; --sim train 20)")
    e.add_argument("--speed", type=float, default=None,
                   help="heading command m/s (default 0.3; --sim train 0.5)")
    e.add_argument("--widths", type=float, nargs="+", default=None, metavar="W",
                   help="path widths in m (default 0.25 0.30 0.35)")
    e.add_argument("--terrains", nargs="+", default=None, metavar="T",
                   help="flat slope stairs (default all three); also planar (open ground)")
    e.add_argument("--push", type=float, default=0.6, metavar="V",
                   help="max push velocity (m/s) on flat; 0: no pushes (default 0.6)")
    e.add_argument("--track", default=None,
                   help="one named track instead (e.g. realworld; dbhl terrain --list)")
    e.add_argument("--sim", default=None, choices=("eval", "train"),
                   help="eval: dt 0.002 x 10 (Unitree's sim-to-sim, the default); train: the "
                   "policy's own (the default of --speed-map)")
    e.add_argument("--latency-ms", type=float, default=0.0, metavar="L",
                   help="observation-to-action latency: each PD target is applied L ms after "
                   "the observation it comes from, rounded to whole physics steps (0 to 100; "
                   "default 0)")
    e.add_argument("--start-noise", type=float, default=0.0, metavar="R",
                   help="uniform noise of +-R rad on every joint angle at spawn (0 to 0.5; "
                   "default 0)")
    e.add_argument("--leg-collision", action="store_true",
                   help="the legs' collision shapes (thigh, shank, foot) collide with each other, "
                   "so a swing foot cannot pass through the stance foot (default: they pass)")
    e.add_argument("--leg-gap", action="store_true",
                   help="also measure how close the two legs' collision shapes come (MuJoCo's "
                   "distance sensors): the share of upright control steps with them "
                   "overlapping and the deepest overlap, per setting")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--json", action="store_true", help="print the results as JSON")
    e.add_argument("--push-test", action="store_true",
                   help="the paper's Fig. 5: a lateral push of 0.6 m/s at t = 0.1 s on the "
                   "narrow flat path; ZMP distance over time (+ snapshots)")
    e.add_argument("--compare", nargs="*", default=[], metavar="POLICY",
                   help="--push-test: more policies on the same plot")
    e.add_argument("--no-snapshots", action="store_true", help="--push-test without renders")
    e.add_argument("--kick-sweep", nargs="*", type=float, default=None, metavar="V",
                   help="one sideways kick of each size V (default 0.1 to 0.6 m/s) after 3 s of "
                   "walking, --episodes phases each (default 8): how far the centre of mass "
                   "travels against the inverted pendulum's capture offset, on open ground and "
                   "on each of --widths if given; writes kicks.json")
    e.add_argument("--speed-map", nargs="*", type=float, default=None, metavar="V",
                   help="velocity tracking instead: the forward speed walked on open ground at "
                   "each heading command V (default 0 0.2 0.3 0.4 0.5 0.7 1.0 m/s; training sim "
                   "unless --sim eval, 20 s unless --duration, the first 5 s not counted)")
    e.set_defaults(func=evaluate)


def evaluate(args: argparse.Namespace) -> int:
    from dbhl.eval.evaluate import evaluate as run
    from dbhl.eval.evaluate import push_test, write_outputs
    from dbhl.eval.settings import EXTRA_TERRAINS, TERRAINS, EvalConfig, PushConfig
    from dbhl.runtime.contract import load_policy
    from dbhl.terrain.tracks import track_names

    load_policy(args.policy)  # a missing or mismatched policy fails here, in one line
    out = Path(args.out) if args.out else default_out(args.policy)
    if args.episodes is not None and args.episodes < 1:
        raise DbhlError(f"--episodes {args.episodes}; allowed: >= 1")
    if args.leg_gap and (args.speed_map is not None or args.kick_sweep is not None
                         or args.push_test):
        raise DbhlError("--leg-gap applies to the settings' evaluation, not to --speed-map, "
                        "--kick-sweep or --push-test")
    if args.speed_map is not None:
        return _speed_map(args, out)
    if args.kick_sweep is not None:
        return _kick_sweep(args, out)
    args.episodes = args.episodes or 100
    args.sim = args.sim or "eval"
    if args.push_test:
        if args.latency_ms or args.start_noise:
            raise DbhlError("--latency-ms and --start-noise apply to the settings' evaluation, "
                            "not to --push-test")
        for other in args.compare:
            load_policy(other)
        width = args.widths[0] if args.widths else 0.30
        check_writable_dir(out)
        traces = push_test([args.policy, *args.compare], out, width=width,
                           snapshots=not args.no_snapshots, sim_name=args.sim,
                           leg_collision=args.leg_collision)
        for name, tr in traces.items():
            upright = [v for v in tr["zmp_distance"] if v is not None]
            peak = max(upright) if upright else float("nan")
            state = f"fell at {tr['fall_time']:.2f} s" if tr["fell"] else "stood"
            print(f"{name}: {state}, "
                  f"peak ZMP distance {peak:.3f} m")
        print(f"wrote {out / 'push_zmp.png'} and {out / 'push.json'}")
        return 0
    if args.track is not None and args.track not in track_names():
        raise DbhlError(f"unknown track {args.track!r}; allowed: {', '.join(track_names())}")
    for t in args.terrains or ():
        if t not in TERRAINS + EXTRA_TERRAINS:
            raise DbhlError(f"unknown terrain {t!r}; allowed: "
                            f"{', '.join(TERRAINS + EXTRA_TERRAINS)}")
    kw = {k: v for k, v in (("terrains", tuple(args.terrains or ())),
                            ("widths", tuple(args.widths or ()))) if v}
    cfg = EvalConfig(episodes=args.episodes, sim=args.sim, duration_s=args.duration,
                     speed=args.speed, seed=args.seed, latency_ms=args.latency_ms,
                     start_noise=args.start_noise, leg_collision=args.leg_collision,
                     leg_gap=args.leg_gap, push=PushConfig(max_velocity=args.push), **kw)
    check_writable_dir(out)  # before the evaluation, not after it
    report = run(args.policy, cfg, track=args.track, progress=not args.json)
    paths = write_outputs(report, out)
    if args.json:
        print(json.dumps(report["results"]))
    else:
        print((out / "table1.md").read_text())
        print(f"wrote {paths['json']}, {paths['table']}, {paths['plot']} "
              f"({report['seconds']:.0f} s)")
    return 0


def _speed_map(args: argparse.Namespace, out: Path) -> int:
    from dbhl.eval.tracking import DEFAULT_COMMANDS, format_speed_map, speed_map, write_speed_map

    commands = tuple(args.speed_map) or DEFAULT_COMMANDS
    bad = [v for v in commands if not -2.0 <= v <= 2.0]
    if bad:
        raise DbhlError(f"--speed-map {bad[0]}; allowed: commands in [-2, 2] m/s")
    check_writable_dir(out)
    result = speed_map(args.policy, commands, episodes=args.episodes or 4,
                       duration_s=args.duration or 20.0,
                       sim=args.sim or "train", seed=args.seed,
                       leg_collision=args.leg_collision)
    paths = write_speed_map(result, out)
    print(format_speed_map(result))
    print(f"wrote {', '.join(str(p) for p in paths)}")
    return 0


def _kick_sweep(args: argparse.Namespace, out: Path) -> int:
    from dbhl.eval.kicks import DEFAULT_KICKS, format_kick_sweep, kick_sweep
    from dbhl.eval.settings import EvalConfig
    from dbhl.files import write_json

    kicks = tuple(args.kick_sweep) or DEFAULT_KICKS
    bad = [v for v in kicks if not 0.0 < v <= 3.0]
    if bad:
        raise DbhlError(f"--kick-sweep {bad[0]}; allowed: kicks in (0, 3] m/s")
    if args.track is not None or args.terrains:
        raise DbhlError("--kick-sweep runs on open ground and the flat paths of --widths; "
                        "--track and --terrains do not apply")
    if args.latency_ms or args.start_noise or args.push_test or args.duration is not None:
        raise DbhlError("--latency-ms, --start-noise, --push-test and --duration do not apply "
                        "to --kick-sweep (3 s of walking, the kick, 2 s after it)")
    if args.widths:
        EvalConfig(widths=tuple(args.widths))  # their range checked as for the evaluation
    check_writable_dir(out)
    sweeps = []
    for width in (None, *(args.widths or ())):
        sweeps.append(kick_sweep(args.policy, kicks, width=width, phases=args.episodes or 8,
                                 speed=args.speed if args.speed is not None else 0.3,
                                 sim_name=args.sim or "eval",
                                 leg_collision=args.leg_collision))
        print(format_kick_sweep(sweeps[-1]) + "\n")
    write_json(out / "kicks.json", {"policy": str(args.policy), "sweeps": sweeps})
    print(f"wrote {out / 'kicks.json'}")
    return 0


def default_out(policy: str | os.PathLike) -> Path:
    """<policy dir>/eval, or ./out/eval/<policy dir name> where the policy lies inside the
    installed dbhl package (the shipped policy) or its directory cannot be written."""
    path = Path(policy)
    policy_dir = path if path.is_dir() else path.parent
    inside = policy_dir.resolve().is_relative_to(PACKAGE_DIR)
    target = policy_dir / "eval"
    if inside or not _writable(target if target.is_dir() else policy_dir):
        return FALLBACK_OUT / (policy_dir.resolve().name or "policy")
    return target


def _writable(directory: Path) -> bool:
    try:
        check_writable_dir(directory)
    except DbhlError:
        return False
    return True
