"""What each subcommand does; parsing lives in main.py."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from dbhl.errors import DbhlError


def _write_mjcf(spec, out: str) -> Path:
    path = Path(out)
    if path.suffix != ".xml":
        raise DbhlError(f"--out {out!r} must end in .xml")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(spec.to_xml())
    return path


def _terrain(args: argparse.Namespace):
    from dbhl.terrain import GridConfig, make_grid, make_track

    if args.grid:
        return make_grid(GridConfig())
    if args.track:
        return make_track(args.track)
    return None


def model(args: argparse.Namespace) -> int:
    from dbhl.scene import build_scene_spec

    path = _write_mjcf(build_scene_spec(robot=args.robot), args.out)
    print(f"wrote {path}  (view: python -m mujoco.viewer --mjcf {path})")
    return 0


def terrain(args: argparse.Namespace) -> int:
    from dbhl.terrain import draw_preview, track_names

    if args.list:
        print("\n".join(track_names()))
        return 0
    if not (args.out or args.preview):
        raise DbhlError("nothing to do: give --out SCENE.xml and/or --preview PICTURE.png")
    if not (args.track or args.grid):
        raise DbhlError(f"give --track NAME (one of: {', '.join(track_names())}) or --grid")
    ter = _terrain(args)
    if args.out:
        from dbhl.scene import build_scene_spec

        path = _write_mjcf(build_scene_spec(ter, robot=args.robot), args.out)
        print(f"wrote {path}  (view: python -m mujoco.viewer --mjcf {path})")
    if args.preview:
        if not args.preview.endswith(".png"):
            raise DbhlError(f"--preview {args.preview!r} must end in .png")
        Path(args.preview).parent.mkdir(parents=True, exist_ok=True)
        draw_preview(ter, args.preview, title=args.track or "curriculum grid")
        print(f"wrote {args.preview}")
    return 0


def bench(args: argparse.Namespace) -> int:
    from dbhl.bench.physics import BenchConfig, format_table, run_physics_bench

    if args.worlds < 1:
        raise DbhlError(f"--worlds {args.worlds} is out of range; allowed: an integer >= 1")
    if args.train:
        from dbhl.bench.train import TrainBenchConfig, format_train_table, run_train_bench
        from dbhl.task.registry import make_task_config

        make_task_config(args.task or "dbhl")
        if args.iterations < 1:
            raise DbhlError(f"--iterations {args.iterations} is out of range; allowed: >= 1")
        result = run_train_bench(TrainBenchConfig(task=args.task or "dbhl",
                                                  num_worlds=args.worlds,
                                                  iterations=args.iterations))
        print(json.dumps(result) if args.json else format_train_table(result))
        return 0
    if args.task:
        from dbhl.bench.task import TaskBenchConfig, format_task_table, run_task_bench
        from dbhl.task.registry import make_task_config

        make_task_config(args.task)  # an unknown name fails here, in one line
        result = run_task_bench(TaskBenchConfig(task=args.task, num_worlds=args.worlds))
        print(json.dumps(result) if args.json else format_task_table(result))
        return 0
    if args.control_steps is not None and args.control_steps < 1:
        raise DbhlError(f"--control-steps {args.control_steps} is out of range; allowed: >= 1")
    cfg = BenchConfig(num_worlds=args.worlds, nthread=args.threads)
    if args.control_steps is not None:
        cfg = dataclasses.replace(cfg, control_steps=args.control_steps)
    result = run_physics_bench(cfg)
    print(json.dumps(result) if args.json else format_table(result))
    return 0


def play(args: argparse.Namespace) -> int:
    """Step a task with a policy; show world 0 in the viewer or record an mp4."""
    from dbhl.viz.gl import choose_gl_backend, import_mujoco

    choose_gl_backend()  # before mujoco is imported: egl when there is no display
    import_mujoco()
    from dbhl.viz.play import PlayConfig, run_play, summary

    cfg = PlayConfig(task=args.task, policy=args.policy, video=args.video, track=args.track,
                     seconds=args.seconds, worlds=args.worlds, seed=args.seed,
                     width=args.width, height=args.height, speed=args.speed,
                     leg_collision=args.leg_collision, nominal=args.nominal)
    print(summary(run_play(cfg)))
    return 0
