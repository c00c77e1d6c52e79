"""The benchmarks run end to end on a tiny workload and report what they promise (no timing
is asserted: a timed test is not a benchmark)."""

from __future__ import annotations

import json

from dbhl.bench.physics import BenchConfig, format_table, run_physics_bench
from dbhl.bench.task import TaskBenchConfig, run_task_bench
from dbhl.cli.main import main


def test_physics_bench_reports_its_figures():
    r = run_physics_bench(BenchConfig(num_worlds=4, control_steps=4, reset_every=2, warmup=1))
    for key in ("backend_steps_per_s", "raw_steps_per_s", "ratio", "single_thread_steps_per_s"):
        assert r[key] > 0
    assert abs(r["ratio"] - r["backend_steps_per_s"] / r["raw_steps_per_s"]) < 1e-12
    assert "ratio to floor" in format_table(r)


def test_task_bench_reports_its_figures():
    r = run_task_bench(TaskBenchConfig(num_worlds=4, blocks=2, block_steps=2, warmup=1))
    assert r["task_steps_per_s"] > 0 and r["raw_steps_per_s"] > 0
    assert 0 < r["physics_fraction"] < 1


def test_bench_json_keys(capsys):
    assert main(["bench", "--worlds", "2", "--control-steps", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"backend_steps_per_s", "raw_steps_per_s", "ratio",
            "single_thread_steps_per_s"} <= set(out)
