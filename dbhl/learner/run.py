"""A training run: a directory with its recipe, resolved config, TensorBoard events, checkpoints
and, at the end, the exported policy.

    runs/<task>/<YYYY-mm-dd_HH-MM-SS>/
        run.json        the recipe: task name, settings, overrides (what `--resume` rebuilds from)
        config.json     the resolved task and learner configs, for reading
        events.out.*    TensorBoard (rsl-rl's scalars + per-term rewards + per-head values)
        model_<it>.pt   checkpoints (atomic; the newest few are kept)
        policy.onnx     the actor (observation normalizer included), written at the end
        policy.json     its contract (dbhl.export)

A new run is built from its settings (`run.json`); a resume or an export rebuilds it from
`config.json`, the config the run was made with (whatever today's defaults or presets are, and
on whatever device), not from pickled objects. Keys the code gained since the run was made are
filled with the value that reproduces the run where one is known (`BEFORE_KEY`), else with
today's default, and a line names every key filled; keys MuJoCo Warp alone reads are filled
silently for a run on the CPU backend. The recipe is written only once the env, the learner and
the checkpoint have loaded, and a run that fails before its first checkpoint leaves the directory
as it found it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dbhl.errors import DbhlError, check_choice, check_range
from dbhl.files import write_json, write_text
from dbhl.learner.checkpoint import resolve_checkpoint
from dbhl.learner.config import VALUE_HEADS, LearnerConfig, PpoConfig, default_learner_config
from dbhl.learner.runner import VectorOnPolicyRunner, distributed_rank, say
from dbhl.overrides import apply_overrides

RUN_FORMAT = "dbhl-run/1"
RUN_FILE = "run.json"
CONFIG_FILE = "config.json"
DEVICES = ("cpu", "cuda")
BACKENDS = ("cpu", "warp")

# config keys added after runs were made, with the value that reproduces such a run (what the
# code did before the key existed); a config.json without one gets this, not today's default
BEFORE_KEY: dict[str, Any] = {
    "env.rewards.air_time_mode": "touchdown",  # legged_gym's touch-down term came first
    "env.training_curriculum.enabled": False,  # no training curriculum: the task at s = 1
    "env.commands.forward_on_paths": False,  # every tile drew from the full command range
    "env.commands.stand_share": 0.0,  # zero commands only as the range's own draws
    "env.curriculum.random_share": 0.0,  # levels moved by the promotion rule only
    "env.randomization.push.lin_vel_y": None,  # Δv_y drawn with Δv_x from lin_vel_xy
    "env.rewards.feet_inline_gap": None,  # the lateral floor held wherever the feet were
}
# keys only the MuJoCo Warp backend reads (its per-world allocation): nothing to say when a run
# on the CPU backend lacks them
WARP_ONLY_KEYS: tuple[str, ...] = ("env.sim.njmax", "env.sim.nconmax")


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


def resolved_config(task_cfg: Any, learner: LearnerConfig | Mapping[str, Any]
                    ) -> dict[str, Any]:
    """What `config.json` holds: the task config and the learner's rsl-rl dict."""
    train_cfg = learner.to_rsl_rl() if isinstance(learner, LearnerConfig) else learner
    return {"env": _jsonable(dataclasses.asdict(task_cfg)), "learner": _jsonable(train_cfg)}


def stored_configs(run_dir: str | os.PathLike, settings: TrainSettings, *,
                   preset_device: str | None = None, num_envs: int | None = None
                   ) -> tuple[Any, dict[str, Any], list[str]]:
    """(TaskConfig, rsl-rl train_cfg, notes) of a run as its `config.json` holds them.

    Today's config from the settings (`preset_device`: the device the run was made for, which
    chose its learner preset) only fills what config.json lacks; `notes` names each key filled
    or dropped. `num_envs` replaces the stored number of worlds (an export needs one). A run
    without config.json is rebuilt from its settings."""
    recipe = settings if preset_device is None else dataclasses.replace(
        settings, device=preset_device)
    path = Path(run_dir) / CONFIG_FILE
    if not path.is_file():
        notes = [f"{path} is missing: the run is rebuilt from {RUN_FILE} with today's defaults"]
        stored_task, learner = build_configs(recipe)
        train_cfg = learner.to_rsl_rl()
    else:
        # the overrides only set keys config.json holds; without them a key removed from the
        # code since is reported below instead of failing the rebuild
        task_cfg, learner = build_configs(dataclasses.replace(
            recipe, env_overrides={}, learner_overrides={}, value_heads=None))
        try:
            stored = json.loads(path.read_text())
            env_dict, learner_dict = stored["env"], stored["learner"]
        except (OSError, json.JSONDecodeError, KeyError, TypeError) as err:
            raise DbhlError(f"{path} is corrupt ({err})") from None
        filled: list[tuple[str, Any, bool]] = []
        dropped: list[str] = []
        try:
            stored_task = _merged(task_cfg, env_dict, "env", filled, dropped)
        except DbhlError as err:
            raise DbhlError(f"{path}: {err}") from None
        train_cfg = _merged_dict(learner.to_rsl_rl(), learner_dict, "learner", filled)
        notes = _fill_notes(filled, dropped, backend=settings.backend)
    if num_envs is not None:
        stored_task = dataclasses.replace(stored_task, num_envs=num_envs)
    _check_learner(train_cfg)
    return stored_task, train_cfg, notes


def _merged(current: Any, stored: Any, path: str, filled: list, dropped: list[str]) -> Any:
    """`current` (today's config) with every value `stored` holds; what it lacks is filled."""
    if dataclasses.is_dataclass(current) and not isinstance(current, type):
        if not isinstance(stored, Mapping):
            raise DbhlError(f"{path} is {stored!r}, not a section")
        names = [f.name for f in dataclasses.fields(current)]
        dropped += [f"{path}.{k}" for k in stored if k not in names]
        changes = {}
        for name in names:
            key = f"{path}.{name}"
            if name in stored:
                changes[name] = _merged(getattr(current, name), stored[name], key, filled,
                                        dropped)
            else:
                changes[name] = _filled(getattr(current, name), key, filled)
        try:
            return dataclasses.replace(current, **changes)
        except (TypeError, ValueError) as err:
            raise DbhlError(f"{path}: {err}") from None
    if isinstance(stored, Mapping):  # a dict of named entries (reward weights): as stored
        known = current if isinstance(current, Mapping) else {}
        merged = {k: _merged(known.get(k), v, f"{path}.{k}", filled, dropped)
                  for k, v in stored.items()}
        # an entry added since whose default is 0 (a reward term off unless asked for) changes
        # nothing the run did; it joins, filled like any other new key, so a fork can set it
        for k, v in known.items():
            if k not in merged and isinstance(v, float) and v == 0.0:
                merged[k] = _filled(v, f"{path}.{k}", filled)
        return merged
    if isinstance(stored, list):
        known = current if isinstance(current, tuple) else ()
        return tuple(_merged(known[i] if i < len(known) else None, v, f"{path}[{i}]", filled,
                             dropped) for i, v in enumerate(stored))
    return stored


def _filled(current: Any, key: str, filled: list) -> Any:
    """The value for a key config.json lacks: BEFORE_KEY's where one is known, else today's."""
    if key in BEFORE_KEY:
        filled.append((key, f"={BEFORE_KEY[key]!r}", True))
        return BEFORE_KEY[key]
    inner = {k[len(key) + 1:]: v for k, v in BEFORE_KEY.items() if k.startswith(key + ".")}
    if dataclasses.is_dataclass(current) and inner:  # a whole section is new
        but = ", ".join(f"{k}={v!r}" for k, v in inner.items())
        filled.append((key, f" (today's defaults but {but})", True))
        return apply_overrides(current, inner)
    filled.append((key, f"={current!r}", False))
    return current


def _merged_dict(current: Mapping, stored: Mapping, path: str, filled: list) -> dict:
    """The stored rsl-rl dict with the keys today's has and it lacks."""
    out = dict(stored)
    for key, value in current.items():
        if key not in stored:
            out[key] = value
            filled.append((f"{path}.{key}", f"={value!r}", False))
        elif isinstance(value, Mapping) and isinstance(stored[key], Mapping):
            out[key] = _merged_dict(value, stored[key], f"{path}.{key}", filled)
    return out


def _fill_notes(filled: Iterable[tuple[str, str, bool]], dropped: list[str], *, backend: str
                ) -> list[str]:
    """One line per kind: keys filled as the code behaved before them, keys filled with today's
    defaults (Warp-only keys not named for a CPU-backend run), stored keys no longer known."""
    said = [(k, v, before) for k, v, before in filled
            if not (backend == "cpu" and k in WARP_ONLY_KEYS)]
    notes = []
    before = [k + v for k, v, b in said if b]
    today = [k + v for k, v, b in said if not b]
    if before:
        notes.append(f"{CONFIG_FILE} lacks keys added since the run was made; filled as the "
                     f"code behaved before them: {', '.join(before)}")
    if today:
        notes.append(f"{CONFIG_FILE} lacks keys added since the run was made; filled with "
                     f"today's defaults: {', '.join(today)}")
    if dropped:
        notes.append(f"{CONFIG_FILE} keys this code no longer has, ignored: {', '.join(dropped)}")
    return notes


# PPO settings a fork may change: every PpoConfig field but the two that shape what a
# checkpoint holds (the critic's heads, the optimizer's state)
FORKABLE_LEARNER_KEYS: tuple[str, ...] = tuple(
    f.name for f in dataclasses.fields(PpoConfig) if f.name not in ("value_heads", "optimizer"))
# and the rollout's length: the storage is built anew for every run and not in a checkpoint
FORKABLE_ROLLOUT_KEYS: tuple[str, ...] = ("num_steps_per_env",)


def _forked_learner(train_cfg: dict[str, Any], overrides: Mapping[str, str]) -> dict[str, Any]:
    """The stored rsl-rl dict with `algorithm.<key>` and rollout-length overrides applied,
    checked by `PpoConfig` and `LearnerConfig` (types and ranges) as a new run's would be."""
    if not overrides:
        return train_cfg
    keys, rollout = {}, {}
    for path in overrides:
        head, _, key = path.partition(".")
        if path in FORKABLE_ROLLOUT_KEYS:
            rollout[path] = overrides[path]
            continue
        if head != "algorithm" or key not in FORKABLE_LEARNER_KEYS:
            raise DbhlError(f"--learner.{path}: a fork may change only "
                            f"{', '.join(FORKABLE_ROLLOUT_KEYS)} and "
                            f"{', '.join('algorithm.' + k for k in FORKABLE_LEARNER_KEYS)} "
                            "(the networks stay the source's)")
        keys[key] = overrides[path]
    stored = train_cfg["algorithm"]
    known = {f.name for f in dataclasses.fields(PpoConfig)}
    try:
        ppo = apply_overrides(PpoConfig(**{k: v for k, v in stored.items() if k in known}),
                              keys)
        # parsed and range-checked by LearnerConfig, as a new run's rollout length is
        lengths = apply_overrides(LearnerConfig(), rollout)
    except (DbhlError, TypeError) as err:
        raise DbhlError(f"--learner override: {err}") from None
    return {**train_cfg, **{k: getattr(lengths, k) for k in rollout},
            "algorithm": {**stored, **{k: getattr(ppo, k) for k in keys}}}


def _check_learner(train_cfg: Mapping[str, Any]) -> None:
    """What rsl-rl would otherwise fail on with a traceback deep in the runner's construction."""
    from rsl_rl.utils.utils import resolve_callable

    symmetry = (train_cfg.get("algorithm") or {}).get("symmetry_cfg") or {}
    func = symmetry.get("data_augmentation_func")
    if isinstance(func, str):
        try:
            ok = callable(resolve_callable(func))
        except (ImportError, AttributeError, ValueError, TypeError) as err:
            raise DbhlError(f"learner.symmetry.augmentation_func {func!r} cannot be loaded "
                            f"({err}); allowed: none (the env's mirror) or 'module:function'"
                            ) from None
        if not ok:
            raise DbhlError(f"learner.symmetry.augmentation_func {func!r} is not a function")


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    return obj


def _missing_dirs(path: Path) -> list[Path]:
    """`path` and those of its parents that do not exist yet, deepest first."""
    missing = []
    while not path.exists() and path != path.parent:
        missing.append(path)
        path = path.parent
    return missing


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


def forked_from_of(run_dir: str | os.PathLike) -> dict[str, Any] | None:
    """Where a forked run began (`run.json`'s `forked_from`); None for any other run or where
    run.json cannot be read (read_run reports that)."""
    with contextlib.suppress(OSError, json.JSONDecodeError, AttributeError):
        return json.loads((Path(run_dir) / RUN_FILE).read_text()).get("forked_from")
    return None


class TrainingRun:
    """The env, the runner and the run directory of one training run.

    With a `checkpoint` (a resume, an export) the configs are the run's own (`stored_configs`;
    `recipe` is its run.json as stored, `settings` the settings this resume changed in it)."""

    def __init__(self, settings: TrainSettings, run_dir: str | os.PathLike, *,
                 checkpoint: Path | None = None, recipe: TrainSettings | None = None,
                 write: bool = True, verbose: bool = False,
                 configs: tuple[Any, dict[str, Any]] | None = None,
                 forked_from: dict[str, Any] | None = None) -> None:
        from dbhl.task.env import DbhlEnv

        self.settings = settings
        self.run_dir = Path(run_dir)
        self.rank, world = distributed_rank()
        self.forked_from = forked_from
        if configs is not None:  # a fork: the source's configs, changed
            self.task_cfg, self.train_cfg = configs
        elif checkpoint is None:
            self.task_cfg, learner = build_configs(settings)
            self.train_cfg = learner.to_rsl_rl()
            _check_learner(self.train_cfg)
        else:
            recipe = recipe or settings
            self.task_cfg, self.train_cfg, notes = stored_configs(
                self.run_dir, settings, preset_device=recipe.device,
                num_envs=settings.num_envs if settings.num_envs != recipe.num_envs else None)
            for note in notes:
                say(f"note: {note}")
        device = settings.device
        if world > 1:  # torchrun: each rank its own worlds, seed and GPU; rank 0 writes
            self.task_cfg = dataclasses.replace(self.task_cfg, seed=self.task_cfg.seed + self.rank)
            if device.startswith("cuda"):
                device = f"cuda:{int(os.getenv('LOCAL_RANK', '0'))}"
            write = write and self.rank == 0
        config = resolved_config(self.task_cfg, self.train_cfg)
        # env, learner and checkpoint before any file: a start or resume that fails on bad
        # input (device, backend, terrain, learner, checkpoint) leaves the directory as it was
        self.env = DbhlEnv(self.task_cfg, device=device, backend=settings.backend)
        train_cfg = json.loads(json.dumps(self.train_cfg))  # rsl-rl edits the dict it gets
        train_cfg["run_name"] = self.run_dir.name
        quiet = contextlib.nullcontext() if verbose else contextlib.redirect_stdout(
            io.StringIO())  # rsl-rl prints its resolved observation groups
        with quiet:
            self.runner = VectorOnPolicyRunner(self.env, train_cfg,
                                               log_dir=str(self.run_dir) if write else None,
                                               device=device, verbose=verbose)
        self.write = write
        if checkpoint is not None:  # a fork may add or drop reward terms: heads by name
            self.runner.load(str(checkpoint), regrow_heads=forked_from is not None)
            self.runner.last_checkpoint = checkpoint
        if forked_from is not None:  # where it branched off, as loaded
            if "learner.algorithm.learning_rate" in forked_from["changed"]:
                # the optimizer came with the source's current rate; the fork asked for another
                rate = float(self.train_cfg["algorithm"]["learning_rate"])
                self.runner.alg.learning_rate = rate
                for group in self.runner.alg.optimizer.param_groups:
                    group["lr"] = rate
            forked_from.update(iteration=self.completed_iterations,
                               env_steps=int(self.runner.logger.tot_timesteps))
            self.runner.last_checkpoint = None  # the source's file: never this run's own
        self._start_checkpoint = self.runner.last_checkpoint
        self._undo: dict[Path, str | None] = {}
        self._made_dirs = _missing_dirs(self.run_dir)
        if write:
            self._write_recipe(config)

    def _write_recipe(self, config: dict) -> None:
        recipe = {"format": RUN_FORMAT, "settings": dataclasses.asdict(self.settings)}
        if self.forked_from is not None:
            recipe["forked_from"] = self.forked_from
        elif (origin := forked_from_of(self.run_dir)) is not None:  # a resume keeps it
            recipe["forked_from"] = origin
        files = {self.run_dir / RUN_FILE: recipe, self.run_dir / CONFIG_FILE: config}
        known = set(self.run_dir.iterdir()) if self.run_dir.is_dir() else set()
        self._undo = {path: path.read_text() if path.is_file() else None for path in files}
        self._known_files = known
        self.run_dir.mkdir(parents=True, exist_ok=True)
        for path, data in files.items():
            write_json(path, data)

    def _restore_directory(self) -> None:
        """After a failure before the first checkpoint: the recipe as it was before (a resume),
        or no trace of the start (its recipe and events files; the directory if it made it)."""
        writer = self.runner.logger.writer
        if writer is not None:
            with contextlib.suppress(Exception):
                writer.close()
        for path, text in self._undo.items():
            if text is None:
                path.unlink(missing_ok=True)
            else:
                write_text(path, text)
        if self._start_checkpoint is None and self.run_dir.is_dir():
            for path in set(self.run_dir.iterdir()) - self._known_files:
                if path.is_file() and path.name.startswith("events.out.tfevents."):
                    path.unlink(missing_ok=True)
            for made in self._made_dirs:  # deepest first; one that is not empty stays
                with contextlib.suppress(OSError):
                    made.rmdir()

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
               device: str | None = None, backend: str | None = None,
               num_envs: int | None = None, **kwargs: Any) -> TrainingRun:
        """The run continued from its newest checkpoint (or the one given), with its own
        config; `device`, `backend` and `num_envs` change where and how wide it runs, not what
        it learns (an export builds it on the CPU with one world)."""
        run_dir, checkpoint = resolve_checkpoint(run_or_checkpoint)
        recipe = read_run(run_dir)
        if task is not None and task != recipe.task:
            raise DbhlError(f"{str(run_dir)!r} holds a run of task {recipe.task!r}, not "
                            f"{task!r}")
        changes: dict[str, Any] = {"max_minutes": max_minutes}
        for name, value in (("max_iterations", max_iterations), ("device", device),
                            ("backend", backend), ("num_envs", num_envs)):
            if value is not None:
                changes[name] = value
        settings = dataclasses.replace(recipe, **changes)
        return cls(settings, run_dir, checkpoint=checkpoint, recipe=recipe, **kwargs)

    @classmethod
    def fork(cls, source: str | os.PathLike, run_dir: str | os.PathLike,
             env_overrides: Mapping[str, str], *,
             learner_overrides: Mapping[str, str] | None = None,
             max_iterations: int | None = None, max_minutes: float | None = None,
             device: str | None = None, **kwargs: Any) -> TrainingRun:
        """A new run in `run_dir` that starts where `source` (a run or one of its checkpoints)
        stands — networks, optimizer, iteration and env-step counts, terrain levels and the
        training curriculum's s — with the source's config changed by `env_overrides` (the
        task) and/or `learner_overrides` (PPO's update: `FORKABLE_LEARNER_KEYS`, which leave the
        networks' shapes alone): a change tried on a trained policy, comparable at equal env
        steps with the source run going on unchanged. run.json names the source
        (`forked_from`; learner keys appear there as `learner.algorithm.<key>`)."""
        src_dir, checkpoint = resolve_checkpoint(source)
        recipe = read_run(src_dir)
        run_dir = Path(run_dir)
        learner_overrides = dict(learner_overrides or {})
        if run_dir.resolve() == src_dir.resolve() or (run_dir / RUN_FILE).exists():
            raise DbhlError(f"{str(run_dir)!r} already holds a run; a fork needs a new "
                            "--run-dir")
        if not env_overrides and not learner_overrides:
            raise DbhlError("a fork changes the task or the update: give at least one "
                            "--env.<path> VALUE or --learner.algorithm.<key> VALUE (without "
                            "one, --resume continues the run itself)")
        task_cfg, train_cfg, notes = stored_configs(src_dir, recipe)
        for note in notes:
            say(f"note: {note}")
        try:
            task_cfg = apply_overrides(task_cfg, env_overrides)
        except DbhlError as err:
            raise DbhlError(f"--env override: {err}") from None
        train_cfg = _forked_learner(train_cfg, learner_overrides)
        changes: dict[str, Any] = {
            "max_minutes": max_minutes,
            "env_overrides": {**recipe.env_overrides, **dict(env_overrides)},
            "learner_overrides": {**recipe.learner_overrides, **learner_overrides}}
        for name, value in (("max_iterations", max_iterations), ("device", device)):
            if value is not None:
                changes[name] = value
        settings = dataclasses.replace(recipe, **changes)
        forked_from = {"run": src_dir.resolve().name, "checkpoint": checkpoint.name,
                       "changed": {**dict(env_overrides),
                                   **{f"learner.{k}": v for k, v in learner_overrides.items()}}}
        return cls(settings, run_dir, checkpoint=checkpoint, recipe=recipe,
                   configs=(task_cfg, train_cfg), forked_from=forked_from, **kwargs)

    @property
    def completed_iterations(self) -> int:
        return self.runner.completed_iterations

    def train(self, *, progress: bool = True, export: bool = True) -> int:
        s = self.settings
        # a fresh run spreads its episodes over the time-out (legged_gym's init_at_random_ep_len)
        # so resets do not come in waves; a resumed run keeps the env as it is
        try:
            done = self.runner.learn(0, init_at_random_ep_len=self.completed_iterations == 0,
                                     total_iterations=s.max_iterations,
                                     max_seconds=None if s.max_minutes is None else
                                     60.0 * s.max_minutes, progress=progress)
        except BaseException:
            if self.write and self.runner.last_checkpoint == self._start_checkpoint:
                self._restore_directory()  # nothing saved: the retry starts where this one did
            raise
        if export and self.write:
            self.export(self.run_dir)
        return done

    @property
    def interrupted_by(self) -> int | None:
        """The signal (SIGINT, SIGTERM) that stopped the last `train`, else None."""
        return self.runner.interrupted_by

    def export(self, out_dir: str | os.PathLike) -> tuple[Path, Path]:
        """policy.onnx + policy.json; the contract names its source by the run directory's name
        and the checkpoint's file name in it, never by a path of this machine."""
        from dbhl.export import export_policy

        checkpoint = self.runner.last_checkpoint
        source = {"run": self.run_dir.resolve().name, "iteration": self.completed_iterations,
                  "env_steps": int(self.runner.logger.tot_timesteps),
                  "checkpoint": Path(checkpoint).name if checkpoint else ""}
        return export_policy(self.runner.alg.get_policy(), self.env, out_dir, source=source)
