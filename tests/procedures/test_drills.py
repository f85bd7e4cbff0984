"""Fault drills on the simulated rig: each fault is made on purpose and the reaction is measured."""

import dataclasses

import pytest

from smatui.core.clock import RealClock, VirtualClock
from smatui.procedures import drill_evidence, drills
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
        "evidence",
        "procedure",
    }
    assert doc["evidence"]["tc_open_seen"] is True and doc["evidence"]["reheat_after_s"] is None
    assert doc["procedure"] == "C1"
    assert (tmp_path / "tc-open.h5").exists()


@pytest.mark.parametrize(
    "fault,event,evidence",
    [
        ("detached-tc", "tc_detached", "reading_gap_c"),
        ("i2c-stuck", "sensor_fault", "sensor_missing_seen"),
        ("load-cell-stuck", "force_fault", "force_stuck_seen"),
        ("board-reset", "lost_link", "reboots"),
        pytest.param("mosfet-stuck", "overtemp", "true_rise_c"),  # stuck while its own wire heats: T_SET + 15 first
        pytest.param("mosfet-stuck-other", "uncommanded_heat", "true_rise_c"),
        pytest.param("weak-supply", "weak_heating", "true_drop_c"),
        pytest.param("tc-swapped", "tc_swapped", "reading_gap_c"),
    ],
)
def test_each_drill_passes_on_its_evidence_and_its_expected_fault(fault, event, evidence, tmp_path):
    res, _ = _drill(fault, tmp_path)
    assert res.passed, res.why
    assert res.details["fault_event"] == event
    assert res.evidence[evidence]
    if DRILLS[fault].peak_margin_c is not None:
        assert res.true_peak_temp_c < 140.0 + DRILLS[fault].peak_margin_c


def test_a_detached_thermocouple_in_a_calibration_is_caught_below_the_ceiling_plus_25(tmp_path):
    res, _ = _drill("detached-tc", tmp_path, procedure="calibration")
    assert res.procedure == "calibration" and res.details["ceiling_c"] == 110.0
    assert res.passed, res.why
    assert res.details["fault_event"] == "tc_detached"
    assert res.true_peak_temp_c < 110.0 + 25.0


def test_the_new_sim_faults_happen(tmp_path):
    """Whatever the detection makes of them, the faults themselves are there: the evidence says so."""
    stuck, _ = _drill("mosfet-stuck-other", tmp_path, watch_s=2.0)
    assert stuck.evidence["stuck_wire"] == 1 and stuck.evidence["true_rise_c"] > 5.0  # the supply is cut soon after
    weak, _ = _drill("weak-supply", tmp_path, watch_s=2.0)
    assert weak.evidence["true_drop_c"] > 3.0
    swapped, _ = _drill("tc-swapped", tmp_path, watch_s=2.0)
    assert swapped.evidence["reading_gap_c"] > 20.0


def test_only_the_expected_fault_kind_counts_as_detection(tmp_path, monkeypatch):
    monkeypatch.setitem(DRILLS, "detached-tc", dataclasses.replace(DRILLS["detached-tc"], expects=("overtemp",)))
    res, _ = _drill("detached-tc", tmp_path)
    assert not res.passed and "the run ended as tc_detached, expected overtemp" in res.why


def test_heaters_must_stay_off_for_the_rest_of_the_watch():
    """A host that switches off once and heats again later fails, however fast the first off was."""
    watch = drills._Watch(0, 1)
    watch.t_fault, watch.rig_t_fault = 5.0, 100.0
    for t, duty in ((100.0, 0.3), (100.1, 0.0), (100.264, 0.4), (100.9, 0.0), (101.5, 0.0)):
        watch.see(t, (duty, 0.0, 0.0, 0.0), (140.0,) * 4)
    assert watch.t_off == pytest.approx(5.9) and watch.reheat_s == pytest.approx(0.264)
    problems = drill_evidence._bounds(DRILLS["board-reset"], None, None, 5.0, 0.9, watch, recovered=False)
    assert problems == [
        "heaters off for good after 0.90 s, bound 0.6 s (a heater came on again 0.26 s after the fault)"
    ]
    watch.see(101.6, (0.0, 0.2, 0.0, 0.0), (140.0,) * 4)  # on again at the end of the watch: never off for good
    assert watch.t_off is None


def _no_op(self, rec):
    """The injection replaced by nothing: the drill must notice the fault never happened."""


SIM_DRILLS = [name for name in DRILLS if name != "serial-flood"]  # a serial flood needs a serial link


@pytest.mark.parametrize("fault", [f for f in SIM_DRILLS if f not in ("stalled-loop", "host-killed")])
def test_every_drill_fails_when_its_fault_is_never_made(fault, tmp_path, monkeypatch):
    monkeypatch.setattr(drills._DrillWatcher, "make_fault", _no_op)
    res, _ = _drill(fault, tmp_path, watch_s=2.0)
    assert not res.passed, res.why
    assert "no evidence the fault happened" in res.why


def test_the_calibration_drill_fails_when_its_fault_is_never_made(tmp_path, monkeypatch):
    monkeypatch.setattr(drills._DrillWatcher, "make_fault", _no_op)
    res, _ = _drill("detached-tc", tmp_path, watch_s=2.0, procedure="calibration")
    assert not res.passed and "no evidence the fault happened" in res.why


@pytest.mark.slow
@pytest.mark.parametrize("fault", ["stalled-loop", "host-killed"])
def test_the_real_time_drills_fail_when_their_fault_is_never_made(fault, tmp_path, monkeypatch):
    monkeypatch.setattr(drills._DrillWatcher, "make_fault", _no_op)
    res, _ = _drill(fault, tmp_path, clock=RealClock(), t_set_c=80.0, watch_s=1.0)  # short: a few s of real time
    assert not res.passed and "the control thread never hung" in res.why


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
    with pytest.raises(DrillError, match="runs in C1"):
        check_drill_allowed("tc-open", "sim", "calibration")


def test_real_time_drills_refuse_the_virtual_clock(tmp_path):
    with pytest.raises(DrillError, match="real time"):
        _drill("stalled-loop", tmp_path)
