"""`dbhl experiment table1 | ablation zmp|vectorization|action-noise`."""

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
    x.add_argument("which", choices=("table1", "ablation"))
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
    x.set_defaults(func=experiment)


def experiment(args: argparse.Namespace) -> int:
    from dbhl.experiments import ABLATIONS, ExperimentConfig, quick_config, run_experiment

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
