"""`dbhl experiment table1 | ablation zmp|vectorization|action-noise | walk`."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from dbhl.errors import DbhlError


def add_parser(sub: argparse._SubParsersAction) -> None:
    x = sub.add_parser(
        "experiment", help="the paper's Table I or an ablation: train + evaluate per arm/seed",
        description="Train (or take --runs of) every arm of an experiment for each seed, "
        "evaluate each sim-to-sim and write the table and figures over seeds. Runs in stages "
        "into --out; running the same command again skips finished stages and resumes "
        "interrupted training runs from their checkpoints. On a 2-core CPU the full version "
        "takes days; --quick runs a tiny one in a minute.")
    x.add_argument("which", choices=("table1", "ablation", "walk"),
                   help="walk: the time-to-walk protocol (env steps until an arm walks)")
    x.add_argument("kind", nargs="?", default=None,
                   help="for ablation: zmp, vectorization or action-noise")
    x.add_argument("--seeds", type=int, default=3)
    x.add_argument("--out", default=None, help="default: experiments/<name>")
    x.add_argument("--runs", nargs="+", default=[], metavar="ARM=RUN_DIR",
                   help='already trained runs, e.g. "DBHL=runs/dbhl/a" (repeat an arm for seeds)')
    x.add_argument("--num-envs", type=int, default=None)
    x.add_argument("--max-iterations", type=int, default=1500)
    x.add_argument("--max-minutes", type=float, default=None, help="per training run")
    x.add_argument("--episodes", type=int, default=None, help="evaluation episodes per setting")
    x.add_argument("--quick", action="store_true", help="a tiny version (tests, dry runs)")
    w = x.add_argument_group("walk")
    w.add_argument("--arms", nargs="+", default=["defaults"], metavar="NAME=OVERRIDES",
                   help="arms to train from scratch: NAME or NAME='env.rewards.weights.zmp=0.5 "
                   "learner.algorithm.entropy_coef=0.005' (default: the task's defaults)")
    w.add_argument("--env-steps", type=float, default=20e6, help="budget per arm and seed")
    w.add_argument("--eval-every", type=float, default=2e6, help="env steps between evaluations")
    w.add_argument("--first-seed", type=int, default=0, help="seeds first .. first + --seeds - 1")
    x.set_defaults(func=experiment)

    li = sub.add_parser(
        "lineage", help="a training lineage's record: its segments and their evaluation",
        description="Copy RUN's segments (segments.json: one per start or resume) into the "
        "lineage record and evaluate the run's exported policy with the fixed suite (walk, "
        "walk at 0.3 m/s, walk with 10 ms latency and start noise, stand, flat 0.35 and 0.30 m "
        "with pushes, the real-world track, and those three again with the legs colliding; the "
        "nine Table I settings with and without latency once it walks, or with --full). Results "
        "go to the newest segment.")
    li.add_argument("run", help="the lineage's run directory")
    li.add_argument("--record", default=None, help="default: RUN/LINEAGE.json")
    li.add_argument("--episodes", type=int, default=None,
                    help="episodes per setting (default: 20 walk, 10 stand, 100 narrow)")
    li.add_argument("--full", action="store_true",
                    help="the nine Table I settings even before it walks")
    li.add_argument("--no-eval", action="store_true", help="only copy the segments")
    li.add_argument("--notes", default=None, help="a note stored with the newest segment")
    li.add_argument("--markdown", action="store_true",
                    help="print the record as markdown tables (training, evaluation)")
    li.add_argument("--policy", default=None,
                    help="the export to evaluate (default: RUN's own policy.json); it must be "
                    "the newest segment's last iteration")
    li.set_defaults(func=lineage)

    sh = sub.add_parser(
        "ship", help="make a lineage's newest evaluated export the package's policy",
        description="Compare the newest segment's evaluation (LINEAGE.json) with the shipped "
        "policy's RESULTS.json setting by setting (the shipped one is evaluated on any setting "
        "it lacks), refuse a regression unless --accept-regression gives the reason, then "
        "copy policy.onnx/json and write RESULTS.json (milestones, comparison) and TRAINING.md.")
    sh.add_argument("lineage", help="the lineage's run directory (with LINEAGE.json)")
    sh.add_argument("--to", default=None,
                    help="the policy directory to replace (default: the package's dbhl policy)")
    sh.add_argument("--accept-regression", default=None, metavar="REASON",
                    help="ship although some setting got worse; REASON is kept in RESULTS.json")
    sh.set_defaults(func=ship)

    ep = sub.add_parser(
        "episodes", help="why a run's training episodes end, by command, tile and level",
        description="Load a run (or checkpoint) as a resume would, restart every world's "
        "episode at the run's training level, step its deterministic actor and tabulate the "
        "ended episodes by forward and lateral command, tile kind and terrain level: length, "
        "distance walked, share of each termination reason and of terrain-level moves up and "
        "down (dbhl.experiments.episodes).")
    ep.add_argument("run", metavar="RUN_OR_CHECKPOINT")
    ep.add_argument("--steps", type=int, default=1000,
                    help="control steps (default 1000: 20 s, every world ends one episode)")
    ep.add_argument("--push", type=float, default=None, metavar="V",
                    help="the pushes' linear range ±V m/s for the census (default: the run's; "
                         "scaled by the training level like training's)")
    ep.add_argument("--angular-push", type=float, default=None, metavar="W",
                    help="the pushes' angular range ±W rad/s (default: the run's); --push 0 "
                         "--angular-push 0 switches the pushes off")
    ep.add_argument("--push-interval", type=float, default=None, metavar="S",
                    help="the mean time between pushes in s for the census (default: the run's)")
    ep.add_argument("--randomization-off", nargs="+", default=[], metavar="ROW",
                    help="Table II rows to switch off for the census, as the task's "
                         "randomization config names them (e.g. push torque_rfi), or all "
                         "(default: none, the run's randomization)")
    ep.add_argument("--json", default=None, metavar="FILE", help="also write the census here")
    ep.set_defaults(func=episodes)


def experiment(args: argparse.Namespace) -> int:
    from dbhl.experiments import ABLATIONS, ExperimentConfig, quick_config, run_experiment

    if args.which == "walk":
        return walk(args)

    if args.which == "ablation":
        if args.kind not in ABLATIONS:
            raise DbhlError(f"ablation {args.kind!r}; allowed: {', '.join(ABLATIONS)}")
        name = args.kind
    else:
        if args.kind is not None:
            raise DbhlError(f"table1 takes no kind (got {args.kind!r})")
        name = "table1"
    out = Path(args.out or f"experiments/{name}")
    runs: dict[str, list[str]] = {}
    for item in args.runs:
        arm, sep, path = item.partition("=")
        if not sep or not path:
            raise DbhlError(f"--runs {item!r}; allowed: ARM=RUN_DIR")
        runs.setdefault(arm, []).append(path)
    if args.quick:
        cfg = replace(quick_config(name, out), runs=runs)
    else:
        cfg = ExperimentConfig(name=name, out=out, seeds=args.seeds, num_envs=args.num_envs,
                               max_iterations=args.max_iterations,
                               max_minutes=args.max_minutes, runs=runs)
    if args.episodes is not None:
        cfg = replace(cfg, eval=replace(cfg.eval, episodes=args.episodes))
    result = run_experiment(cfg)
    print((out / "table.md").read_text())
    print(f"{name}: {result['seconds']:.0f} s; outputs in {out}")
    return 0


def walk(args: argparse.Namespace) -> int:
    from dbhl.experiments.runner import QUICK_LEARNER
    from dbhl.experiments.walk import WalkConfig, parse_arm, run_walk

    if args.kind is not None or args.runs:
        raise DbhlError("walk trains its arms from scratch: it takes no kind and no --runs")
    out = Path(args.out or "experiments/walk")
    arms = tuple(parse_arm(a) for a in args.arms)
    if args.quick:
        cfg = WalkConfig(out=out, arms=arms, seeds=1, env_steps=2 * 4 * 4, eval_every=4 * 4,
                         num_envs=4, episodes=1, duration_s=1.0,
                         base_learner_overrides=dict(QUICK_LEARNER))
    else:
        cfg = WalkConfig(out=out, arms=arms, seeds=args.seeds, first_seed=args.first_seed,
                         env_steps=args.env_steps,
                         eval_every=args.eval_every, num_envs=args.num_envs,
                         max_minutes=args.max_minutes, episodes=args.episodes or 10)
    run_walk(cfg)
    print((out / "walk.md").read_text())
    print(f"outputs in {out}: walk.json, walk.md, walk.png")
    return 0


def ship(args: argparse.Namespace) -> int:
    from dbhl.cli.demo import SHIPPED
    from dbhl.experiments.ship import ship as ship_policy

    if args.accept_regression is not None and not args.accept_regression.strip():
        raise DbhlError("--accept-regression needs a reason")
    shipped = ship_policy(args.lineage, args.to or SHIPPED,
                          accept_regression=args.accept_regression)
    for name, m in shipped["milestones"].items():
        print(f"{name}: {'reached' if m['reached'] else 'not yet'}")
    return 0


def lineage(args: argparse.Namespace) -> int:
    from dbhl.experiments.lineage import update_lineage

    if args.episodes is not None and args.episodes < 1:
        raise DbhlError(f"--episodes {args.episodes}; allowed: >= 1")
    record = update_lineage(args.run, args.record, evaluate=not args.no_eval,
                            episodes=args.episodes, full=args.full, notes=args.notes,
                            policy=args.policy)
    last = record["segments"][-1]
    if args.markdown:
        from dbhl.experiments.lineage import markdown_tables

        print(markdown_tables(record))
    print(f"{len(record['segments'])} segments, {record['env_steps']:,} env steps; newest: "
          f"iterations {last['start_iteration']}-{last['end_iteration']}, milestones "
          f"{last.get('milestones', {})}")
    return 0


def episodes(args: argparse.Namespace) -> int:
    from dbhl.experiments.episodes import episode_census, format_census
    from dbhl.files import check_writable_dir, write_json
    from dbhl.task.randomization import ROWS

    if args.steps < 1:
        raise DbhlError(f"--steps {args.steps}; allowed: >= 1")
    if args.json:
        check_writable_dir(Path(args.json).parent, "the directory of --json")
    off = ROWS if "all" in args.randomization_off else tuple(args.randomization_off)
    census = episode_census(args.run, steps=args.steps, push=args.push,
                            angular_push=args.angular_push, push_interval=args.push_interval,
                            randomization_off=off)
    print(format_census(census))
    if args.json:
        write_json(args.json, census)
    return 0
