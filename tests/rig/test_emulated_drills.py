"""Fault drills against the real firmware in the emulator: the bounds of issue 10 hold."""

import pytest

from smatui.core.clock import RealClock
from smatui.procedures import bench
from smatui.procedures.drills import run_drill
from smatui.rig.emulated import open_emulated_rig, toolchain_problem

pytestmark = [
    pytest.mark.emulator,
    pytest.mark.slow,
    pytest.mark.skipif(toolchain_problem() is not None, reason=str(toolchain_problem())),
]


def _drill(fault, tmp_path):
    clock = RealClock()
    rig = open_emulated_rig()
    try:
        model = bench.choose_model(rig, None).model  # what `smatui drill --rig emulated` uses
        return run_drill(fault, rig, clock, model, tmp_path / f"{fault}.h5")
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
