"""Fault drills against the real firmware in the emulator: the bounds of issue 10 hold."""

import pytest

from smatui.core.clock import RealClock
from smatui.procedures import bench, drills
from smatui.procedures.drills import run_drill
from smatui.rig.emulated import open_emulated_rig, toolchain_problem

pytestmark = [
    pytest.mark.emulator,
    pytest.mark.slow,
    pytest.mark.skipif(toolchain_problem() is not None, reason=str(toolchain_problem())),
]


def _drill(fault, tmp_path, **kw):
    clock = RealClock()
    rig = open_emulated_rig()
    try:
        model = bench.choose_model(rig, None).model  # what `smatui drill --rig emulated` uses
        return run_drill(fault, rig, clock, model, tmp_path / f"{fault}.h5", **kw)
    finally:
        rig.close()


@pytest.mark.parametrize("fault,by", [("stalled-loop", "host"), ("host-killed", "firmware")])
def test_a_silent_control_loop_gets_the_heaters_off_within_0_6_s(fault, by, tmp_path):
    res = _drill(fault, tmp_path)
    assert res.passed, res.why
    assert res.detected_by == by
    assert res.heaters_off_after_s <= 0.6


def test_a_detached_thermocouple_is_caught_within_2_s_and_the_wire_stays_below_t_set_plus_25(tmp_path):
    res = _drill("detached-tc", tmp_path)
    assert res.passed, res.why
    assert res.detected_by == "host" and res.details["fault_event"] == "tc_detached"
    assert res.true_peak_temp_c < 140.0 + 25.0


def test_a_serial_flood_never_resets_the_board_nor_stops_its_telemetry(tmp_path):
    res = _drill("serial-flood", tmp_path)
    assert res.passed, res.why
    assert res.details["flood_frames"] > 1000 and res.details["fault_event"] is None
    ev = res.evidence
    assert ev["frames_received"] >= ev["flood_frames"] and not ev["reboots"]
    assert ev["telemetry_hz_during"] >= 0.8 * ev["telemetry_hz_before"]


def test_a_stuck_bus_passes_only_on_a_counted_recovery(tmp_path):
    res = _drill("i2c-stuck", tmp_path, watch_s=3.0)
    assert res.passed, res.why
    assert res.evidence["i2c_recoveries"] >= 1 or res.evidence["sensor_missing_seen"]


def test_a_board_reset_is_seen_and_the_heaters_stay_off(tmp_path):
    res = _drill("board-reset", tmp_path, watch_s=3.0)
    assert res.passed, res.why
    assert res.evidence["reboots"] >= 1 and res.evidence["reheat_after_s"] is None


def test_another_wire_s_stuck_mosfet_cuts_the_supply_and_the_wire_stops_below_t_set_plus_25(tmp_path):
    res = _drill("mosfet-stuck-other", tmp_path, watch_s=3.0)
    assert res.passed, res.why
    assert res.evidence["supply_cut_seen"] and res.evidence["stuck_wire_peak_c"] < 140.0 + 25.0, res.evidence


@pytest.mark.parametrize(
    "fault,event,watch_s",
    [
        # Stuck while its own wire heats: the host's T_SET + 15 first; the board cuts the supply once the duty has
        # been 0 for its 4 s settle time and the wire rose 5 degC more, so the drill watches long enough to see it.
        pytest.param("mosfet-stuck", "overtemp", 9.0),
        # Open: on the emulated plant (the paper's wire, 29 degC/s at full power) a supply at 30 % while holding
        # leaves the reading 10-12 degC a second below the model's heat, under the response check's 12 degC bound;
        # it is named weak_heating only by the next heat-up's timeout, far beyond the drill's 5 s.
        pytest.param(
            "weak-supply",
            "weak_heating",
            6.0,
            marks=pytest.mark.xfail(strict=True, reason="weak heating during a hold is not caught within 5 s here"),
        ),
        pytest.param("tc-swapped", "tc_swapped", 3.0),
    ],
)
def test_the_detections(fault, event, watch_s, tmp_path):
    res = _drill(fault, tmp_path, watch_s=watch_s)
    assert res.passed, res.why
    assert res.details["fault_event"] == event


def test_a_detached_thermocouple_in_a_calibration_is_caught_below_the_ceiling_plus_25(tmp_path):
    res = _drill("detached-tc", tmp_path, procedure="calibration", watch_s=3.0)
    assert res.evidence["reading_gap_c"] >= 20.0  # the fault happened; the detection is what is still to come
    assert res.passed, res.why
    assert res.details["fault_event"] == "tc_detached" and res.true_peak_temp_c < 110.0 + 25.0


@pytest.fixture(scope="module")
def one_emulator():
    """One emulator for the no-op drills: nothing is injected, so nothing needs undoing between them."""
    rig = open_emulated_rig()
    try:
        yield rig, bench.choose_model(rig, None).model
    finally:
        rig.close()


@pytest.mark.parametrize("fault", list(drills.DRILLS))
def test_every_drill_fails_when_its_fault_is_never_made(fault, one_emulator, tmp_path, monkeypatch):
    """The injection replaced by nothing: each drill must fail on its missing evidence. T_SET 80 degC and a 1 s
    watch keep each under a few seconds of real time (the evidence does not depend on either)."""
    rig, model = one_emulator
    monkeypatch.setattr(drills._DrillWatcher, "make_fault", lambda self, rec: None)
    res = run_drill(fault, rig, RealClock(), model, tmp_path / f"{fault}.h5", t_set_c=80.0, watch_s=1.0)
    assert not res.passed and "no evidence the fault happened" in res.why
