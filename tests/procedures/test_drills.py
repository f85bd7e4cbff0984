"""Fault drills on the simulated rig: each fault is made on purpose and the reaction is measured."""

import pytest

from smatui.core.clock import RealClock, VirtualClock
from smatui.procedures.drills import DRILLS, DrillError, check_drill_allowed, run_drill
from smatui.rig.sim import SimulatedRig


def _drill(fault, tmp_path, clock=None, **kw):
    clock = clock or VirtualClock()
    rig = SimulatedRig(clock, seed=0, bundle_key="drill")
    try:
        return run_drill(fault, rig, clock, rig.nominal_model(), tmp_path / f"{fault}.h5", **kw), rig
    finally:
        rig.close()


def test_open_thermocouple_drill_switches_the_heater_off_at_once(tmp_path):
    res, rig = _drill("tc-open", tmp_path)
    assert res.passed, res.why
    assert res.detected_by in ("host", "firmware")
    assert res.heaters_off_after_s <= 0.6
    assert res.true_peak_temp_c < 140.0 + 25.0
    assert rig.applied_duties == (0.0,) * 4
    doc = res.to_json()
    assert set(doc) >= {
        "fault",
        "rig",
        "passed",
        "detected_by",
        "heaters_off_after_s",
        "true_peak_temp_c",
        "reading_peak_c",
        "session",
    }
    assert (tmp_path / "tc-open.h5").exists()


@pytest.mark.slow
def test_stalled_loop_drill_the_host_watchdog_acts_first(tmp_path):
    res, _ = _drill("stalled-loop", tmp_path, clock=RealClock())
    assert res.passed, res.why
    assert res.detected_by == "host" and res.details["fault_event"] == "loop_stalled"
    assert res.heaters_off_after_s <= 0.6


@pytest.mark.slow
def test_host_killed_drill_only_the_board_acts(tmp_path):
    res, _ = _drill("host-killed", tmp_path, clock=RealClock())
    assert res.passed, res.why
    assert res.detected_by == "firmware"
    assert 0.45 <= res.heaters_off_after_s <= 0.6  # the board's 500 ms heat watchdog, not the host's


def test_drills_that_rewire_or_overheat_a_real_board_are_refused_there():
    for name, info in DRILLS.items():
        if info.safe_on_board:
            check_drill_allowed(name, "serial")
        else:
            with pytest.raises(DrillError, match="simulated or emulated"):
                check_drill_allowed(name, "serial")
    with pytest.raises(DrillError, match="unknown fault"):
        check_drill_allowed("meltdown", "sim")


def test_real_time_drills_refuse_the_virtual_clock(tmp_path):
    with pytest.raises(DrillError, match="real time"):
        _drill("stalled-loop", tmp_path)
