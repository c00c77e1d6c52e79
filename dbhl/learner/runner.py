"""rsl-rl-lib's OnPolicyRunner with what a long CPU or GPU run needs.

`OnPolicyRunner` builds the algorithm through `cfg["algorithm"]["class_name"]` (VectorPPO) and its
`construct_algorithm`, so the stock runner already trains with the vector critic. This subclass
adds:

- `Value/total`, `Return/total` and per head `Value/<term>`, `Return/<term>` in the log;
- checkpoints written atomically and read with `weights_only=True` (`dbhl.learner.checkpoint`),
  carrying the env's curriculum state and the logger's step/time counters, so a resumed run
  continues its curves where the killed one stopped;
- a `learn` loop that runs to a total iteration count (a resumed run finishes the same run),
  stops early at a wall-clock budget, saves on Ctrl-C and SIGTERM (`interrupted_by` then names
  the signal), and shows a progress bar (iteration, env steps/s, mean reward, mean terrain
  level, ETA) instead of rsl-rl's per-iteration text;
- a checkpoint whose tensors do not fit the run's networks is one DbhlError naming the shapes.
"""

from __future__ import annotations

import contextlib
import io
import os
import signal
import statistics
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch
from rsl_rl.env import VecEnv
from rsl_rl.runners import OnPolicyRunner
from rsl_rl.utils import check_nan
from rsl_rl.utils.logger import Logger

from dbhl.errors import DbhlError
from dbhl.learner.checkpoint import (
    checkpoint_name,
    load_checkpoint,
    prune_checkpoints,
    save_checkpoint,
)
from dbhl.learner.ppo import VectorPPO
from dbhl.learner.segments import SegmentClock


def distributed_rank() -> tuple[int, int]:
    """(global rank, world size) under torchrun (RANK / WORLD_SIZE), else (0, 1)."""
    return int(os.getenv("RANK", "0")), int(os.getenv("WORLD_SIZE", "1"))


class VectorLogger(Logger):
    """rsl-rl's Logger that also writes `alg.rollout_stats` and keeps its console text quiet."""

    def __init__(self, *args: Any, alg: VectorPPO, verbose: bool = False, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.alg = alg
        self.verbose = verbose

    def log(self, it: int, *args: Any, **kwargs: Any) -> None:
        with _signals_deferred():  # every TensorBoard write happens in here
            if self.verbose:
                super().log(it, *args, **kwargs)
            else:  # the progress bar replaces rsl-rl's per-iteration block
                with contextlib.redirect_stdout(io.StringIO()):
                    super().log(it, *args, **kwargs)
            stats = getattr(self.alg, "rollout_stats", None)
            if self.writer is not None and stats:
                for key, value in stats.items():
                    self.writer.add_scalar(key, value, it)

    @property
    def mean_reward(self) -> float:
        return statistics.mean(self.rewbuffer) if self.rewbuffer else float("nan")

    @property
    def mean_episode_length(self) -> float:
        return statistics.mean(self.lenbuffer) if self.lenbuffer else float("nan")


class VectorOnPolicyRunner(OnPolicyRunner):
    """OnPolicyRunner + per-head values in the log, atomic/safe checkpoints, resumable `learn`."""

    alg: VectorPPO
    logger: VectorLogger

    def __init__(self, env: VecEnv, train_cfg: dict, log_dir: str | None = None,
                 device: str = "cpu", *, keep_checkpoints: int = 3, verbose: bool = False
                 ) -> None:
        super().__init__(env, train_cfg, log_dir=log_dir, device=device)
        self.keep_checkpoints = keep_checkpoints
        self.logger = VectorLogger(
            log_dir=log_dir, cfg=self.cfg, env_cfg=getattr(self.env, "cfg", None),
            num_envs=self.env.num_envs, is_distributed=self.is_distributed,
            gpu_world_size=self.gpu_world_size, gpu_global_rank=self.gpu_global_rank,
            device=self.device, alg=self.alg, verbose=verbose)
        self.logger.git_status_repos = []  # no git diffs copied into the run directory
        self.completed_iterations = 0  # iterations done so far (a resumed run starts here)
        self.last_checkpoint: Path | None = None
        self.interrupted_by: int | None = None  # the signal that stopped the last `learn`

    def _configure_multi_gpu(self) -> None:
        """rsl-rl's torchrun setup (NCCL, one GPU per rank); on CPU ranks gloo instead, so the
        distributed path runs (and is tested) without GPUs."""
        rank, world = distributed_rank()
        if world <= 1 or str(self.device).startswith("cuda"):
            super()._configure_multi_gpu()
            return
        import torch.distributed as dist

        self.gpu_world_size, self.is_distributed = world, True
        self.gpu_local_rank = int(os.getenv("LOCAL_RANK", "0"))
        self.gpu_global_rank = rank
        self.cfg["multi_gpu"] = {"global_rank": self.gpu_global_rank,
                                 "local_rank": self.gpu_local_rank, "world_size": world}
        if not dist.is_initialized():
            dist.init_process_group(backend="gloo", rank=self.gpu_global_rank, world_size=world)

    # ------------------------------------------------------------------ training loop
    def learn(self, num_learning_iterations: int, init_at_random_ep_len: bool = False, *,
              total_iterations: int | None = None, max_seconds: float | None = None,
              progress: bool = False) -> int:
        """Train until `total_iterations` are done (default: `num_learning_iterations` more),
        or `max_seconds` of wall time have passed. Returns the iterations completed in total.
        A checkpoint is written every `save_interval` iterations and at the end."""
        start_it = self.completed_iterations
        total_it = total_iterations if total_iterations is not None else \
            start_it + num_learning_iterations
        if init_at_random_ep_len:
            self.env.episode_length_buf = torch.randint_like(
                self.env.episode_length_buf, high=int(self.env.max_episode_length))
        obs = self.env.get_observations().to(self.device)
        self.alg.train_mode()
        if self.is_distributed:
            self.alg.broadcast_parameters()
        self.logger.init_logging_writer()
        if self.logger.log_dir is not None:  # rsl-rl makes it for git diffs; we store none
            with contextlib.suppress(OSError):
                (Path(self.logger.log_dir) / "git").rmdir()
        bar = _progress_bar(start_it, total_it) if progress else None
        began = time.monotonic()
        clock = SegmentClock(start_it, int(self.logger.tot_timesteps), str(self.device))
        stopped_by = "iterations"
        it = start_it
        self.interrupted_by = None
        handlers = _interrupt_on_signals()
        try:
            while it < total_it:
                obs = self._iteration(it, start_it, total_it, obs)
                it += 1
                self.completed_iterations = it
                if self.logger.writer is not None and it % self.cfg["save_interval"] == 0:
                    self.save_run()
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix_str(self.progress_text(), refresh=False)
                if max_seconds is not None and time.monotonic() - began >= max_seconds:
                    stopped_by = "max_minutes"
                    break
        except KeyboardInterrupt as err:
            stopped_by = "interrupted"
            self.interrupted_by = int(getattr(err, "signum", signal.SIGINT))
            say(f"\ninterrupted by {signal.Signals(self.interrupted_by).name} at iteration {it}; "
                "saving a checkpoint")
        finally:
            _restore_signals(handlers)
            if bar is not None:
                bar.close()
            if self.logger.writer is not None and it > start_it:
                self.save_run()
                clock.finish(self.logger.log_dir, it, int(self.logger.tot_timesteps), stopped_by)
            if self.logger.writer is not None:
                self.logger.writer.flush()
        return self.completed_iterations

    def _iteration(self, it: int, start_it: int, total_it: int, obs: Any) -> Any:
        """One rsl-rl iteration: rollout, returns, update, log (OnPolicyRunner.learn's body)."""
        start = time.time()
        with torch.inference_mode():
            for _ in range(self.cfg["num_steps_per_env"]):
                actions = self.alg.act(obs)
                obs, rewards, dones, extras = self.env.step(actions.to(self.env.device))
                if self.cfg.get("check_for_nan", True):
                    check_nan(obs, rewards, dones)
                obs, rewards, dones = (obs.to(self.device), rewards.to(self.device),
                                       dones.to(self.device))
                self.alg.process_env_step(obs, rewards, dones, extras)
                self.logger.process_env_step(rewards, dones, extras, None)
            collect_time = time.time() - start
            start = time.time()
            self.alg.compute_returns(obs)
        loss_dict = self.alg.update()
        learn_time = time.time() - start
        self.current_learning_iteration = it
        self.last_times = (collect_time, learn_time)
        self.logger.log(it=it, start_it=start_it, total_it=total_it, collect_time=collect_time,
                        learn_time=learn_time, loss_dict=loss_dict,
                        learning_rate=self.alg.learning_rate,
                        action_std=self.alg.get_policy().output_std, rnd_weight=None)
        return obs

    def progress_text(self) -> str:
        collect, learn = getattr(self, "last_times", (0.0, 0.0))
        fps = self.cfg["num_steps_per_env"] * self.env.num_envs / max(collect + learn, 1e-9)
        level = getattr(self.env, "mean_terrain_level", float("nan"))
        return (f"{fps:,.0f} steps/s  reward {_shown(self.logger.mean_reward, '.2f')}  "
                f"ep.len {_shown(self.logger.mean_episode_length, '.0f')}  "
                f"level {_shown(level, '.2f')}")

    # ------------------------------------------------------------------ checkpoints
    def save_run(self) -> Path:
        """`model_<iterations done>.pt` in the log directory, older ones pruned."""
        assert self.logger.log_dir is not None
        path = Path(self.logger.log_dir) / checkpoint_name(self.completed_iterations)
        self.save(str(path))
        prune_checkpoints(self.logger.log_dir, self.keep_checkpoints)
        self.last_checkpoint = path
        return path

    def save(self, path: str, infos: dict | None = None) -> None:
        state = self.alg.save()
        state["iter"] = self.completed_iterations
        state["infos"] = {**self._run_state(), **(infos or {})}
        save_checkpoint(state, path)
        self.logger.save_model(path, self.completed_iterations)

    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True,
             map_location: str | None = None, regrow_heads: bool = False) -> dict:
        """`regrow_heads`: the checkpoint's value heads may differ from this run's reward
        terms (a fork that adds or drops a term); they are matched by name."""
        state = load_checkpoint(path, map_location=map_location or self.device)
        if strict:
            self._check_shapes(state, path, load_cfg)
        if self.alg.load(state, load_cfg, strict, regrow_heads=regrow_heads):
            self.completed_iterations = int(state["iter"])
            self.current_learning_iteration = self.completed_iterations
            self._restore_run_state(state.get("infos") or {})
        return state.get("infos") or {}

    def _check_shapes(self, state: dict, path: str, load_cfg: dict | None) -> None:
        """One DbhlError naming the tensors whose shapes differ (a checkpoint of other networks:
        other layer widths, observations or actions), instead of torch's list of mismatches."""
        parts = []
        if load_cfg is None or load_cfg.get("actor"):
            parts.append(("actor", self.alg._raw_actor, state["actor_state_dict"]))
        names = state.get("reward_names")  # other heads: VectorPPO.load names them
        if (load_cfg is None or load_cfg.get("critic")) and (
                names is None or tuple(names) == tuple(self.alg.reward_names)):
            parts.append(("critic", self.alg._raw_critic, state["critic_state_dict"]))
        diffs = []
        for what, module, saved in parts:
            own = module.state_dict()
            saved = saved if isinstance(saved, dict) else {}
            for key in [*own, *(k for k in saved if k not in own)]:
                theirs, ours = _shape(saved.get(key)), _shape(own.get(key))
                if theirs != ours:
                    diffs.append(f"{what} {key} {theirs or 'missing'} in the checkpoint, "
                                 f"{ours or 'missing'} here")
        if diffs:
            more = f" (and {len(diffs) - 3} more)" if len(diffs) > 3 else ""
            raise DbhlError(f"checkpoint {str(path)!r} does not fit this run's networks: "
                            f"{'; '.join(diffs[:3])}{more}")

    def _run_state(self) -> dict[str, Any]:
        state: dict[str, Any] = {"tot_timesteps": int(self.logger.tot_timesteps),
                                 "tot_time": float(self.logger.tot_time)}
        levels = getattr(self.env, "env_levels", None)
        if isinstance(levels, torch.Tensor):
            state["env_levels"] = levels.detach().cpu().clone()
        curriculum = getattr(self.env, "curriculum", None)
        if curriculum is not None:
            state["training_level"] = float(curriculum.level)
        return state

    def _restore_run_state(self, infos: dict[str, Any]) -> None:
        self.logger.tot_timesteps = int(infos.get("tot_timesteps", 0))
        self.logger.tot_time = float(infos.get("tot_time", 0.0))
        levels = infos.get("env_levels")
        restore = getattr(self.env, "restore_levels", None)
        if isinstance(levels, torch.Tensor) and restore is not None:
            restore(levels)
        level = infos.get("training_level")
        restore_level = getattr(self.env, "restore_training_level", None)
        if isinstance(level, float) and restore_level is not None:
            restore_level(level)


def _shape(value: Any) -> tuple[int, ...] | None:
    return tuple(value.shape) if isinstance(value, torch.Tensor) else None


def _shown(value: float, spec: str) -> str:
    """A mean for the progress bar; "-" while there is none (no episode has ended yet)."""
    return "-" if value != value else format(value, spec)


class Interrupted(KeyboardInterrupt):
    """A stop signal turned into KeyboardInterrupt; `signum` says which."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


_deferring = False  # inside _signals_deferred: a stop signal waits for the block's end
_pending_signal: int | None = None


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Raise a stop signal that arrives inside the block at its end. Raised inside TensorBoard's
    `queue.put` (between the item and its count) it leaves the queue's count one short, the writer
    thread then dies, and the interrupted run fails at its last flush instead of exiting 128 + N."""
    global _deferring, _pending_signal
    _deferring = True
    try:
        yield
    finally:
        _deferring = False
    signum, _pending_signal = _pending_signal, None
    if signum is not None:
        raise Interrupted(signum)


def _interrupt_on_signals() -> dict:
    """SIGINT and SIGTERM raise KeyboardInterrupt in the loop, so both save a checkpoint: SIGTERM
    is what timeouts, containers and schedulers send, and a job a non-interactive shell starts in
    the background inherits SIGINT ignored. Returns the previous handlers (main thread only)."""
    global _pending_signal
    if threading.current_thread() is not threading.main_thread():
        return {}
    _pending_signal = None

    def interrupt(signum, frame):
        global _pending_signal
        if _deferring:
            _pending_signal = signum
            return
        raise Interrupted(signum)

    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, interrupt)
    return previous


def _restore_signals(previous: dict) -> None:
    for sig, handler in previous.items():
        signal.signal(sig, handler)


def say(text: str) -> None:
    """Print, but a closed stdout (`| tee` killed by the same Ctrl-C) must not stop a save nor
    change the exit status: from the first failed write on, stdout goes to the null device, so
    the interpreter's last flush at exit does not fail either."""
    try:
        print(text, flush=True)
    except (OSError, ValueError):
        with contextlib.suppress(OSError, ValueError, AttributeError):
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, sys.stdout.fileno())
            os.close(null)


def _progress_bar(start: int, total: int):
    from tqdm import tqdm

    return tqdm(total=total, initial=start, unit="it", dynamic_ncols=True,
                disable=os.environ.get("DBHL_NO_PROGRESS") == "1",
                bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}] "
                           "{postfix}")
