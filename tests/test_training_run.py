"""`dbhl train` end to end on a tiny config: the run directory, resume after SIGKILL, export,
checkpoints that are atomic and loaded safely, and one-line errors for bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from dbhl.cli.main import main
from dbhl.errors import DbhlError
from dbhl.learner.checkpoint import latest_checkpoint, load_checkpoint, save_checkpoint
from dbhl.learner.run import TrainingRun, TrainSettings

TINY = ["--num-envs", "8", "--env.track", "flat_0.35", "--learner.num_steps_per_env", "4",
        "--learner.save_interval", "1", "--learner.actor.hidden_dims", "32,32",
        "--learner.critic.hidden_dims", "32,32", "--learner.algorithm.num_learning_epochs", "1",
        "--learner.algorithm.num_mini_batches", "1"]


class Pickled:
    """Any class: torch.load(weights_only=True) must refuse to rebuild it."""


def _tiny_settings(track: str | None = "flat_0.35", **kw) -> TrainSettings:
    learner = {"num_steps_per_env": "4", "save_interval": "2", "actor.hidden_dims": "32,32",
               "critic.hidden_dims": "32,32", "algorithm.num_learning_epochs": "1",
               "algorithm.num_mini_batches": "1"}
    return TrainSettings(num_envs=8, env_overrides={"track": track} if track else {},
                         learner_overrides=learner, **kw)


def _scalars(run_dir: Path, tag: str) -> dict[int, float]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out: dict[int, float] = {}
    for events in sorted(run_dir.glob("events.out.tfevents.*")):
        acc = EventAccumulator(str(events))
        acc.Reload()
        if tag in acc.Tags()["scalars"]:
            out.update({e.step: e.value for e in acc.Scalars(tag)})
    return out


def test_a_run_killed_with_sigkill_resumes_from_its_last_checkpoint(tmp_path):
    run_dir = tmp_path / "run"
    env = {**os.environ, "DBHL_NO_PROGRESS": "1", "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "dbhl", "train", "--max-iterations", "40", "--run-dir",
           str(run_dir), *TINY]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while (latest_checkpoint(run_dir) is None or
               int(latest_checkpoint(run_dir).stem.split("_")[1]) < 3):
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            assert time.monotonic() < deadline, "the run wrote no checkpoint in 120 s"
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    killed_at = int(latest_checkpoint(run_dir).stem.split("_")[1])
    assert 3 <= killed_at < 40
    assert len(list(run_dir.glob(".*.tmp"))) <= 1  # only the write the kill cut short; unread
    state = load_checkpoint(latest_checkpoint(run_dir))  # the newest checkpoint is whole
    assert state["iter"] == killed_at

    total = killed_at + 2
    assert main(["train", "--resume", str(run_dir), "--max-iterations", str(total)]) == 0
    assert latest_checkpoint(run_dir).name == f"model_{total}.pt"
    resumed = load_checkpoint(latest_checkpoint(run_dir))
    assert resumed["iter"] == total
    assert resumed["infos"]["tot_timesteps"] == total * 8 * 4  # no env step counted twice
    steps = _scalars(run_dir, "Loss/value")
    assert set(range(total)) <= set(steps), sorted(steps)  # the curves continue
    assert (run_dir / "policy.onnx").is_file() and (run_dir / "policy.json").is_file()
    settings = json.loads((run_dir / "run.json").read_text())["settings"]
    assert settings["max_iterations"] == total and settings["num_envs"] == 8


def test_resume_restores_networks_optimizer_and_curriculum(tmp_path):
    run = TrainingRun.start(_tiny_settings(track=None, max_iterations=2), tmp_path / "r")
    run.train(progress=False, export=False)  # the curriculum grid: levels to restore
    run.env.env_levels[:] = torch.arange(8) % 3
    run.runner.save_run()
    again = TrainingRun.resume(tmp_path / "r")
    assert again.completed_iterations == 2
    assert torch.equal(again.env.env_levels, torch.arange(8) % 3)
    for a, b in zip(run.runner.alg.actor.state_dict().values(),
                    again.runner.alg.actor.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    assert again.runner.alg.learning_rate == pytest.approx(run.runner.alg.learning_rate)


def test_checkpoints_are_atomic_and_bad_ones_are_one_line_errors(tmp_path):
    path = tmp_path / "model_1.pt"
    save_checkpoint({"actor_state_dict": {"w": torch.ones(2)}, "critic_state_dict": {},
                     "iter": 1}, path)
    assert load_checkpoint(path)["iter"] == 1
    assert not list(tmp_path.glob(".*tmp"))
    data = path.read_bytes()
    truncated = tmp_path / "model_2.pt"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(DbhlError, match="corrupt or truncated"):
        load_checkpoint(truncated)
    garbage = tmp_path / "model_3.pt"
    garbage.write_bytes(b"not a checkpoint")
    with pytest.raises(DbhlError, match="corrupt or truncated"):
        load_checkpoint(garbage)
    foreign = tmp_path / "model_4.pt"
    torch.save({"weights": torch.zeros(1)}, foreign)
    with pytest.raises(DbhlError, match="not a dbhl"):
        load_checkpoint(foreign)
    with pytest.raises(DbhlError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")

    evil = tmp_path / "model_5.pt"  # a pickled object is refused by weights_only=True
    torch.save({"actor_state_dict": Pickled(), "critic_state_dict": {}, "iter": 0}, evil)
    with pytest.raises(DbhlError, match="corrupt"):
        load_checkpoint(evil)


@pytest.mark.parametrize("argv, message", [
    (["train", "--task", "nope"], "unknown task 'nope'"),
    (["train", "--resume", "/no/such/run"], "neither a run directory"),
    (["train", "--env.rewards.weights.zmpp", "1"], "unknown config key"),
    (["train", "--learner.algorithm.gamma", "abc"], "not a valid float"),
    (["train", "--bogus", "1"], "unknown option '--bogus'"),
    (["export", "/no/such/run", "--out", "x"], "neither a run directory"),
    (["train", "--device", "banana", "--num-envs", "2"], "unknown device 'banana'"),
])
def test_bad_train_input_is_one_line(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err


def test_resume_of_another_tasks_run_or_with_new_overrides_is_refused(tmp_path, capsys):
    run = TrainingRun.start(_tiny_settings(max_iterations=1), tmp_path / "r")
    run.train(progress=False, export=False)
    assert main(["train", "--resume", str(tmp_path / "r"), "--task", "urg"]) == 2
    assert "holds a run of task 'dbhl'" in capsys.readouterr().err
    assert main(["train", "--resume", str(tmp_path / "r"), "--env.seed", "3"]) == 2
    assert "its own config" in capsys.readouterr().err
    with pytest.raises(DbhlError, match="already holds a run"):
        TrainingRun.start(_tiny_settings(), tmp_path / "r")


def test_warp_backend_without_the_extra_is_one_line(tmp_path, monkeypatch, capsys):
    """`--backend warp` where mujoco-warp / warp-lang are not installed (made so here, whatever
    this machine has): one line naming the packages and how to install them."""
    import dbhl.sim.warp

    monkeypatch.setattr(dbhl.sim.warp, "warp_available", lambda: False)
    assert main(["train", "--backend", "warp", "--device", "cuda", "--num-envs", "2",
                 "--max-iterations", "1", "--run-dir", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert "mujoco-warp and warp-lang" in err and "pip install -e '.[gpu]'" in err
    assert "\n" not in err and "Traceback" not in err


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine's torch has a CUDA device")
def test_cuda_device_without_one_is_one_line(tmp_path, capsys):
    assert main(["train", "--device", "cuda", "--num-envs", "2", "--max-iterations", "1",
                 "--run-dir", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert "device 'cuda'" in err and "has no CUDA device" in err and "--device cpu" in err
    assert "\n" not in err and "Traceback" not in err
    assert not (tmp_path / "r").exists()  # nothing left to block the retry


def _checkpoint_iteration(run_dir: Path) -> int:
    found = latest_checkpoint(run_dir)
    return -1 if found is None else int(found.stem.split("_")[1])


@pytest.mark.parametrize("sig, close_stdout, ignore_sigint", [
    (signal.SIGINT, False, False),
    (signal.SIGTERM, False, False),
    (signal.SIGINT, True, False),  # `dbhl train | tee log` with tee gone by the same Ctrl-C
    (signal.SIGINT, False, True),  # a background job of a non-interactive shell
], ids=["sigint", "sigterm", "sigint-closed-stdout", "sigint-inherited-ignored"])
def test_a_stop_signal_saves_exports_and_exits_with_128_plus_the_signal(
        tmp_path, sig, close_stdout, ignore_sigint):
    run_dir = tmp_path / "run"
    env = {**os.environ, "DBHL_NO_PROGRESS": "1", "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "dbhl", "train", "--max-iterations", "100000", "--run-dir",
           str(run_dir), *TINY]

    def ignore() -> None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)

    with open(tmp_path / "stderr.txt", "w") as err:
        proc = subprocess.Popen(cmd, env=env, stderr=err, preexec_fn=ignore if ignore_sigint
                                else None,
                                stdout=subprocess.PIPE if close_stdout else subprocess.DEVNULL)
        try:
            deadline = time.monotonic() + 120
            while _checkpoint_iteration(run_dir) < 1:
                assert proc.poll() is None, (tmp_path / "stderr.txt").read_text()[-2000:]
                assert time.monotonic() < deadline, "the run wrote no checkpoint in 120 s"
                time.sleep(0.05)
            assert not (run_dir / "policy.onnx").exists()  # written only at the end
            if close_stdout:
                proc.stdout.close()
            proc.send_signal(sig)
            rc = proc.wait(timeout=180)
        finally:
            if proc.poll() is None:
                proc.kill()
    stderr = (tmp_path / "stderr.txt").read_text()
    assert rc == 128 + sig, stderr[-2000:]
    assert "Traceback" not in stderr and "Exception ignored" not in stderr, stderr[-2000:]
    saved = _checkpoint_iteration(run_dir)
    assert load_checkpoint(latest_checkpoint(run_dir))["iter"] == saved >= 1
    contract = json.loads((run_dir / "policy.json").read_text())  # the export of that checkpoint
    assert contract["source"]["iteration"] == saved
    assert (run_dir / "policy.onnx").stat().st_size > 1000


def test_a_stop_signal_during_the_logging_is_raised_when_the_logging_ends():
    """The flaky form of this (a SIGINT inside TensorBoard's queue.put) broke its writer thread
    and the run's last flush; here the signal is sent inside the block on purpose."""
    from dbhl.learner.runner import (
        Interrupted,
        _interrupt_on_signals,
        _restore_signals,
        _signals_deferred,
    )

    handlers = _interrupt_on_signals()
    finished = False
    try:
        with pytest.raises(Interrupted) as err, _signals_deferred():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)  # the handler has run by now, and did not raise
            finished = True
    finally:
        _restore_signals(handlers)
    assert finished and err.value.signum == signal.SIGTERM
    with _signals_deferred():  # nothing pending afterwards
        pass


@pytest.mark.parametrize("value", ["0", "-3"])
def test_max_iterations_below_one_is_one_line(value, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # a run that did start would land here
    argv = ["train", "--max-iterations", value, "--max-minutes", "0.05", "--run-dir",
            str(tmp_path / "r"), *TINY]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert f"--max-iterations {value} is out of range" in err and "\n" not in err
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("bad, message", [
    (["--learner.symmetry.augmentation_func", "nope:nothing"], "augmentation_func 'nope:nothing'"),
    (["--env.rewards.only_positive", "true"], "cannot be vectorized"),  # after the 1st rollout
], ids=["bad-augmentation-func", "only-positive-with-vector-heads"])
def test_a_start_that_fails_before_its_first_checkpoint_leaves_nothing_to_block_the_retry(
        bad, message, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("DBHL_NO_PROGRESS", "1")
    run_dir = tmp_path / "runs" / "r"
    argv = ["train", "--max-iterations", "1", "--run-dir", str(run_dir), "--no-export", *TINY]
    assert main([*argv, *bad]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err
    assert not (tmp_path / "runs").exists()  # nothing left behind
    assert main(argv) == 0  # the corrected retry is a fresh start
    assert latest_checkpoint(run_dir).name == "model_1.pt"


def test_a_failed_resume_leaves_the_recipe_as_it_was(tmp_path, monkeypatch, capsys):
    run = TrainingRun.start(_tiny_settings(max_iterations=2), tmp_path / "r")
    run.train(progress=False, export=False)
    recipe = (tmp_path / "r" / "run.json").read_bytes()
    config = (tmp_path / "r" / "config.json").read_bytes()
    checkpoint = latest_checkpoint(tmp_path / "r")
    whole = checkpoint.read_bytes()
    checkpoint.write_bytes(whole[: len(whole) // 2])  # the load fails
    assert main(["train", "--resume", str(tmp_path / "r"), "--max-iterations", "9"]) == 2
    assert "corrupt or truncated" in capsys.readouterr().err
    assert (tmp_path / "r" / "run.json").read_bytes() == recipe

    checkpoint.write_bytes(whole)  # the load works; training fails before its first checkpoint
    again = TrainingRun.resume(tmp_path / "r", max_iterations=9)
    assert json.loads((tmp_path / "r" / "run.json").read_text())["settings"][
        "max_iterations"] == 9

    def fail(*args, **kwargs):
        raise DbhlError("the first iteration failed")

    monkeypatch.setattr(again.runner, "_iteration", fail)
    with pytest.raises(DbhlError, match="first iteration failed"):
        again.train(progress=False, export=False)
    assert (tmp_path / "r" / "run.json").read_bytes() == recipe
    assert (tmp_path / "r" / "config.json").read_bytes() == config
    assert latest_checkpoint(tmp_path / "r") == checkpoint


@pytest.mark.parametrize("flag", [["--seed", "3"], ["--backend", "cpu"]])
def test_seed_or_backend_with_resume_is_refused(flag, tmp_path, capsys):
    run = TrainingRun.start(_tiny_settings(max_iterations=1), tmp_path / "r")
    run.train(progress=False, export=False)
    recipe = (tmp_path / "r" / "run.json").read_bytes()
    assert main(["train", "--resume", str(tmp_path / "r"), "--max-iterations", "2", *flag]) == 2
    err = capsys.readouterr().err.strip()
    assert f"drop {flag[0]}" in err and "\n" not in err
    assert (tmp_path / "r" / "run.json").read_bytes() == recipe
    assert latest_checkpoint(tmp_path / "r").name == "model_1.pt"


def _as_if_trained_on_cuda(run_dir: Path) -> None:
    """The files of a run whose learner came from the GPU preset: run.json says cuda and has no
    width overrides, config.json holds the widths the networks were built with."""
    path = run_dir / "run.json"
    recipe = json.loads(path.read_text())
    recipe["settings"]["device"] = "cuda"
    for key in ("actor.hidden_dims", "critic.hidden_dims"):
        recipe["settings"]["learner_overrides"].pop(key)
    path.write_text(json.dumps(recipe))


def test_export_and_resume_rebuild_the_networks_from_the_runs_own_config(tmp_path, capsys):
    run_dir = tmp_path / "r"
    assert main(["train", "--max-iterations", "1", "--run-dir", str(run_dir), "--no-export",
                 *TINY]) == 0
    _as_if_trained_on_cuda(run_dir)
    assert main(["export", str(run_dir), "--out", str(tmp_path / "policy")]) == 0
    from dbhl.export import load_policy

    session, contract = load_policy(tmp_path / "policy")
    assert contract["onnx"]["input_size"] == 279
    assert main(["train", "--resume", str(run_dir), "--device", "cpu", "--max-iterations",
                 "2", "--no-export"]) == 0
    state = load_checkpoint(latest_checkpoint(run_dir))
    assert state["iter"] == 2
    widths = [tuple(v.shape) for k, v in state["actor_state_dict"].items()
              if k.endswith("weight") and v.dim() == 2]
    assert widths[:2] == [(32, 279), (32, 32)]  # the run's 32-32, not a preset's
    capsys.readouterr()


def test_a_checkpoint_of_other_networks_is_one_line_naming_the_shapes(tmp_path, capsys):
    small = TrainingRun.start(_tiny_settings(max_iterations=2), tmp_path / "small")
    small.train(progress=False, export=False)
    wide = _tiny_settings(max_iterations=2)
    wide = TrainSettings(**{**wide.__dict__, "learner_overrides": {
        **wide.learner_overrides, "actor.hidden_dims": "48,32"}})
    other = TrainingRun.start(wide, tmp_path / "wide")
    other.train(progress=False, export=False)
    (tmp_path / "wide" / "model_2.pt").write_bytes((tmp_path / "small" / "model_2.pt")
                                                   .read_bytes())
    assert main(["train", "--resume", str(tmp_path / "wide"), "--max-iterations", "3"]) == 2
    err = capsys.readouterr().err.strip()
    assert "does not fit this run's networks" in err and "\n" not in err
    assert "(32, 279) in the checkpoint, (48, 279) here" in err


def test_version_comes_from_the_package_metadata(capsys):
    from importlib.metadata import version

    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"dbhl {version('dbhl')}"


def test_a_fork_starts_where_its_source_stands_with_the_changed_task(tmp_path, capsys):
    run = TrainingRun.start(_tiny_settings(track=None, max_iterations=2), tmp_path / "src")
    run.train(progress=False, export=False)
    run.env.env_levels[:] = torch.arange(8) % 3
    run.runner.save_run()
    source_files = {p.name: p.read_bytes() for p in (tmp_path / "src").iterdir() if p.is_file()}
    argv = ["train", "--fork", str(tmp_path / "src"), "--run-dir", str(tmp_path / "fork"),
            "--env.commands.forward_on_paths", "true", "--max-iterations", "3", "--no-export"]
    assert main(argv) == 0
    assert "forked src at iteration 2" in capsys.readouterr().out
    fork = TrainingRun.resume(tmp_path / "fork", write=False)
    assert fork.completed_iterations == 3 and fork.task_cfg.commands.forward_on_paths
    assert not TrainingRun.resume(tmp_path / "src", write=False).task_cfg.commands.\
        forward_on_paths
    recipe = json.loads((tmp_path / "fork" / "run.json").read_text())
    assert recipe["forked_from"] == {"run": "src", "checkpoint": "model_2.pt", "iteration": 2,
                                     "env_steps": 2 * 8 * 4,
                                     "changed": {"commands.forward_on_paths": "true"}}
    first = json.loads((tmp_path / "fork" / "segments.json").read_text())[0]
    assert (first["start_iteration"], first["end_iteration"]) == (2, 3)
    assert load_checkpoint(latest_checkpoint(tmp_path / "fork"))["infos"]["tot_timesteps"] == \
        3 * 8 * 4  # the source's steps counted on, not again
    # the source run is untouched, and a resume of the fork keeps its origin
    assert {p.name: p.read_bytes() for p in (tmp_path / "src").iterdir() if p.is_file()} == \
        source_files
    assert main(["train", "--resume", str(tmp_path / "fork"), "--max-iterations", "4",
                 "--no-export"]) == 0
    assert json.loads((tmp_path / "fork" / "run.json").read_text())["forked_from"] == \
        recipe["forked_from"]
    from dbhl.experiments.lineage import update_lineage

    record = update_lineage(tmp_path / "fork", evaluate=False, log=lambda *_: None)
    assert record["forked_from"] == recipe["forked_from"]  # the record says where it began
    assert [s["start_iteration"] for s in record["segments"]] == [2, 3]


@pytest.mark.parametrize("extra, message", [
    ([], "at least one --env"),
    (["--env.commands.forward_on_paths", "maybe"], "--env override"),
    (["--env.commands.forward_on_paths", "true", "--seed", "3"], "drop --seed"),
    (["--learner.actor.hidden_dims", "8,8"], "a fork may change only"),
    (["--learner.algorithm.value_heads", "single"], "a fork may change only"),
    (["--learner.algorithm.entropy_coef", "-1"], "--learner override"),
    (["--learner.algorithm.schedule", "cosine"], "--learner override"),
    (["--learner.num_steps_per_env", "0"], "--learner override"),
    (["--learner.num_steps_per_env", "4.5"], "--learner override"),
])
def test_bad_fork_input_is_one_line(extra, message, tmp_path, capsys):
    run = TrainingRun.start(_tiny_settings(max_iterations=1), tmp_path / "src")
    run.train(progress=False, export=False)
    capsys.readouterr()
    assert main(["train", "--fork", str(tmp_path / "src"), "--run-dir", str(tmp_path / "f"),
                 *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err
    assert not (tmp_path / "f").exists()
    assert main(["train", "--fork", str(tmp_path / "src"), "--run-dir", str(tmp_path / "src"),
                 "--env.commands.forward_on_paths", "true"]) == 2
    assert "already holds a run" in capsys.readouterr().err


def test_a_fork_may_change_the_ppo_update_and_keeps_the_networks(tmp_path, capsys):
    """A learner-only fork (entropy, a fixed rate): it starts from the source's networks, the
    optimizer runs at the asked rate, config.json and run.json say what changed, and a resume
    of the fork keeps it."""
    run = TrainingRun.start(_tiny_settings(max_iterations=2), tmp_path / "src")
    run.train(progress=False, export=False)
    source = load_checkpoint(latest_checkpoint(tmp_path / "src"))
    unwritten = TrainingRun.fork(tmp_path / "src", tmp_path / "unwritten", {},
                                 learner_overrides={"algorithm.entropy_coef": "0"}, write=False)
    for key, saved in source["actor_state_dict"].items():
        assert torch.equal(unwritten.runner.alg._raw_actor.state_dict()[key], saved)
    assert not (tmp_path / "unwritten").exists()
    argv = ["train", "--fork", str(tmp_path / "src"), "--run-dir", str(tmp_path / "fork"),
            "--learner.algorithm.entropy_coef", "0", "--learner.algorithm.schedule", "fixed",
            "--learner.algorithm.learning_rate", "2.5e-4", "--max-iterations", "3",
            "--no-export"]
    assert main(argv) == 0
    assert "learner.algorithm.entropy_coef=0" in capsys.readouterr().out
    fork = TrainingRun.resume(tmp_path / "fork", write=False)
    alg = fork.runner.alg
    assert (alg.entropy_coef, alg.schedule) == (0.0, "fixed")
    assert set(alg._raw_actor.state_dict()) == set(source["actor_state_dict"])
    config = json.loads((tmp_path / "fork" / "config.json").read_text())["learner"]
    assert config["algorithm"]["entropy_coef"] == 0.0
    assert config["algorithm"]["learning_rate"] == 2.5e-4
    assert config["actor"] == json.loads((tmp_path / "src" / "config.json").read_text())[
        "learner"]["actor"]
    recipe = json.loads((tmp_path / "fork" / "run.json").read_text())
    assert recipe["forked_from"]["changed"] == {
        "learner.algorithm.entropy_coef": "0", "learner.algorithm.schedule": "fixed",
        "learner.algorithm.learning_rate": "2.5e-4"}
    # the fork's iteration ran at the asked rate, not at the source's adapted one (a fixed
    # schedule never sets the optimizer's rate itself)
    rates = [[g["lr"] for g in c["optimizer_state_dict"]["param_groups"]]
             for c in (source, load_checkpoint(latest_checkpoint(tmp_path / "fork")))]
    assert rates[1] == [2.5e-4] and rates[0] != [2.5e-4]


def test_a_fork_may_change_the_rollout_length_and_counts_env_steps_from_the_fork_point(
        tmp_path):
    """8 worlds x 4 steps for 2 iterations (64 env steps), then a fork at 8 x 6 for 2 more:
    the segment record, the training log and a resume of the fork all count 48 per iteration
    on from 64, not the fork's iterations times its own rollout."""
    from dbhl.learner.curves import write_log_csv
    from dbhl.learner.segments import read_segments

    TrainingRun.start(_tiny_settings(max_iterations=2), tmp_path / "src").train(
        progress=False, export=False)
    fork = TrainingRun.fork(tmp_path / "src", tmp_path / "fork", {}, max_iterations=4,
                            learner_overrides={"num_steps_per_env": "6"})
    fork.train(progress=False, export=False)
    (segment,) = read_segments(tmp_path / "fork")
    assert (segment["start_env_steps"], segment["end_env_steps"]) == (64, 64 + 2 * 48)
    rows = write_log_csv(tmp_path / "fork").read_text().splitlines()
    steps = {int(r.split(",")[0]): int(r.split(",")[1]) for r in rows[1:]}
    assert steps == {2: 64 + 48, 3: 64 + 96}
    resumed = TrainingRun.resume(tmp_path / "fork", write=False)
    assert resumed.runner.cfg["num_steps_per_env"] == 6
    assert json.loads((tmp_path / "fork" / "run.json").read_text())["forked_from"][
        "changed"] == {"learner.num_steps_per_env": "6"}


def test_episode_census_tabulates_why_episodes_end_at_the_runs_training_level(tmp_path, capsys):
    from dbhl.experiments.episodes import episode_census

    run = TrainingRun.start(_tiny_settings(track=None, max_iterations=1), tmp_path / "r")
    run.train(progress=False, export=False)
    run.env.env_levels[:] = 2
    run.env.restore_training_level(1.0)  # the paper's full command ranges
    run.runner.save_run()
    census = episode_census(tmp_path / "r", steps=150, log=lambda *_: None)
    assert census["training_level"] == 1.0 and census["episodes"] >= 8
    everything = census["groups"]["all"][0]
    assert everything["episodes"] == census["episodes"]
    # an untrained actor falls before it walks anywhere: no episode lasts or earns a level,
    # and those that walked less than half what their command asked go down from level 2
    assert everything["time_out"] == 0 and everything["up"] == 0
    assert everything["down"] > 0
    falls = ("tilt", "off_path", "height", "body_contact", "unstable")
    assert max(everything[k] for k in falls) > 0
    # commands were drawn at s = 1 (not at the s = 0 the env was built with): lateral ones too
    lateral = {r["name"]: r["episodes"] for r in census["groups"]["command |v_y| (m/s)"]}
    assert sum(lateral.get(k, 0) for k in ("0.05-0.1", "0.1+")) > 0
    assert sum(r["episodes"] for r in census["groups"]["tile"]) == census["episodes"]
    assert main(["episodes", str(tmp_path / "r"), "--steps", "0"]) == 2
    assert "--steps 0" in capsys.readouterr().err
    # the run's own pushes kick worlds during the census; with both ranges 0 none is kicked
    # and the census says so (the run's config on disk is untouched)
    assert census["push"]["enabled"] and census["push"]["pushes"] > 0
    calm = episode_census(tmp_path / "r", steps=150, push=0, angular_push=0, log=lambda *_: None)
    assert calm["push"] == {"enabled": False, "interval_mean_s": 6.0, "lin_vel_xy": [0.0, 0.0],
                            "ang_vel": [0.0, 0.0], "pushes": 0}
    # a mean interval of 0.3 s instead of the run's 6 s: ~20x the kicks in the same 3 s
    often = episode_census(tmp_path / "r", steps=150, push_interval=0.3, log=lambda *_: None)
    assert often["push"]["interval_mean_s"] == 0.3
    assert often["push"]["pushes"] > 5 * census["push"]["pushes"]
    assert json.loads((tmp_path / "r" / "config.json").read_text())["env"]["randomization"][
        "push"]["enabled"]
    assert main(["episodes", str(tmp_path / "r"), "--push", "-1"]) == 2
    assert "push" in capsys.readouterr().err
    assert main(["episodes", str(tmp_path / "r"), "--push-interval", "0"]) == 2
    assert "push_interval" in capsys.readouterr().err
    # Table II rows switched off for the census: the worlds run the nominal model, and the
    # census names the rows; the run's rows are drawn otherwise
    assert census["randomization_off"] == []
    nominal = episode_census(tmp_path / "r", steps=150, randomization_off=("friction", "kp"),
                             log=lambda *_: None)
    assert nominal["randomization_off"] == ["friction", "kp"]
    assert main(["episodes", str(tmp_path / "r"), "--steps", "5", "--randomization-off",
                 "all"]) == 0
    assert "randomization off: push, action_delay" in capsys.readouterr().out
    assert main(["episodes", str(tmp_path / "r"), "--randomization-off", "gravity"]) == 2
    assert "randomization row" in capsys.readouterr().err


def test_a_fork_that_adds_a_reward_term_grows_a_value_head_and_keeps_the_others(tmp_path):
    """The source's config.json predates the term (no path_offset weight): the fork may still
    switch it on; the critic's other heads and their Adam moments come over by name, the new
    head starts at V = 0 with zero moments, and the fork trains."""
    run = TrainingRun.start(_tiny_settings(max_iterations=2), tmp_path / "src")
    run.train(progress=False, export=False)
    config = json.loads((tmp_path / "src" / "config.json").read_text())
    del config["env"]["rewards"]["weights"]["path_offset"]
    (tmp_path / "src" / "config.json").write_text(json.dumps(config))
    source = load_checkpoint(latest_checkpoint(tmp_path / "src"))
    fork = TrainingRun.fork(tmp_path / "src", tmp_path / "fork",
                            {"rewards.weights.path_offset": "-2.0"}, max_iterations=3)
    alg = fork.runner.alg
    old, new = source["reward_names"], list(alg.reward_names)
    assert alg.regrown_heads == (["path_offset"], [])
    assert "path_offset" not in old and set(new) == {*old, "path_offset"}
    _, layer = alg._output_layer()
    saved_w = source["critic_state_dict"]["mlp.4.weight"]  # 32, 32 hidden: the third Linear
    assert saved_w.shape[0] == len(old) == layer.weight.shape[0] - 1
    for i, name in enumerate(new):
        row = layer.weight.detach()[i]
        if name == "path_offset":
            assert (row == 0).all() and layer.bias.detach()[i] == 0
        else:
            torch.testing.assert_close(row, saved_w[old.index(name)])
    moments = alg.optimizer.state[layer.weight]
    assert moments["exp_avg"].shape == layer.weight.shape
    assert (moments["exp_avg_sq"][new.index("path_offset")] == 0).all()
    assert moments["exp_avg_sq"][new.index(old[0])].abs().sum() > 0
    fork.train(progress=False, export=False)
    trained = load_checkpoint(latest_checkpoint(tmp_path / "fork"))
    assert trained["reward_names"] == new and trained["iter"] == 3
    # a resume is no fork: a checkpoint with other heads stays an error
    with pytest.raises(DbhlError, match="value heads"):
        TrainingRun.resume(tmp_path / "src" / "model_2.pt", write=False).runner.load(
            str(latest_checkpoint(tmp_path / "fork")))
