"""`dbhl experiment --quick`: every stage runs, the outputs aggregate over seeds, and a second
run skips the finished stages (resume)."""

from __future__ import annotations

import json

import pytest

from dbhl.cli.main import main
from dbhl.experiments.runner import aggregate


def test_quick_ablation_runs_then_resumes_without_redoing_stages(tmp_path, capsys):
    out = tmp_path / "zmp"
    assert main(["experiment", "ablation", "zmp", "--quick", "--out", str(out)]) == 0
    result = json.loads((out / "experiment.json").read_text())
    assert set(result["summary"]) == {"DBHL", "DBHL w/o ZMP"}
    assert result["summary"]["DBHL"]["flat"]["0.35"]["seeds"] == 2
    assert (out / "table.md").read_text().count("| DBHL w/o ZMP |") == 2
    for arm in ("dbhl", "dbhl_w_o_zmp"):
        for seed in (0, 1):
            assert (out / "runs" / arm / f"seed{seed}" / "policy.onnx").is_file()
            assert (out / "eval" / arm / f"seed{seed}" / "eval.json").is_file()
    mtime = (out / "runs" / "dbhl" / "seed0" / "policy.onnx").stat().st_mtime_ns
    capsys.readouterr()
    assert main(["experiment", "ablation", "zmp", "--quick", "--out", str(out)]) == 0
    log = capsys.readouterr().out
    assert log.count(": trained (") == 4 and log.count(": evaluated (") == 4
    assert (out / "runs" / "dbhl" / "seed0" / "policy.onnx").stat().st_mtime_ns == mtime


def test_aggregate_is_the_mean_and_std_over_seeds():
    a = {"flat": {"0.25": {"success_rate": 0.2, "mxd": 1.0, "episodes": 10}}}
    b = {"flat": {"0.25": {"success_rate": 0.6, "mxd": 3.0, "episodes": 10}}}
    m = aggregate([a, b])["flat"]["0.25"]
    assert m["success_rate"] == pytest.approx(0.4) and m["success_std"] == pytest.approx(0.2)
    assert m["mxd"] == pytest.approx(2.0) and m["mxd_std"] == pytest.approx(1.0)
    assert m["seeds"] == 2 and m["episodes"] == 20


@pytest.mark.parametrize("argv, message", [
    (["experiment", "ablation", "magic"], "ablation 'magic'"),
    (["experiment", "table1", "--runs", "Nobody=/x", "--quick"], "--runs names ['Nobody']"),
    (["experiment", "table1", "--runs", "broken", "--quick"], "ARM=RUN_DIR"),
    (["experiment", "table1", "--runs", "DBHL=/nonexistent"], "is not a directory"),
    (["experiment", "walk", "--arms", "x=rewards.zmp=1"], "allowed: env.<path>=VALUE"),
])
def test_bad_experiment_input_is_one_line(argv, message, capsys, tmp_path):
    assert main([*argv, "--out", str(tmp_path / "x")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x").exists()  # refused before anything was written


def test_runs_without_an_export_name_the_command_that_makes_one(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "model_3.pt").write_bytes(b"x")
    assert main(["experiment", "table1", "--runs", f"DBHL={run}", "--out",
                 str(tmp_path / "x")]) == 2
    assert f"dbhl export {run} --out {run}" in capsys.readouterr().err
    (run / "model_3.pt").unlink()
    assert main(["experiment", "table1", "--runs", f"DBHL={run}", "--out",
                 str(tmp_path / "x")]) == 2
    assert "neither an exported policy" in capsys.readouterr().err


def test_the_terrain_level_curve_keeps_every_iteration_and_reads_a_run_without_events(tmp_path):
    import numpy as np
    from torch.utils.tensorboard import SummaryWriter

    from dbhl.experiments.runner import scalar_curve
    from dbhl.learner.curves import write_log_csv

    tag = "Curriculum/terrain_level"
    n = 10_050  # more than TensorBoard's default sample of 10,000 scalars per tag
    (tmp_path / "config.json").write_text(json.dumps(
        {"env": {"num_envs": 2}, "learner": {"num_steps_per_env": 5}}))  # 10 steps/iteration
    with SummaryWriter(str(tmp_path)) as w:
        for it in range(n):
            w.add_scalar(tag, it / n, it)
    steps, values = scalar_curve(tmp_path, tag)
    assert len(values) == n and values[-1] == np.float32((n - 1) / n)
    write_log_csv(tmp_path)
    for f in tmp_path.glob("events.out.tfevents.*"):
        f.unlink()
    steps, values = scalar_curve(tmp_path, tag)  # the log alone, as a cloned lineage has it
    assert len(values) == n and steps[0] == 10 and steps[-1] == 10 * n
    empty = tmp_path / "new"
    empty.mkdir()
    (empty / "config.json").write_text((tmp_path / "config.json").read_text())
    assert [len(a) for a in scalar_curve(empty, tag)] == [0, 0]
