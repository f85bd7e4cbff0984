"""`smatui tare`: the simulated rig's load cell tared, the result printed (and as JSON)."""

import json

from smatui.cli import main


def test_tare_on_the_simulated_rig_prints_what_it_measured(capsys):
    assert main(["tare"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("load cell tared: zero") and "noise SD" in out


def test_tare_json(capsys):
    assert main(["tare", "--rig", "sim", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["rig"] == "sim" and doc["offset_unit"] == "N" and doc["samples"] == 32
    for key in ("offset", "zero_shift_n", "residual_n", "noise_sd_n", "stored", "warning"):
        assert key in doc


def test_tare_refuses_a_speed_on_a_real_rig(capsys):
    assert main(["tare", "--rig", "emulated", "--speed", "5"]) == 2
    assert "smatui: error:" in capsys.readouterr().err
