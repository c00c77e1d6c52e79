"""A training lineage: segments recorded by the runner, the record and its fixed evaluation."""

from __future__ import annotations

import json

import pytest

from dbhl.errors import DbhlError
from dbhl.experiments.lineage import (
    _cell,
    kick_summary,
    legs_summary,
    markdown_tables,
    narrow,
    setting_metrics,
    update_lineage,
    walks,
)
from dbhl.learner.run import TrainingRun, TrainSettings
from dbhl.learner.segments import read_segments

LEARNER = {"num_steps_per_env": "4", "actor.hidden_dims": "16", "critic.hidden_dims": "16",
           "algorithm.num_learning_epochs": "1", "algorithm.num_mini_batches": "1"}


def _settings(iterations: int) -> TrainSettings:
    return TrainSettings(num_envs=4, max_iterations=iterations,
                         env_overrides={"track": "flat_0.35",  # episodes end: Episode_* tags
                                        "terminations.episode_length_s": "0.1"},
                         learner_overrides=LEARNER)


def test_segments_then_record_then_resume(tmp_path):
    run_dir = tmp_path / "run"
    TrainingRun.start(_settings(2), run_dir).train(progress=False)
    seg = read_segments(run_dir)
    assert [(s["start_iteration"], s["end_iteration"], s["env_steps"]) for s in seg] == \
        [(0, 2, 32)]
    assert seg[0]["stopped_by"] == "iterations" and seg[0]["env_steps_per_s"] > 0
    assert seg[0]["code"] and seg[0]["host"]["cpus"] >= 1

    said: list[str] = []
    record = update_lineage(run_dir, episodes=1, log=said.append)
    last = record["segments"][-1]
    assert set(last["eval"]) == {"walk", "walk_0.3", "walk_10ms", "stand", "narrow",
                                 "narrow_30", "realworld", "narrow_legs", "narrow_30_legs",
                                 "realworld_legs"}
    assert last["eval"]["walk_10ms"]["sim"]["name"] == "train"
    # the legs' gap measured in the milestone's three settings with the legs passing only
    gapped = {n for n, e in last["eval"].items()
              if all("leg_gap" in m for m in e["settings"].values())}
    assert gapped == {"narrow", "narrow_30", "realworld"}
    assert last["milestones"] == {"walks": False, "narrow": False}  # 2 iterations: no walker
    # Table I waits until it walks
    assert json.loads((run_dir / "LINEAGE.json").read_text()) == record
    assert [r["command"] for r in last["tracking"]["rows"]] == [0.0, 0.2, 0.3, 0.4, 0.5, 0.7,
                                                                1.0]
    assert [k["width"] for k in last["kicks"]] == [None, 0.35]
    assert [[r["delta_vy"] for r in k["rows"]] for k in last["kicks"]] == \
        [[0.1, 0.2, 0.3, 0.4, 0.5, 0.6]] * 2
    assert {r["episodes"] for k in last["kicks"] for r in k["rows"]} == {1}  # --episodes 1
    assert any(s.startswith("  kick sweep") for s in said)
    tables = markdown_tables(record)
    assert "| 1 | 0–2 | 32 |" in tables and "| 1 | 0.00M | 0.00 / 0.00 (MXD" in tables
    assert tables.splitlines()[-1].endswith(f" {kick_summary(last['kicks'])} |")

    # again: nothing new to evaluate, nothing duplicated
    said.clear()
    again = update_lineage(run_dir, episodes=1, log=said.append)
    assert again == record and said == []

    # a suite that grew since: only the missing entry is run, the others are kept
    shrunk = json.loads((run_dir / "LINEAGE.json").read_text())
    del shrunk["segments"][-1]["eval"]["realworld"]
    (run_dir / "LINEAGE.json").write_text(json.dumps(shrunk))
    again = update_lineage(run_dir, episodes=1, log=said.append)
    assert [s.split(":")[0] for s in said[1:]] == ["  realworld"] and again == record
    said.clear()

    # a resumed segment is appended; its policy must be exported before it is evaluated
    TrainingRun.resume(run_dir, max_iterations=3).train(progress=False, export=False)
    with pytest.raises(DbhlError, match="export it first"):
        update_lineage(run_dir, episodes=1, log=said.append)
    TrainingRun.resume(run_dir, max_iterations=4).train(progress=False)
    record = update_lineage(run_dir, episodes=1, log=said.append, notes="second")
    assert [(s["start_iteration"], s["end_iteration"]) for s in record["segments"]] == \
        [(0, 2), (2, 3), (3, 4)]
    assert record["env_steps"] == 64 and record["segments"][-1]["notes"] == "second"
    assert "eval" in record["segments"][-1] and "eval" not in record["segments"][1]

    # the curves of every segment survive without the events (a fresh clone of the lineage)
    log = (run_dir / "train_log.csv").read_text().splitlines()
    assert log[0].startswith("iteration,env_steps,") and "Episode_Termination/tilt" in log[0]
    assert [int(r.split(",")[0]) for r in log[1:]] == [0, 1, 2, 3]
    assert (run_dir / "curves.png").stat().st_size > 0
    for events in run_dir.glob("events.out.tfevents.*"):
        events.unlink()
    TrainingRun.resume(run_dir, max_iterations=5).train(progress=False)
    update_lineage(run_dir, evaluate=False)
    log = (run_dir / "train_log.csv").read_text().splitlines()
    assert [int(r.split(",")[0]) for r in log[1:]] == [0, 1, 2, 3, 4]


def test_training_log_has_one_row_per_iteration_without_wall_clock_tags(tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    from dbhl.learner.curves import read_scalars, write_log_csv

    with SummaryWriter(str(tmp_path)) as w:
        for it in range(3):
            w.add_scalar("Train/mean_reward", float(it), it)
        w.add_scalar("Train/mean_reward/time", 7.0, 500)  # rsl_rl: step = wall seconds
    path = write_log_csv(tmp_path, steps_per_iteration=10)
    rows = path.read_text().splitlines()
    assert rows[0] == "iteration,env_steps,Train/mean_reward"
    assert rows[1:] == ["0,10,0", "1,20,1", "2,30,2"]
    # a log written before carries the wall-clock column: read without it
    path.write_text("iteration,env_steps,Train/mean_reward,Train/mean_reward/time\n"
                    "0,10,0,\n500,5010,,7\n")
    for f in tmp_path.glob("events.out.tfevents.*"):
        f.unlink()
    assert read_scalars(tmp_path) == {"Train/mean_reward": {0: 0.0}}


def _sweep(width, **row):
    base = {"delta_vy": 0.3, "episodes": 8, "falls": 0, "fell_before": 0, "com_travel": 0.12,
            "capture_offset": 0.1, "foot_reach": 0.18, "com_height": 0.92}
    return {"width": width, "rows": [dict(base, delta_vy=0.2), dict(base, **row)]}


def test_the_tables_kick_cell_is_the_03_kicks_catch_and_the_falls_on_the_path():
    # open ground: travel 0.12 / offset 0.10 = 1.20, stance 0.18 - 0.12; the path: 3 falls
    # among the 7 episodes kicked (one fell before its kick)
    sweeps = [_sweep(None), _sweep(0.35, falls=3, fell_before=1)]
    assert kick_summary(sweeps) == "1.20, 0.060 m; 3/7"
    fell = _sweep(None, falls=8, com_travel=None, foot_reach=None)
    assert kick_summary([fell]) == "8/8 fell on open ground"
    assert kick_summary([]) == "—"


def test_the_tables_legs_cell_is_the_narrow_settings_with_the_legs_colliding():
    def res(sr, falls, episodes):
        return {"settings": {"x": {"success_rate": sr, "mxd": 4.0, "falls": falls,
                                   "episodes": episodes}}}
    ev = {"narrow_legs": res(0.42, 87, 100), "narrow_30_legs": res(0.23, 92, 100),
          "realworld_legs": res(1.0, 20, 20)}
    assert legs_summary(ev) == "0.42 (87/100) / 0.23 (92/100) / 1.00 (20/20)"
    assert legs_summary({"narrow_legs": res(0.5, 1, 2)}) == "0.50 (1/2) / — / —"
    assert legs_summary({"narrow": res(0.9, 0, 100)}) == "—"  # evaluated before the option


def test_the_tables_narrow_cell_shows_the_legs_overlapping_where_measured():
    m = {"success_rate": 0.44, "mxd": 3.96, "falls": 87, "episodes": 100}
    gapped = {**m, "leg_gap": {"overlap_step_share": 0.294}}
    assert _cell({"settings": {"flat_0.35": gapped}}, falls=True) == \
        "0.44 (MXD 3.96 m, 87/100 falls; legs overlapping in 29 % of the steps)"
    assert _cell({"settings": {"flat_0.35": m}}, falls=True) == "0.44 (MXD 3.96 m, 87/100 falls)"


def test_milestones_from_results():
    def res(sr, falls=0, mxd=4.0):
        return {"settings": {"x_1.00": {"success_rate": sr, "mxd": mxd, "falls": falls}}}
    good = {"walk": res(0.95), "walk_0.3": res(0.9), "stand": res(0.0, mxd=0.53)}
    assert walks(good)
    assert not walks({**good, "walk_0.3": res(0.85)})
    assert not walks({**good, "stand": res(0.0, falls=1, mxd=0.53)})
    assert not walks({**good, "stand": res(1.0, mxd=5.81)})  # upright, but it walked off
    assert narrow({"narrow": res(0.9), "narrow_30": res(0.8), "realworld": res(0.8)})
    assert not narrow({"narrow": res(0.9), "narrow_30": res(0.79), "realworld": res(0.8)})


def test_a_pushed_setting_keeps_which_pushes_its_falls_followed_and_what_ended_them():
    pushed = {"window_s": 3.0, "pushes": 5, "falls": 2, "falls_after_a_push": 2}
    causes = {"tilt": 1, "low": 0, "foot_off": 1, "unstable": 0}
    report = {"results": {
        "flat": {"0.35": {"success_rate": 0.5, "success_std": 0.5, "mxd": 3.0, "falls": 2,
                          "episodes": 4, "unstable": 0, "push_falls": pushed,
                          "fall_causes": causes}},
        "slope": {"0.35": {"success_rate": 1.0, "mxd": 5.0, "falls": 0, "episodes": 4}}}}
    metrics = setting_metrics(report)
    assert metrics["flat_0.35"] == {"success_rate": 0.5, "mxd": 3.0, "falls": 2, "episodes": 4,
                                    "push_falls": pushed, "fall_causes": causes}
    assert "push_falls" not in metrics["slope_0.35"]  # an older report: kept as it was
    assert "fall_causes" not in metrics["slope_0.35"]


def test_not_a_run(tmp_path):
    with pytest.raises(DbhlError, match="not a dbhl run directory"):
        update_lineage(tmp_path)


@pytest.mark.parametrize("walking, full, table1", [(False, False, False), (True, False, True),
                                                   (False, True, True)])
def test_table1_runs_once_it_walks(monkeypatch, walking, full, table1):
    import dbhl.eval.evaluate as ev
    import dbhl.experiments.lineage as lineage

    ran: list[tuple] = []
    legs: list[bool] = []
    gaps: list[bool] = []

    def fake(policy, cfg, track=None, progress=False):
        ran.append((cfg.terrains, cfg.latency_ms, track))
        legs.append(cfg.leg_collision)
        gaps.append(cfg.leg_gap)
        sr = 1.0 if walking else 0.0
        return {"sim": {}, "results": {"x": {"1.00": {"success_rate": sr, "mxd": 0.5,
                                                     "falls": 0, "episodes": 1}}}}

    monkeypatch.setattr(ev, "evaluate", fake)
    out = lineage.evaluate_suite("unused", full=full, log=lambda _: None)
    assert ("table1" in out) == table1 and ("table1_10ms" in out) == table1
    assert len(ran) == len(out) == 10 + 2 * table1
    # the milestone's three settings once more with the legs colliding, and only those
    colliding = [n for n, on in zip(out, legs, strict=True) if on]
    assert colliding == ["narrow_legs", "narrow_30_legs", "realworld_legs"]
    assert [n for n, on in zip(out, gaps, strict=True) if on] == ["narrow", "narrow_30",
                                                                  "realworld"]
    assert ran[7:10] == ran[4:7]  # the same terrains and track
    if table1:
        assert ran[-1] == (("flat", "slope", "stairs"), 10.0, None)
