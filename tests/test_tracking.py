"""Velocity tracking: the speed a policy walks at, measured from the simulated pelvis."""

from __future__ import annotations

import json

import pytest

from dbhl.cli.demo import PREVIOUS, SHIPPED
from dbhl.cli.main import main
from dbhl.errors import DbhlError
from dbhl.eval.tracking import speed_map


def test_a_walker_walks_and_a_stander_stands():
    walker = speed_map(SHIPPED, (0.5,), episodes=2, duration_s=8.0, settle_s=3.0)["rows"][0]
    stander = speed_map(PREVIOUS, (0.5,), episodes=2, duration_s=8.0, settle_s=3.0)["rows"][0]
    assert walker["falls"] == 0 and walker["speed"] > 0.15  # the lineage's export walks
    assert stander["speed"] is None or abs(stander["speed"]) < 0.1  # the former one does not
    assert walker["episodes"] == 2 and walker["speed_std"] >= 0
    assert 0.1 < walker["stance_m"] < 0.4  # left sole left of the right one, hip-width apart


def test_speed_map_cli_writes_its_table_and_plot(tmp_path, capsys):
    assert main(["eval", str(SHIPPED), "--speed-map", "0", "0.5", "--episodes", "1",
                 "--duration", "6", "--out", str(tmp_path)]) == 0
    assert "| 0.50 |" in capsys.readouterr().out
    result = json.loads((tmp_path / "speed_map.json").read_text())
    assert [r["command"] for r in result["rows"]] == [0.0, 0.5]
    assert result["sim"]["name"] == "train" and (tmp_path / "speed_map.png").stat().st_size


def test_bad_speed_maps_are_refused(tmp_path, capsys):
    with pytest.raises(DbhlError, match="settle time 6"):
        speed_map(SHIPPED, (0.5,), duration_s=6.0, settle_s=6.0)
    assert main(["eval", str(SHIPPED), "--speed-map", "5", "--out", str(tmp_path)]) == 2
    assert "--speed-map 5.0; allowed" in capsys.readouterr().err
    assert main(["eval", str(SHIPPED), "--speed-map", "--episodes", "0"]) == 2
