"""`dbhl` command line: one subcommand per job; bad input ends in one line, never a traceback."""

from __future__ import annotations

import argparse
import sys

from dbhl.cli import commands, demo, deploy, evaluate, experiment, train
from dbhl.errors import DbhlError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="dbhl", description=__doc__)
    p.add_argument("--version", action="version", version=f"dbhl {_version()}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    m = sub.add_parser("model", help="write the robot on a flat floor as a self-contained MJCF")
    m.add_argument("--out", required=True, help="output .xml path")
    m.add_argument("--robot", default="h1_2")
    m.set_defaults(func=commands.model)

    t = sub.add_parser("terrain", help="write a terrain scene (MJCF) and/or a preview picture")
    which = t.add_mutually_exclusive_group()
    which.add_argument("--track", help="a named evaluation track (see --list)")
    which.add_argument("--grid", action="store_true", help="the training curriculum grid")
    t.add_argument("--out", help="write the robot standing at the start of the terrain (.xml)")
    t.add_argument("--preview", help="write a top + side view (.png)")
    t.add_argument("--list", action="store_true", help="list the named tracks")
    t.add_argument("--robot", default="h1_2")
    t.set_defaults(func=commands.terrain)

    b = sub.add_parser("bench", help="physics throughput against the bare mujoco.batch floor")
    b.add_argument("--worlds", type=int, default=512)
    b.add_argument("--control-steps", type=int, default=None,
                   help="timed control steps per loop (default 200)")
    b.add_argument("--threads", type=int, default=0, help="0: all cores")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.add_argument("--task", help="bench the full task NAME instead of the bare physics")
    b.add_argument("--train", action="store_true",
                   help="bench PPO training end to end (default CPU learner) on --task "
                   "(default dbhl)")
    b.add_argument("--iterations", type=int, default=3, help="--train: timed iterations")
    b.set_defaults(func=commands.bench)

    demo.add_parser(sub)

    pl = sub.add_parser(
        "play", help="step a task with a policy: MuJoCo's viewer, or an mp4 with --video",
        description="Step a task with a policy and watch world 0 in real time in MuJoCo's "
        "passive viewer (needs a display), or record it offscreen to an mp4 (50 fps). Overlay: "
        "support centre p_csp green, ZMP red, zero-moment line yellow. "
        "--policy zero holds the default pose through the PD and falls within ~1-2 s (the "
        "training gains cannot hold a stand): that is expected.")
    pl.add_argument("--task", default="dbhl", help="a registered task (default dbhl)")
    pl.add_argument("--policy", default="zero",
                    help="zero (default-pose targets), random (Gaussian actions, std 0.5), or an "
                    "exported policy (a directory with policy.onnx + policy.json): its task is "
                    "played at a fixed heading command (--speed, default 0.5 m/s)")
    pl.add_argument("--speed", type=float, default=None,
                    help="fixed heading command in m/s (default: the task's random commands; "
                    "0.5 for an exported policy)")
    pl.add_argument("--video", help="record offscreen to this .mp4 instead of the viewer")
    pl.add_argument("--track", help="a named track (dbhl terrain --list); default: the grid")
    pl.add_argument("--seconds", type=float, default=10.0, help="simulated time (default 10)")
    pl.add_argument("--worlds", type=int, default=1, help="worlds stepped; world 0 is shown")
    pl.add_argument("--leg-collision", action="store_true",
                    help="the legs' collision shapes collide with each other, as dbhl eval "
                    "--leg-collision (default: as the task's config, where they pass)")
    pl.add_argument("--nominal", action="store_true",
                    help="the nominal model: no pushes and no other domain randomization, as "
                    "dbhl eval's named tracks (default: the task's, pushes at full strength)")
    pl.add_argument("--seed", type=int, default=0)
    pl.add_argument("--width", type=int, default=640, help="video width (px)")
    pl.add_argument("--height", type=int, default=480, help="video height (px)")
    pl.set_defaults(func=commands.play)

    train.add_parsers(sub)
    evaluate.add_parser(sub)
    experiment.add_parser(sub)
    deploy.add_parsers(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra and not getattr(args, "accepts_overrides", False):
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    args.overrides = extra
    try:
        return int(args.func(args) or 0)
    except DbhlError as err:
        print(f"dbhl {args.command}: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # the system refused (a file, a directory, a device): one line
        where = f": {err.filename!r}" if getattr(err, "filename", None) else ""
        print(f"dbhl {args.command}: error: {err.strerror or err}{where}", file=sys.stderr)
        return 1


def _version() -> str:
    """The installed package's version (its metadata), else "unknown" (a source tree)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("dbhl")
    except PackageNotFoundError:
        return "unknown"


if __name__ == "__main__":
    sys.exit(main())
