"""`smatui run` with a MOSFET stuck on: "cut the heater supply now" on stderr at once and repeated while it watches
the wire cool, the JSON on stdout one object, the run-failed status; `smatui clear-faults` releases the latches
only on a cooled rig."""

import json

import pytest

from smatui.cli import main
from smatui.procedures import bench
from smatui.rig.sim import Fault

RUN = ["run", "--rig", "sim", "--controller", "C2", "--t-set", "140", "--cycles", "2", "--bundle", "B01"]


@pytest.fixture
def stuck(monkeypatch):
    """open_rig's simulated rig with a MOSFET stuck on: stuck(channel, at_s)."""

    def arm(channel, at_s):
        original = bench.open_rig

        def open_rig(*args, **kwargs):
            rig = original(*args, **kwargs)
            rig.inject(Fault("mosfet_stuck", channel=channel, at_s=at_s))
            return rig

        monkeypatch.setattr(bench, "open_rig", open_rig)

    return arm


@pytest.mark.parametrize(("channel", "at_s"), [(2, 20.0), (0, 10.0)], ids=["other wire", "run's wire heating"])
def test_the_alarm_is_said_at_once_and_repeated_until_the_wire_is_cool(tmp_path, capsys, stuck, channel, at_s):
    stuck(channel, at_s)
    rc = main([*RUN, "--sessions", str(tmp_path), "--json", "--quiet"])
    out, err = capsys.readouterr()
    doc = json.loads(out)  # one object: the alarm is on stderr only
    assert rc == 1 and doc["status"] == "fault"
    assert f"wire {channel + 1} heating with duty 0" in err
    assert err.count("cut the heater supply now") >= 3  # at once, then every 2 s while the wire is hot
    assert "every wire is back near the room" in err.splitlines()[-1]


def test_without_the_fault_no_alarm(tmp_path, capsys):
    rc = main([*RUN, "--sessions", str(tmp_path), "--json", "--quiet"])
    _, err = capsys.readouterr()
    assert rc == 0 and "cut the heater supply" not in err


def test_clear_faults_releases_the_latches_only_on_a_cool_rig(tmp_path, capsys, monkeypatch):
    assert main(["clear-faults", "--rig", "sim", "--release-temperature-latches"]) == 0
    assert "latches released" in capsys.readouterr().out
    original = bench.open_rig

    def hot_rig(*args, **kwargs):
        rig = original(*args, **kwargs)
        rig.set_duties([0.0, 1.0, 0.0, 0.0])
        rig.clock.advance(0.4)
        rig.set_duties([0.0, 1.0, 0.0, 0.0])
        rig.clock.advance(0.4)
        return rig

    monkeypatch.setattr(bench, "open_rig", hot_rig)
    assert main(["clear-faults", "--rig", "sim", "--release-temperature-latches"]) == 1
    err = capsys.readouterr().err
    assert "not released: wire 2 at" in err and len(err.strip().splitlines()) == 1
