"""`smatui run --json` adds the room taken before heating and C1's cool-down target (added keys, none renamed)."""

import json

import pytest

from smatui.cli import main


@pytest.mark.parametrize("controller", ["C1", "C2"])
def test_run_json_has_the_room_and_the_cool_down_target(tmp_path, capsys, controller):
    argv = ["run", "--controller", controller, "--t-set", "120", "--cycles", "1", "--bundle", "R01"]
    assert main([*argv, "--sessions", str(tmp_path), "--json", "--quiet"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["status"] == "completed" and doc["room_c"] == pytest.approx(24.0, abs=0.5)  # the simulated room
    assert doc["t_cool_target_c"] == (35.0 if controller == "C1" else None)  # 24 + 3 is below the paper's 35


def test_run_json_counts_the_holds_short_of_t_set(tmp_path, capsys):
    argv = ["run", "--controller", "C1", "--t-set", "120", "--cycles", "1", "--bundle", "R01"]
    assert main([*argv, "--sessions", str(tmp_path), "--json", "--quiet"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["holds_below_set"] == 0
    (cycle,) = doc["cycles"]
    assert cycle["hold_below_set"] is False and cycle["hold_max_c"] == pytest.approx(120.0, abs=1.0)
    assert 0.9 < cycle["heating_gain"] < 1.1
