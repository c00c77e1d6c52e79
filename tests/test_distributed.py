"""Two training ranks on CPU with the gloo backend (what `torchrun --nproc-per-node G -m dbhl
train` does on GPUs with NCCL): each rank its own worlds and seed, parameters broadcast at the
start and gradients all-reduced, so both ranks end with the same networks; only rank 0 writes."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import torch
import torch.multiprocessing as mp


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rank(rank: int, world: int, port: int, root: str) -> None:
    os.environ.update({"WORLD_SIZE": str(world), "RANK": str(rank), "LOCAL_RANK": str(rank),
                       "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(port),
                       "DBHL_NO_PROGRESS": "1", "OMP_NUM_THREADS": "1"})
    torch.set_num_threads(1)
    from dbhl.learner.run import TrainingRun, TrainSettings

    learner = {"num_steps_per_env": "4", "actor.hidden_dims": "16", "critic.hidden_dims": "16",
               "algorithm.num_learning_epochs": "1", "algorithm.num_mini_batches": "1"}
    run = TrainingRun.start(TrainSettings(num_envs=4, max_iterations=3,
                                          env_overrides={"track": "flat_0.35", "sim.nthread": "1"},
                                          learner_overrides=learner), Path(root) / "run")
    seed_obs = run.env.get_observations()["policy"].sum().item()
    run.train(progress=False, export=False)
    params = torch.cat([p.detach().flatten() for p in run.runner.alg.actor.parameters()])
    torch.save({"params": params, "seed_obs": seed_obs, "task_seed": run.task_cfg.seed},
               Path(root) / f"rank{rank}.pt")
    torch.distributed.destroy_process_group()


def test_two_gloo_ranks_train_in_lockstep(tmp_path):
    mp.spawn(_rank, args=(2, _free_port(), str(tmp_path)), nprocs=2, join=True)
    r0 = torch.load(tmp_path / "rank0.pt", weights_only=True)
    r1 = torch.load(tmp_path / "rank1.pt", weights_only=True)
    assert (r0["task_seed"], r1["task_seed"]) == (0, 1)  # each rank its own seed
    torch.testing.assert_close(r0["params"], r1["params"], rtol=0, atol=1e-6)
    run = tmp_path / "run"
    assert (run / "model_3.pt").is_file() and (run / "run.json").is_file()
    assert len(list(run.glob("events.out.tfevents.*"))) == 1  # rank 0's only
