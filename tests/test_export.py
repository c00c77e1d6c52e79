"""The exported policy: ONNX equals the torch actor, policy.json round-trips and matches the
task's layout, and mismatched files are one-line errors."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

import dbhl
from dbhl.cli.main import main
from dbhl.errors import DbhlError
from dbhl.export import load_contract, load_policy
from dbhl.learner.run import TrainingRun, TrainSettings


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    learner = {"num_steps_per_env": "4", "actor.hidden_dims": "64,32",
               "critic.hidden_dims": "32,32", "algorithm.num_learning_epochs": "1"}
    run = TrainingRun.start(TrainSettings(num_envs=4, max_iterations=2,
                                          env_overrides={"track": "flat_0.35"},
                                          learner_overrides=learner), root / "run")
    run.train(progress=False, export=True)
    return run


def test_onnx_equals_the_torch_actor_on_random_observations(trained):
    session, contract = load_policy(trained.run_dir)
    actor = trained.runner.alg.get_policy()
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(64, contract["onnx"]["input_size"], generator=gen) * 3.0
    from tensordict import TensorDict

    with torch.no_grad():
        expected = actor(TensorDict({"policy": obs}, batch_size=[64])).numpy()
    got = session.run(None, {"obs": obs.numpy()})[0]
    np.testing.assert_allclose(got, expected, atol=1e-5, rtol=0)
    assert np.abs(expected).max() > 1e-3  # not a trivially zero policy


def test_policy_json_round_trips_and_matches_the_task_layout(trained):
    contract = load_contract(trained.run_dir / "policy.json")
    env = trained.env
    assert contract == json.loads(json.dumps(contract))
    assert contract["observations"] == json.loads(json.dumps(env.observations.layouts()))
    assert contract["onnx"]["input_size"] == env.get_observations()["policy"].shape[1] == 279
    assert contract["onnx"]["output_size"] == env.num_actions == 21
    assert contract["actions"]["joints"] == list(env.action_joints)
    assert contract["control_dt"] == pytest.approx(0.02)
    assert contract["source"]["iteration"] == 2
    names = [t["name"] for t in contract["observations"]["policy"]]
    assert names[0] == "command" and all(t["history"] in (1, 4) for t in
                                         contract["observations"]["policy"])


def test_export_command_writes_the_same_policy(trained, tmp_path):
    assert main(["export", str(trained.run_dir), "--out", str(tmp_path)]) == 0
    a, _ = load_policy(trained.run_dir)
    b, contract = load_policy(tmp_path)
    x = np.random.default_rng(0).normal(size=(5, 279)).astype(np.float32)
    np.testing.assert_allclose(a.run(None, {"obs": x})[0], b.run(None, {"obs": x})[0],
                               atol=1e-6)


def test_mismatched_or_missing_contracts_are_clear_errors(trained, tmp_path):
    shutil.copy(trained.run_dir / "policy.onnx", tmp_path / "policy.onnx")
    with pytest.raises(DbhlError, match="no policy contract"):
        load_policy(tmp_path)
    contract = load_contract(trained.run_dir)
    contract["onnx"]["input_size"] = 100
    (tmp_path / "policy.json").write_text(json.dumps(contract))
    with pytest.raises(DbhlError, match="takes 279 observations but policy.json says 100"):
        load_policy(tmp_path)
    contract = load_contract(trained.run_dir)
    contract["control_dt"] = 0.01
    (tmp_path / "policy.json").write_text(json.dumps(contract))
    with pytest.raises(DbhlError, match="not the contract exported"):
        load_policy(tmp_path)
    (tmp_path / "policy.json").write_text("{")
    with pytest.raises(DbhlError, match="not valid JSON"):
        load_policy(tmp_path)
    (tmp_path / "policy.onnx").write_bytes(b"junk")
    (tmp_path / "policy.json").write_text(json.dumps(load_contract(trained.run_dir)))
    with pytest.raises(DbhlError, match="not a loadable ONNX"):
        load_policy(tmp_path)


@pytest.mark.parametrize("which", ["SHIPPED", "PREVIOUS"])
def test_the_shipped_policies_load_and_match_the_current_task(which):
    """`make demo` runs the shipped policy: its contract must still be this code's task."""
    from dbhl.cli import demo
    from dbhl.task.env import DbhlEnv
    from dbhl.task.registry import make_task_config

    shipped = getattr(demo, which)
    session, contract = load_policy(shipped)
    env = DbhlEnv(make_task_config(contract["task"], num_envs=1, track="flat_0.35"))
    assert contract["observations"]["policy"] == json.loads(json.dumps(
        env.observations.layouts()["policy"]))
    assert contract["actions"]["joints"] == list(env.action_joints)
    if which == "PREVIOUS":
        assert contract["source"]["iteration"] == 378 and contract["source"]["env_steps"] > 4e6
    else:  # its lineage's: a segment of that record ends at this iteration, evaluated alike
        results = json.loads((shipped / "RESULTS.json").read_text())
        lineage = Path(dbhl.__file__).parents[1] / results["lineage"]
        assert contract["source"]["run"] == lineage.name
        record = json.loads((lineage / "LINEAGE.json").read_text())
        ends = {s["end_iteration"]: s for s in record["segments"]}
        segment = ends[contract["source"]["iteration"]]
        assert contract["source"]["env_steps"] == segment["end_env_steps"]
        assert results["iteration"] == segment["end_iteration"]
        for name, entry in segment["eval"].items():
            assert results["eval"][name] == entry
    obs = env.get_observations()["policy"].numpy()
    assert np.isfinite(session.run(None, {"obs": obs})[0]).all()


def test_the_contract_names_its_source_without_machine_paths(trained):
    source = load_contract(trained.run_dir)["source"]
    assert source["run"] == "run" and source["checkpoint"] == "model_2.pt"
    assert str(trained.run_dir.parent) not in json.dumps(source)


def test_nothing_shipped_holds_a_path_of_the_machine_it_was_made_on():
    assets = Path(dbhl.__file__).parent / "assets"
    files = [p for p in sorted(assets.rglob("*")) if p.is_file()]
    assert any(p.name == "policy.onnx" for p in files)
    found = [str(p.relative_to(assets)) for p in files
             if any(s in p.read_bytes() for s in (b"/work/", b"/tmp/", b"/root/", b"/home/"))]
    assert found == []


def test_the_shipped_folder_plots_from_its_training_log(tmp_path):
    from dbhl.cli.demo import PREVIOUS as SHIPPED

    assert main(["plot", str(SHIPPED), "--out", str(tmp_path / "curves.png")]) == 0
    assert (tmp_path / "curves.png").stat().st_size > 10_000


def test_resuming_the_shipped_folder_says_which_keys_it_filled(tmp_path, capsys):
    """Its config.json predates keys the task has now: they are filled as the code behaved
    then (and said), the Warp-only ones silently; the checkpoint loads into the same networks."""
    from dbhl.cli.demo import PREVIOUS as SHIPPED

    copy = tmp_path / "dbhl-cpu"
    shutil.copytree(SHIPPED, copy)
    run = TrainingRun.resume(copy, num_envs=2, write=False)
    out = capsys.readouterr().out
    assert run.completed_iterations == 378
    assert "env.rewards.air_time_mode='touchdown'" in out
    assert "env.training_curriculum (today's defaults but enabled=False)" in out
    assert "env.randomization.push.lin_vel_y=None" in out
    assert run.task_cfg.randomization.push.lin_vel_y is None
    assert "env.rewards.feet_inline_gap=None" in out
    assert run.task_cfg.rewards.feet_inline_gap is None
    assert "njmax" not in out and "nconmax" not in out and "differs" not in out
    assert run.task_cfg.rewards.weights["alive"] == 4.0  # the run's own reward, not today's
    assert "termination" not in run.task_cfg.rewards.weights
    assert not run.task_cfg.training_curriculum.enabled


def test_an_unwritable_out_is_one_line_before_the_work(trained, tmp_path, monkeypatch, capsys):
    import dbhl.learner.curves

    blocker = tmp_path / "a-file"
    blocker.write_text("")

    def no_work(*args, **kwargs):
        raise AssertionError("the work began before --out was checked")

    monkeypatch.setattr(TrainingRun, "resume", no_work)
    monkeypatch.setattr(dbhl.learner.curves, "plot_curves", no_work)
    for argv in (["export", str(trained.run_dir), "--out", str(blocker / "policy")],
                 ["plot", str(trained.run_dir), "--out", str(blocker / "c.png")],
                 ["demo", "--no-video", "--out", str(blocker / "demo")]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert "a-file" in err and "not a directory" in err and "\n" not in err, err
    assert blocker.read_text() == ""


def test_an_os_error_inside_a_command_is_one_line(tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    assert main(["model", "--out", str(blocker / "h1_2.xml")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("dbhl model: error: ") and "a-file" in err
    assert "\n" not in err and "Traceback" not in err


def test_check_writable_dir_checks_without_creating(tmp_path):
    from dbhl.files import check_writable_dir

    assert check_writable_dir(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert not (tmp_path / "a").exists() and list(tmp_path.iterdir()) == []
    (tmp_path / "f").write_text("x")
    with pytest.raises(DbhlError, match="--out .* is not a directory"):
        check_writable_dir(tmp_path / "f")


def test_the_demo_report_names_policies_without_machine_paths(tmp_path, monkeypatch):
    """The report and eval.json name the shipped policy inside the package, not where this
    machine keeps it (a short evaluation: 1 s episodes, no benchmark, no scene files)."""
    import functools

    import dbhl.cli.demo
    import dbhl.eval.settings

    monkeypatch.setattr(dbhl.eval.settings, "EvalConfig",
                        functools.partial(dbhl.eval.settings.EvalConfig, duration_s=1.0))
    monkeypatch.setattr(dbhl.cli.demo, "_bench", lambda out, worlds: [])
    monkeypatch.setattr(dbhl.cli.demo, "_scene_files", lambda out: None)
    out = tmp_path / "demo"
    assert main(["demo", "--episodes", "1", "--no-video", "--out", str(out)]) == 0
    machine = str(Path(dbhl.__file__).resolve().parents[1])
    report = (out / "README.md").read_text()
    assert "`dbhl/assets/policies/dbhl`" in report and machine not in report
    for track in ("realworld", "flat_0.35"):
        text = (out / "eval" / track / "eval.json").read_text()
        assert json.loads(text)["policy"] == "dbhl/assets/policies/dbhl"
        assert machine not in text


def test_shown_path_is_relative_to_the_package_or_the_report(tmp_path):
    from dbhl.cli.demo import PREVIOUS as SHIPPED
    from dbhl.cli.demo import shown_path

    assert shown_path(SHIPPED, tmp_path) == "dbhl/assets/policies/dbhl-cpu"
    assert shown_path(tmp_path / "train", tmp_path) == "train"
    assert shown_path("policies/mine", tmp_path) == "policies/mine"
