"""`dbhl train` and `dbhl export`."""

from __future__ import annotations

import argparse
import signal
from pathlib import Path

from dbhl.errors import DbhlError

OVERRIDE_PREFIXES = ("env", "learner")


def add_parsers(sub: argparse._SubParsersAction) -> None:
    t = sub.add_parser(
        "train", help="train a task with PPO (reward-vector critic, symmetry loss)",
        description="Train a registered task. Any config value can be set from the command "
        "line: --env.<path> VALUE for the task (e.g. --env.rewards.weights.zmp 2.0, "
        "--env.sim.substeps 8) and --learner.<path> VALUE for the learner (e.g. "
        "--learner.algorithm.learning_rate 3e-4, --learner.actor.hidden_dims 128,64). "
        "The run directory gets run.json, config.json, TensorBoard events, checkpoints and, "
        "at the end, policy.onnx + policy.json.")
    t.add_argument("--task", default=None, help="a registered task (default dbhl)")
    t.add_argument("--num-envs", type=int, default=None, help="worlds (default: the task's)")
    t.add_argument("--max-iterations", type=int, default=None,
                   help="total PPO iterations of the run (default 1500)")
    t.add_argument("--max-minutes", type=float, default=None,
                   help="stop after this much wall time (a checkpoint is written)")
    t.add_argument("--seed", type=int, default=None, help="default 0")
    t.add_argument("--run-dir", default=None, help="default: runs/<task>/<date_time>")
    t.add_argument("--resume", default=None, metavar="RUN_OR_CHECKPOINT",
                   help="continue a run from its newest checkpoint (or the one given)")
    t.add_argument("--fork", default=None, metavar="RUN_OR_CHECKPOINT",
                   help="a new run (--run-dir) that starts where this run or checkpoint stands "
                   "(networks, optimizer, steps, curriculum) with its config changed by the "
                   "--env.<path> VALUE options (the task) and/or --learner.algorithm.<key> "
                   "VALUE (PPO's update: rate, schedule, entropy, epochs, clip ...): a change "
                   "tried on a trained policy")
    t.add_argument("--device", default=None, help="cpu (default) or cuda[:i]")
    t.add_argument("--backend", default=None,
                   help="simulator: cpu (mujoco.batch, default) or warp")
    t.add_argument("--value-heads", default=None, choices=("vector", "single"),
                   help="single: the ablation with one value head on the summed reward")
    t.add_argument("--no-export", action="store_true", help="skip policy.onnx at the end")
    t.set_defaults(func=train, accepts_overrides=True)

    c = sub.add_parser("plot", help="training curves of a run (reward, episode length, terrain "
                       "level, per-term rewards, values), or a `dbhl deploy` cycle log, as a PNG")
    c.add_argument("run", metavar="RUN_DIR_OR_DEPLOY_LOG")
    c.add_argument("--out", default=None,
                   help="default: RUN_DIR/curves.png, or the log's name with .png")
    c.set_defaults(func=plot)

    e = sub.add_parser("export", help="write policy.onnx + policy.json from a run or checkpoint")
    e.add_argument("run", metavar="RUN_OR_CHECKPOINT")
    e.add_argument("--out", required=True, help="output directory")
    e.set_defaults(func=export)


def parse_config_overrides(tokens: list[str]) -> dict[str, dict[str, str]]:
    """`--env.a.b 1 --learner.c=2` -> {"env": {"a.b": "1"}, "learner": {"c": "2"}}."""
    out: dict[str, dict[str, str]] = {p: {} for p in OVERRIDE_PREFIXES}
    i = 0
    while i < len(tokens):
        tok = tokens[i]
        head, dot, path = tok[2:].partition(".") if tok.startswith("--") else ("", "", "")
        if head not in OVERRIDE_PREFIXES or not dot or not path:
            raise DbhlError(f"unknown option {tok!r}; config values are set with "
                            f"--env.<path> VALUE or --learner.<path> VALUE")
        path, eq, value = path.partition("=")
        if not eq:
            if i + 1 >= len(tokens):
                raise DbhlError(f"{tok} needs a value")
            i += 1
            value = tokens[i]
        out[head][path] = value
        i += 1
    return out


def train(args: argparse.Namespace) -> int:
    """Train or resume; the exit status is 0, or 128 + the signal (130 for Ctrl-C, 143 for
    SIGTERM) when one stopped the run, after its checkpoint and export were written."""
    from dbhl.learner.run import TrainingRun, TrainSettings
    from dbhl.learner.runner import say

    overrides = parse_config_overrides(getattr(args, "overrides", []))
    if args.max_iterations is not None and args.max_iterations < 1:
        raise DbhlError(f"--max-iterations {args.max_iterations} is out of range; allowed: an "
                        "integer >= 1 (the run's total)")
    if args.fork:
        given = [flag for flag, v in (("--resume", args.resume), ("--num-envs", args.num_envs),
                                      ("--value-heads", args.value_heads), ("--seed", args.seed),
                                      ("--backend", args.backend)) if v is not None]
        if given:
            raise DbhlError(f"--fork keeps the source run's worlds, seed, backend and networks; "
                            f"drop {', '.join(given)} (--env.* changes the task, "
                            "--learner.algorithm.* the update)")
        if not args.run_dir:
            raise DbhlError("--fork needs --run-dir: the new run's directory")
        run = TrainingRun.fork(args.fork, args.run_dir, overrides["env"],
                               learner_overrides=overrides["learner"],
                               max_iterations=args.max_iterations,
                               max_minutes=args.max_minutes, device=args.device)
        changed = run.forked_from["changed"]
        say(f"forked {run.forked_from['run']} at iteration {run.completed_iterations} into "
            f"{run.run_dir} ({', '.join(f'{k}={v}' for k, v in changed.items())})")
        if (heads := run.runner.alg.regrown_heads) is not None:
            say(f"value heads matched by name: added {', '.join(heads[0]) or 'none'} (V = 0), "
                f"dropped {', '.join(heads[1]) or 'none'}")
    elif args.resume:
        given = [flag for flag, v in (("--num-envs", args.num_envs), ("--run-dir", args.run_dir),
                                      ("--value-heads", args.value_heads), ("--seed", args.seed),
                                      ("--backend", args.backend)) if v is not None]
        given += [f"--{p}.*" for p in OVERRIDE_PREFIXES if overrides[p]]
        if given:
            raise DbhlError(f"--resume continues a run with its own config; drop {', '.join(given)}"
                            " (only --max-iterations, --max-minutes, --device may change)")
        run = TrainingRun.resume(args.resume, task=args.task, max_iterations=args.max_iterations,
                                 max_minutes=args.max_minutes, device=args.device)
        say(f"resuming {run.run_dir} at iteration {run.completed_iterations}")
    else:
        settings = TrainSettings(
            task=args.task or "dbhl", num_envs=args.num_envs,
            seed=args.seed if args.seed is not None else TrainSettings.seed,
            max_iterations=args.max_iterations if args.max_iterations is not None
            else TrainSettings.max_iterations,
            max_minutes=args.max_minutes, device=args.device or "cpu",
            backend=args.backend or TrainSettings.backend, value_heads=args.value_heads,
            env_overrides=overrides["env"], learner_overrides=overrides["learner"])
        run = TrainingRun.start(settings, args.run_dir)
        say(f"training {settings.task} with {run.env.num_envs} worlds into {run.run_dir}")
    done = run.train(progress=True, export=not args.no_export)
    stopped = run.interrupted_by
    say(f"{done}/{run.settings.max_iterations} iterations"
        f"{f' (stopped by {signal.Signals(stopped).name})' if stopped else ''}; checkpoint "
        f"{run.runner.last_checkpoint}; TensorBoard: tensorboard --logdir {run.run_dir}")
    if not args.no_export:
        say(f"policy: {run.run_dir / 'policy.onnx'} + policy.json")
    return 128 + int(stopped) if stopped else 0


def export(args: argparse.Namespace) -> int:
    """The policy of a run or checkpoint, built on this machine's CPU from the run's own
    config.json (whatever device or backend trained it)."""
    from dbhl.files import check_writable_dir
    from dbhl.learner.checkpoint import resolve_checkpoint
    from dbhl.learner.run import TrainingRun

    run_dir, checkpoint = resolve_checkpoint(args.run)
    out = check_writable_dir(args.out)
    run = TrainingRun.resume(checkpoint, device="cpu", backend="cpu", num_envs=1, write=False)
    onnx_path, json_path = run.export(out)
    print(f"wrote {onnx_path} and {json_path} (iteration {run.completed_iterations} of "
          f"{run_dir})")
    return 0


def plot(args: argparse.Namespace) -> int:
    from dbhl.deploy.cycle_log import is_cycle_log, plot_cycle_log
    from dbhl.files import check_writable_dir
    from dbhl.learner.curves import plot_curves

    if is_cycle_log(args.run):
        out = Path(args.out or Path(args.run).with_suffix(".png"))
        check_writable_dir(out.parent, "the directory of --out")
        path = plot_cycle_log(args.run, out)
        print(f"wrote {path}")
        return 0
    if not Path(args.run, "config.json").is_file():
        raise DbhlError(f"{args.run!r} is not a dbhl run directory (no config.json) nor a "
                       "deployment log")
    out = Path(args.out or Path(args.run) / "curves.png")
    check_writable_dir(out.parent, "the directory of --out")
    path = plot_curves(args.run, out)
    print(f"wrote {path}")
    return 0
