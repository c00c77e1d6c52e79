"""Sim-to-sim evaluation: the metrics on known cases, a scripted robot, the outputs, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dbhl.cli.main import main
from dbhl.errors import DbhlError
from dbhl.eval.evaluate import evaluate, setting_terrain, write_outputs
from dbhl.eval.metrics import summarize
from dbhl.eval.rollout import SimToSim, random_pushes, single_push
from dbhl.eval.settings import EvalConfig, sim_settings
from dbhl.runtime.policy import OnnxPolicy


def test_metrics_on_synthetic_trajectories():
    m = summarize(np.array([0.0, 4.0, 5.0, 3.99]))
    assert m["success_rate"] == 0.5 and m["success_std"] == 0.5
    assert m["mxd"] == pytest.approx(3.2475) and m["episodes"] == 4
    assert m["mxd_std"] == pytest.approx(np.std([0.0, 4.0, 5.0, 3.99]))
    still = summarize(np.zeros(100))
    assert still == {"success_rate": 0.0, "success_std": 0.0, "mxd": 0.0, "mxd_std": 0.0,
                     "episodes": 100}
    with pytest.raises(DbhlError):
        summarize(np.array([np.nan]))


@pytest.fixture(scope="module")
def zero_policy(tmp_path_factory):
    """An exported policy whose actions are exactly 0 (PD at the default pose): the actor's
    last layer zeroed before export, so it is a real ONNX + contract through the real path."""
    import torch

    from dbhl.learner.run import TrainingRun, TrainSettings

    root = tmp_path_factory.mktemp("zero")
    run = TrainingRun.start(TrainSettings(num_envs=2, max_iterations=1,
                                          env_overrides={"track": "flat_0.35"},
                                          learner_overrides={"actor.hidden_dims": "16",
                                                             "critic.hidden_dims": "16"}),
                            root / "run")
    last = run.runner.alg.actor.mlp[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()
    run.export(root / "policy")
    return root / "policy"


def test_a_robot_that_stands_still_has_zero_displacement_and_no_success(zero_policy):
    policy = OnnxPolicy(zero_policy)
    sim = sim_settings("eval", policy.contract)
    runner = SimToSim(policy, setting_terrain("flat", 0.35, EvalConfig()), 4,
                      timestep=sim.timestep, substeps=sim.substeps)
    out = runner.run(0.6, speed=0.0)  # the PD holds the default pose for well over 0.6 s
    assert not out.fell.any()
    assert np.abs(out.x_displacement).max() < 0.05  # it starts to tip, slowly
    assert summarize(out.x_displacement)["success_rate"] == 0.0
    # without a walking policy the robot falls within a few seconds: a fall is detected and
    # its x-displacement frozen at the fall
    out = runner.run(6.0, speed=0.3)
    assert out.fell.all() and np.isfinite(out.fall_time).all()
    assert np.abs(out.x_displacement).max() < 1.5


def test_a_push_moves_the_robot_sideways(zero_policy):
    policy = OnnxPolicy(zero_policy)
    sim = sim_settings("eval", policy.contract)
    runner = SimToSim(policy, setting_terrain("flat", 1.0, EvalConfig()), 2,
                      timestep=sim.timestep, substeps=sim.substeps)
    calm = runner.run(0.3, 0.0, record=True)
    pushed = runner.run(0.3, 0.0, push=single_push(2, 0.1, 0.6), record=True)
    assert np.abs(calm.lateral[-1]).max() < 0.01
    assert pushed.lateral[-1].min() > 0.03  # 0.6 m/s for ~0.2 s, slowed by the feet
    assert np.isfinite(calm.zmp_distance).all()  # standing: the ZMP is defined throughout
    pushes = random_pushes(50, 25.0, 0.6, 6.0, np.random.default_rng(0))
    n = np.isfinite(pushes.times).sum(0)
    assert 1.5 < n.mean() < 7.0 and np.abs(pushes.delta_v).max() <= 0.6


def test_evaluate_writes_json_table_and_plot(zero_policy, tmp_path):
    cfg = EvalConfig(terrains=("flat", "stairs"), widths=(0.25, 0.35), episodes=3,
                     duration_s=1.0, sim="train")
    report = evaluate(zero_policy, cfg, progress=False)
    res = report["results"]
    assert set(res) == {"flat", "stairs"} and set(res["flat"]) == {"0.25", "0.35"}
    for by_width in res.values():
        for m in by_width.values():
            assert {"success_rate", "success_std", "mxd", "mxd_std", "episodes"} <= set(m)
            assert m["episodes"] == 3
    paths = write_outputs(report, tmp_path)
    assert json.loads(paths["json"].read_text())["results"] == json.loads(json.dumps(res))
    table = paths["table"].read_text()
    assert "| policy | success |" in table and "stairs 0.35" in table
    assert paths["plot"].stat().st_size > 1000


@pytest.mark.parametrize("argv, message", [
    (["eval", "/no/such/policy"], "does not exist"),
    (["eval", "{policy}", "--widths", "0.05"], "width=0.05 is out of range"),
    (["eval", "{policy}", "--terrains", "ice"], "unknown terrain 'ice'"),
    (["eval", "{policy}", "--track", "moon"], "unknown track 'moon'"),
])
def test_bad_eval_input_is_one_line(argv, message, zero_policy, capsys):
    argv = [a.replace("{policy}", str(zero_policy)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err


def test_a_policy_json_that_does_not_match_its_onnx_is_refused(zero_policy, tmp_path, capsys):
    import shutil

    shutil.copy(zero_policy / "policy.onnx", tmp_path / "policy.onnx")
    contract = json.loads((zero_policy / "policy.json").read_text())
    contract["onnx"]["input_size"] = 47
    (tmp_path / "policy.json").write_text(json.dumps(contract))
    assert main(["eval", str(tmp_path)]) == 2
    assert "takes 279 observations but policy.json says 47" in capsys.readouterr().err
