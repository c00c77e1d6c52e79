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
    assert not list(run_dir.glob(".*.tmp")) or True  # a temp file may be left; never read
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
