"""`dbhl ship`: a lineage's export replaces the package policy only when it is no worse, or
with the reason written down; the milestones it reports come from its own record."""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import pytest

from dbhl.cli.main import main
from dbhl.errors import DbhlError
from dbhl.experiments.ship import REQUIRED, _lineage_name, compare, ship

POLICY = Path(__file__).resolve().parents[1] / "dbhl" / "assets" / "policies" / "dbhl-cpu"


def _metrics(success: float, mxd: float, falls: int, episodes: int) -> dict:
    return {"success_rate": success, "mxd": mxd, "falls": falls, "episodes": episodes}


def _suite(success: float, mxd: float, falls: int) -> dict:
    """A figure for every setting of the suite (what `dbhl lineage` stores)."""
    settings = {"walk": ("planar_1.00", "flat_1.00"), "walk_0.3": ("planar_1.00", "flat_1.00"),
                "walk_10ms": ("planar_1.00", "flat_1.00"), "stand": ("planar_1.00",),
                "narrow": ("flat_0.35",), "narrow_30": ("flat_0.30",),
                "realworld": ("realworld_0.25",), "narrow_legs": ("flat_0.35",),
                "narrow_30_legs": ("flat_0.30",), "realworld_legs": ("realworld_0.25",)}
    assert set(settings) == set(REQUIRED)
    # standing, the x-displacement is drift: the better policy drifts less
    return {name: {"sim": {"name": "train"},
                   "settings": {k: _metrics(success, 1.0 / mxd if name == "stand" else mxd,
                                            falls, 20) for k in keys}}
            for name, keys in settings.items()}


def _lineage(tmp_path: Path, results: dict, iteration: int = 30) -> Path:
    d = tmp_path / "lineage"
    d.mkdir()
    shutil.copy(POLICY / "policy.onnx", d / "policy.onnx")
    contract = json.loads((POLICY / "policy.json").read_text())
    contract["source"]["iteration"] = iteration
    (d / "policy.json").write_text(json.dumps(contract))
    seg = {"start_iteration": 0, "start_env_steps": 0, "end_iteration": iteration,
           "end_env_steps": 6144 * iteration, "env_steps": 6144 * iteration,
           "wall_minutes": 2.0, "env_steps_per_s": 1536.0, "device": "cpu",
           "stopped_by": "iterations", "code": "abc", "host": {"load_avg_1_5_15": [1, 1, 1]},
           "notes": "from scratch", "eval": results}
    (d / "LINEAGE.json").write_text(json.dumps({"format": "dbhl-lineage/1", "segments": [seg],
                                               "iterations": iteration,
                                               "env_steps": 6144 * iteration}))
    return d


def _shipped(tmp_path: Path, results: dict) -> Path:
    d = tmp_path / "shipped"
    d.mkdir()
    shutil.copy(POLICY / "policy.onnx", d / "policy.onnx")
    shutil.copy(POLICY / "policy.json", d / "policy.json")
    (d / "RESULTS.json").write_text(json.dumps({"iteration": 10, "env_steps": 61440,
                                                "eval": results}))
    return d


def test_a_better_policy_ships_with_its_milestones(tmp_path):
    results = _suite(1.0, 6.0, 0)
    lineage, to = _lineage(tmp_path, results), _shipped(tmp_path, _suite(0.0, 1.0, 20))
    said: list[str] = []
    out = ship(lineage, to, log=said.append)
    assert (to / "policy.onnx").read_bytes() == (lineage / "policy.onnx").read_bytes()
    assert json.loads((to / "policy.json").read_text())["source"]["iteration"] == 30
    written = json.loads((to / "RESULTS.json").read_text())
    assert written == out and written["iteration"] == 30 and written["eval"] == results
    assert written["milestones"]["walks"]["reached"] and written["milestones"]["narrow"]["reached"]
    assert "open ground 1.00 (MXD 6.00 m, 0/20 falls)" in written["milestones"]["walks"]["detail"]
    assert written["replaced"]["iteration"] == 10 and written["replaced"]["regressions"] == []
    assert all(r["worse"] == [] for r in written["replaced"]["comparison"])
    assert len(written["replaced"]["comparison"]) == 13  # every setting of the suite, compared
    assert "| 1 | 0–30 | 184,320 |" in (to / "TRAINING.md").read_text()
    assert any("WORSE" not in line and "narrow" in line for line in said)
    again = ship(lineage, to, log=said.append)  # the same iteration again: replaces nothing
    assert again["replaced"] == written["replaced"]


def test_a_regression_is_refused_unless_its_reason_is_given(tmp_path):
    old = _suite(0.5, 3.0, 5)
    new = copy.deepcopy(old)
    new["walk"]["settings"]["planar_1.00"] = _metrics(1.0, 6.0, 0, 20)  # better here
    new["realworld"]["settings"]["realworld_0.25"] = _metrics(0.5, 3.0, 20, 20)  # falls more
    new["narrow"]["settings"]["flat_0.35"] = _metrics(0.5, 2.0, 5, 20)  # shorter walks
    new["narrow_30"]["settings"]["flat_0.30"] = _metrics(0.47, 2.9, 6, 20)  # within noise
    lineage, to = _lineage(tmp_path, new), _shipped(tmp_path, old)
    before = {f.name: f.read_bytes() for f in to.iterdir()}
    with pytest.raises(DbhlError, match=r"narrow/flat_0.35 \(MXD\); realworld/realworld_0.25 "
                                        r"\(falls\)"):
        ship(lineage, to, log=lambda _: None)
    assert {f.name: f.read_bytes() for f in to.iterdir()} == before  # nothing touched

    out = ship(lineage, to, accept_regression="walks off the paths it cannot keep to",
               log=lambda _: None)
    assert out["replaced"]["accepted_because"] == "walks off the paths it cannot keep to"
    assert out["replaced"]["regressions"] == ["narrow/flat_0.35 (MXD)",
                                              "realworld/realworld_0.25 (falls)"]
    assert not out["milestones"]["walks"]["reached"]  # 0.3 m/s at 0.5 success


def test_compare_flags_each_kind_of_worse():
    old = {"w": {"settings": {"a": _metrics(0.9, 5.0, 0, 100)}}}
    for new, worse in ((_metrics(0.8, 5.0, 0, 100), ["success"]),
                       (_metrics(0.9, 4.0, 0, 100), ["MXD"]),
                       (_metrics(0.9, 5.0, 6, 100), ["falls"]),
                       (_metrics(0.86, 4.8, 5, 100), [])):
        assert compare({"w": {"settings": {"a": new}}}, old)[0]["worse"] == worse
    assert compare({"w": {"settings": {"b": _metrics(0, 0, 9, 9)}}}, old) == []  # not in both
    # standing at a zero command: less drift is better, more is worse
    stand = {"stand": {"settings": {"a": _metrics(0.0, 2.0, 0, 10)}}}
    assert compare({"stand": {"settings": {"a": _metrics(0.0, 0.5, 0, 10)}}}, stand)[0][
        "worse"] == []
    assert compare({"stand": {"settings": {"a": _metrics(0.0, -2.5, 0, 10)}}}, stand)[0][
        "worse"] == ["drift"]


def test_the_shipped_policy_is_evaluated_on_settings_it_lacks(tmp_path):
    new = _suite(1.0, 6.0, 0)
    for entry in new.values():
        for m in entry["settings"].values():
            m["episodes"] = 1
    old = {k: v for k, v in copy.deepcopy(new).items() if k != "stand"}
    lineage, to = _lineage(tmp_path, new), _shipped(tmp_path, old)
    said: list[str] = []
    out = ship(lineage, to, accept_regression="test", log=said.append)
    assert any("no 'stand' evaluation: running it" in s for s in said)
    row = next(r for r in out["replaced"]["comparison"] if r["suite"] == "stand")
    assert row["old"]["falls"] in (0, 1)  # a real 25 s episode of the former policy


def test_bad_lineages_are_refused(tmp_path, capsys):
    results = _suite(1.0, 6.0, 0)
    to = _shipped(tmp_path, results)
    assert main(["ship", str(tmp_path / "nope"), "--to", str(to)]) == 2
    assert "has no LINEAGE.json" in capsys.readouterr().err
    lineage = _lineage(tmp_path, {k: v for k, v in results.items() if k != "realworld"})
    with pytest.raises(DbhlError, match="lacks the evaluation realworld"):
        ship(lineage, to, log=lambda _: None)
    shutil.rmtree(lineage)
    lineage = _lineage(tmp_path, results)
    contract = json.loads((lineage / "policy.json").read_text())
    contract["source"]["iteration"] = 29
    (lineage / "policy.json").write_text(json.dumps(contract))
    with pytest.raises(DbhlError, match="iteration 29, the record's newest segment ends at 30"):
        ship(lineage, to, log=lambda _: None)
    assert main(["ship", str(lineage), "--to", str(to), "--accept-regression", " "]) == 2


def test_settings_the_shipped_policy_lacks_come_from_its_segment_of_the_record(tmp_path):
    new = _suite(1.0, 6.0, 0)
    lineage = _lineage(tmp_path, new)
    record = json.loads((lineage / "LINEAGE.json").read_text())
    earlier = copy.deepcopy(record["segments"][0])
    earlier.update(end_iteration=10, end_env_steps=61440, eval=_suite(0.5, 2.0, 3))
    record["segments"].insert(0, earlier)
    (lineage / "LINEAGE.json").write_text(json.dumps(record))
    old = {k: v for k, v in _suite(0.5, 2.0, 3).items() if k != "realworld"}
    to = _shipped(tmp_path, old)
    results = json.loads((to / "RESULTS.json").read_text())
    results["lineage"] = _lineage_name(lineage)
    (to / "RESULTS.json").write_text(json.dumps(results))
    said: list[str] = []
    out = ship(lineage, to, log=said.append)
    assert not any("running it" in s for s in said)  # nothing evaluated
    row = next(r for r in out["replaced"]["comparison"] if r["suite"] == "realworld")
    assert row["old"] == {"success_rate": 0.5, "mxd": 2.0, "falls": 3}


def test_corrupt_records_are_one_line_errors(tmp_path):
    results = _suite(1.0, 6.0, 0)
    lineage, to = _lineage(tmp_path, results), _shipped(tmp_path, results)
    (to / "RESULTS.json").write_text("{not json")
    with pytest.raises(DbhlError, match="RESULTS.json cannot be read as JSON"):
        ship(lineage, to, log=lambda _: None)
    (lineage / "LINEAGE.json").write_text("[1, 2]")
    with pytest.raises(DbhlError, match="LINEAGE.json holds no JSON object"):
        ship(lineage, to, log=lambda _: None)
