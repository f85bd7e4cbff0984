"""C1 on the real firmware in the emulator, whose room is the paper's T_amb (35.16 degC): the cool-down ends.

Before the target followed the room, COOL waited for a reading below 35 degC that a wire in a 35.16 degC room
never gives ("the wire never cooled down" after 15 minutes). One short cycle in real time (about 40 s).
"""

import time

import pytest

from smatui.control.room import ROOM_MARGIN_C
from smatui.core.clock import RealClock
from smatui.core.phases import Phase
from smatui.procedures import bench
from smatui.procedures.fatigue import TrialSpec, run_trial
from smatui.rig.emulated import open_emulated_rig, toolchain_problem
from smatui.store.session import read_session

pytestmark = [
    pytest.mark.emulator,
    pytest.mark.slow,
    pytest.mark.skipif(toolchain_problem() is not None, reason=str(toolchain_problem())),
]


def _wait_for_the_thermocouples(rig, timeout_s: float = 5.0) -> None:
    """A board just connected flags its first frames stale until every amplifier has converted (a run started
    then ends as a sensor fault, as it should); the lab starts once the readings are there."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        s = rig.read_sample()
        if not any(s.sensor_fault(ch) for ch in range(len(s.temps_c))):
            return
    raise AssertionError(f"the emulator's thermocouples never read: {s}")


def test_a_c1_cycle_completes_in_the_emulator_s_35_16_degc_room(tmp_path):
    clock = RealClock()
    rig = open_emulated_rig()
    try:
        _wait_for_the_thermocouples(rig)
        model = bench.choose_model(rig, None).model
        # A low T_SET and a short hold keep it short; the cool-down from 60 degC is what this is about.
        spec = TrialSpec("C1", 60.0, 1, "EMUROOM", generator_params={"hold_s": 2.0, "cool_timeout_s": 120.0})
        result, path = run_trial(spec, rig, clock, model, tmp_path / "room.h5")
    finally:
        rig.close()
    assert result.status == "completed" and result.cycles_completed == 1, (result.reason, result.events)
    assert result.room_c == pytest.approx(35.16, abs=0.5)
    assert result.t_cool_target_c == pytest.approx(result.room_c + ROOM_MARGIN_C)
    s = read_session(path)
    assert s.meta("room_c") == pytest.approx(result.room_c, abs=1e-3)
    assert s.meta("t_cool_target_c") == pytest.approx(result.t_cool_target_c, abs=1e-3)
    cool = s.samples[s.samples["phase"] == int(Phase.COOL)]
    assert len(cool) and cool["temp_c"][-1, 0] < result.t_cool_target_c + 0.5
    assert s.samples["t_s"][-1] < 90.0  # heat-up, a 2 s hold and the cool-down to room + 3 degC
