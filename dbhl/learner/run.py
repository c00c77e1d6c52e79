"""A training run: a directory with its recipe, resolved config, TensorBoard events, checkpoints
and, at the end, the exported policy.

    runs/<task>/<YYYY-mm-dd_HH-MM-SS>/
        run.json        the recipe: task name, settings, overrides (what `--resume` rebuilds from)
        config.json     the resolved task and learner configs, for reading
        events.out.*    TensorBoard (rsl-rl's scalars + per-term rewards + per-head values)
        model_<it>.pt   checkpoints (atomic; the newest few are kept)
        policy.onnx     the actor (observation normalizer included), written at the end
        policy.json     its contract (dbhl.export)

A run is rebuilt from `run.json`, not from pickled objects, so a resume checks that the
rebuilt config equals the stored one and says so when the code's defaults changed since.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dbhl.errors import DbhlError, check_choice, check_range
from dbhl.files import write_json
from dbhl.learner.checkpoint import resolve_checkpoint
from dbhl.learner.config import VALUE_HEADS, LearnerConfig, default_learner_config
from dbhl.learner.runner import VectorOnPolicyRunner, distributed_rank
from dbhl.overrides import apply_overrides

RUN_FORMAT = "dbhl-run/1"
RUN_FILE = "run.json"
CONFIG_FILE = "config.json"
DEVICES = ("cpu", "cuda")
BACKENDS = ("cpu", "warp")


@dataclass(frozen=True)
class TrainSettings:
    """What `dbhl train` was asked; `run.json` stores exactly this."""

    task: str = "dbhl"
    num_envs: int | None = None  # None: the task's default
    max_iterations: int = 1500  # total iterations of the run (a resume finishes the same total)
    seed: int = 0
    device: str = "cpu"
    backend: str = "cpu"
    max_minutes: float | None = None  # stop (and save) after this much wall time
    value_heads: str | None = None  # shortcut for learner.algorithm.value_heads
    env_overrides: dict[str, str] = field(default_factory=dict)  # dotted TaskConfig paths
    learner_overrides: dict[str, str] = field(default_factory=dict)  # dotted LearnerConfig paths

    def __post_init__(self) -> None:
        from dbhl.task.registry import task_names

        check_choice("task", self.task, tuple(task_names()))
        check_choice("device", self.device.split(":")[0], DEVICES)
        check_choice("backend", self.backend, BACKENDS)
        check_range("max_iterations", self.max_iterations, 1, 10**9)
        if self.num_envs is not None:
            check_range("num_envs", self.num_envs, 1, 10**7)
        if self.max_minutes is not None:
            check_range("max_minutes", self.max_minutes, 0.0, 1e7, low_open=True)
        if self.value_heads is not None:
            check_choice("value_heads", self.value_heads, VALUE_HEADS)


def build_configs(s: TrainSettings) -> tuple[Any, LearnerConfig]:
    """(TaskConfig, LearnerConfig) for the settings; bad override paths/types are DbhlErrors."""
    from dbhl.task.registry import make_task_config

    top = {"seed": s.seed, **({"num_envs": s.num_envs} if s.num_envs is not None else {})}
    try:
        task_cfg = apply_overrides(make_task_config(s.task, **top), s.env_overrides)
    except DbhlError as err:
        raise DbhlError(f"--env override: {err}") from None
    learner = default_learner_config(s.device)
    if s.value_heads is not None:
        learner = apply_overrides(learner, {"algorithm.value_heads": s.value_heads})
    try:
        learner = apply_overrides(learner, s.learner_overrides)
    except DbhlError as err:
        raise DbhlError(f"--learner override: {err}") from None
    return task_cfg, learner


def resolved_config(task_cfg: Any, learner: LearnerConfig) -> dict[str, Any]:
    return {"env": _jsonable(dataclasses.asdict(task_cfg)), "learner": _jsonable(
        learner.to_rsl_rl())}


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    return obj


def default_run_dir(task: str, root: str | os.PathLike = "runs") -> Path:
    return Path(root) / task / time.strftime("%Y-%m-%d_%H-%M-%S")


def read_run(run_dir: str | os.PathLike) -> TrainSettings:
    """The settings stored in a run directory's `run.json`."""
    path = Path(run_dir) / RUN_FILE
    if not path.is_file():
        raise DbhlError(f"{str(run_dir)!r} is not a dbhl run directory (no {RUN_FILE})")
    try:
        data = json.loads(path.read_text())
        if data.get("format") != RUN_FORMAT:
            raise DbhlError(f"{path} has format {data.get('format')!r}; allowed: {RUN_FORMAT}")
        return TrainSettings(**data["settings"])
    except (json.JSONDecodeError, KeyError, TypeError) as err:
        raise DbhlError(f"{path} is corrupt ({err})") from err


class TrainingRun:
    """The env, the runner and the run directory of one training run."""

    def __init__(self, settings: TrainSettings, run_dir: str | os.PathLike, *,
                 checkpoint: Path | None = None, write: bool = True, verbose: bool = False
                 ) -> None:
        from dbhl.task.env import DbhlEnv

        self.settings = settings
        self.run_dir = Path(run_dir)
        self.rank, world = distributed_rank()
        self.task_cfg, self.learner_cfg = build_configs(settings)
        device = settings.device
        if world > 1:  # torchrun: each rank its own worlds, seed and GPU; rank 0 writes
            self.task_cfg = dataclasses.replace(self.task_cfg, seed=settings.seed + self.rank)
            if device.startswith("cuda"):
                device = f"cuda:{int(os.getenv('LOCAL_RANK', '0'))}"
            write = write and self.rank == 0
        config = resolved_config(self.task_cfg, self.learner_cfg)
        # the env first: a start that fails on bad input (device, backend, terrain) leaves no
        # run directory behind to block the corrected retry
        self.env = DbhlEnv(self.task_cfg, device=device, backend=settings.backend)
        if write:
            self._write_recipe(config, self.run_dir / CONFIG_FILE,
                               resuming=checkpoint is not None)
        train_cfg = self.learner_cfg.to_rsl_rl()
        train_cfg["run_name"] = self.run_dir.name
        quiet = contextlib.nullcontext() if verbose else contextlib.redirect_stdout(
            io.StringIO())  # rsl-rl prints its resolved observation groups
        with quiet:
            self.runner = VectorOnPolicyRunner(self.env, train_cfg,
                                               log_dir=str(self.run_dir) if write else None,
                                               device=device, verbose=verbose)
        self.write = write
        if checkpoint is not None:
            self.runner.load(str(checkpoint))
            self.runner.last_checkpoint = checkpoint

    def _write_recipe(self, config: dict, config_path: Path, *, resuming: bool) -> None:
        if resuming and config_path.is_file():
            stored = json.loads(config_path.read_text())
            if stored != json.loads(json.dumps(config)):
                print(f"warning: {config_path} differs from the config rebuilt from {RUN_FILE} "
                      "(the code's defaults changed since the run started); resuming with the "
                      "rebuilt one")
        self.run_dir.mkdir(parents=True, exist_ok=True)
        write_json(self.run_dir / RUN_FILE, {"format": RUN_FORMAT,
                                             "settings": dataclasses.asdict(self.settings)})
        write_json(config_path, config)

    @classmethod
    def start(cls, settings: TrainSettings, run_dir: str | os.PathLike | None = None,
              **kwargs: Any) -> TrainingRun:
        run_dir = Path(run_dir) if run_dir else default_run_dir(settings.task)
        if (run_dir / RUN_FILE).exists() and distributed_rank()[0] == 0:
            raise DbhlError(f"{str(run_dir)!r} already holds a run; resume it with --resume "
                            f"{run_dir} or choose another --run-dir")
        return cls(settings, run_dir, **kwargs)

    @classmethod
    def resume(cls, run_or_checkpoint: str | os.PathLike, *, task: str | None = None,
               max_iterations: int | None = None, max_minutes: float | None = None,
               device: str | None = None, num_envs: int | None = None, **kwargs: Any
               ) -> TrainingRun:
        run_dir, checkpoint = resolve_checkpoint(run_or_checkpoint)
        settings = read_run(run_dir)
        if task is not None and task != settings.task:
            raise DbhlError(f"{str(run_dir)!r} holds a run of task {settings.task!r}, not "
                            f"{task!r}")
        changes: dict[str, Any] = {"max_minutes": max_minutes}
        if max_iterations is not None:
            changes["max_iterations"] = max_iterations
        if device is not None:
            changes["device"] = device
        if num_envs is not None:
            changes["num_envs"] = num_envs
        settings = dataclasses.replace(settings, **changes)
        return cls(settings, run_dir, checkpoint=checkpoint, **kwargs)

    @property
    def completed_iterations(self) -> int:
        return self.runner.completed_iterations

    def train(self, *, progress: bool = True, export: bool = True) -> int:
        s = self.settings
        # a fresh run spreads its episodes over the time-out (legged_gym's init_at_random_ep_len)
        # so resets do not come in waves; a resumed run keeps the env as it is
        done = self.runner.learn(0, init_at_random_ep_len=self.completed_iterations == 0,
                                 total_iterations=s.max_iterations,
                                 max_seconds=None if s.max_minutes is None else
                                 60.0 * s.max_minutes, progress=progress)
        if export and self.write:
            self.export(self.run_dir)
        return done

    def export(self, out_dir: str | os.PathLike) -> tuple[Path, Path]:
        from dbhl.export import export_policy

        source = {"run": str(self.run_dir), "iteration": self.completed_iterations,
                  "env_steps": int(self.runner.logger.tot_timesteps),
                  "checkpoint": str(self.runner.last_checkpoint or "")}
        return export_policy(self.runner.alg.get_policy(), self.env, out_dir, source=source)
