"""The cool-down target relative to the measured room (control/room.py): a C1 cycle ends in a warm room too."""

from __future__ import annotations

import math

import pytest

from smatui.control.generators import C1Generator, C1Params, GeneratorStep
from smatui.control.room import ROOM_MARGIN_C, ROOM_MAX_C, room_from_readings
from smatui.core.clock import VirtualClock
from smatui.core.model import ThermalModel
from smatui.core.phases import Phase
from smatui.procedures.fatigue import TrialSpec, result_json, run_trial
from smatui.rig.base import ChannelStatus
from smatui.rig.plant import PlantParams
from smatui.rig.sim import SimulatedRig
from smatui.store.session import read_session


def test_the_target_is_the_paper_s_35_degc_unless_the_room_is_warmer():
    assert C1Params().cool_target_c() == 35.0  # not measured: as before
    assert C1Params(room_c=24.0).cool_target_c() == 35.0  # a usual lab: nothing changes
    assert C1Params(room_c=35.16).cool_target_c() == pytest.approx(35.16 + ROOM_MARGIN_C)
    assert C1Params(room_c=36.0, room_margin_c=2.0).cool_target_c() == 38.0


def test_the_room_is_the_coolest_wire_that_reads():
    open_bits = int(ChannelStatus.TC_OPEN)
    room = room_from_readings((52.0, 36.1, 35.9, math.nan), (0, 0, 0, open_bits))
    assert room.room_c == 35.9 and room.per_wire_c == (52.0, 36.1, 35.9, None)
    assert room_from_readings((20.0, 30.0), (open_bits, 0)).room_c == 30.0  # a faulted wire does not count
    assert room_from_readings((math.nan,), (open_bits,)).room_c is None
    warm = room_from_readings((70.0, 60.0))  # every wire still warm: the estimate is capped
    assert warm.measured_c == 60.0 and warm.room_c == ROOM_MAX_C


def _cool_in_a_room(gen: C1Generator, room_c: float, tau_s: float = 20.0) -> GeneratorStep:
    """Heat to T_SET, hold, then cool exponentially towards ``room_c``: the generator's steps until it is done."""
    t, temp, step = 0.0, room_c, None
    for _ in range(20000):
        step = gen.step(t, temp)
        if step.done:
            return step
        if step.phase is Phase.COOL:
            temp = room_c + (temp - room_c) * math.exp(-0.2 / tau_s)
        else:
            temp = min(gen.t_set_c, temp + 5.0)
        t += 0.2
    return step


def test_in_a_36_degc_room_the_fixed_target_never_ends_the_cool_down_and_the_room_s_does():
    stuck = _cool_in_a_room(C1Generator(60.0, 1, C1Params(hold_s=2.0, cool_timeout_s=300.0)), 36.0)
    assert stuck.timeout == "cool_timeout"
    gen = C1Generator(60.0, 1, C1Params(hold_s=2.0, cool_timeout_s=300.0))
    gen.set_room(36.0)
    assert gen.t_cool_target_c == 36.0 + ROOM_MARGIN_C
    done = _cool_in_a_room(gen, 36.0)
    assert done.done and done.timeout is None and done.completed_cycle == 1
    assert gen.to_dict()["room_c"] == 36.0  # kept with the generator's parameters


@pytest.mark.parametrize("room_c", [24.0, 36.0])
def test_a_c1_trial_on_the_simulated_rig_ends_its_cycles_in_its_room(tmp_path, room_c):
    """The simulated rig's room set to 36 degC: both cycles end (before: a cool_timeout fault after 15 min)."""
    clock = VirtualClock()
    rig = SimulatedRig(clock=clock, seed=3, params=PlantParams(t_room_c=room_c))
    spec = TrialSpec("C1", 120.0, 2, "ROOM1")
    result, path = run_trial(spec, rig, clock, ThermalModel.paper(), tmp_path / "room.h5")
    assert result.status == "completed" and result.cycles_completed == 2, result.reason
    assert result.room_c == pytest.approx(room_c, abs=0.5)
    target = max(35.0, result.room_c + ROOM_MARGIN_C)
    assert result.t_cool_target_c == pytest.approx(target)
    doc = result_json(result, path, spec)
    assert doc["room_c"] == pytest.approx(result.room_c, abs=1e-3)
    assert doc["t_cool_target_c"] == pytest.approx(target, abs=1e-3)
    s = read_session(path)
    assert s.meta("room_c") == pytest.approx(result.room_c, abs=1e-3)
    assert s.meta("t_cool_target_c") == pytest.approx(target, abs=1e-3)
    assert len(s.meta("room")["per_wire_c"]) == rig.info.n_channels
    # Each cycle ended at the target: the last cool-down reading is just below it.
    cool = s.samples[s.samples["phase"] == int(Phase.COOL)]
    assert cool["temp_c"][:, 0].min() > target - 1.0


def test_a_c2_trial_keeps_the_room_but_has_no_cool_down_target(tmp_path):
    clock = VirtualClock()
    rig = SimulatedRig(clock=clock, seed=3)
    spec = TrialSpec("C2", 120.0, 1, "ROOM2")
    result, path = run_trial(spec, rig, clock, ThermalModel.paper(), tmp_path / "c2.h5")
    assert result.status == "completed" and result.room_c == pytest.approx(24.0, abs=0.5)
    assert result.t_cool_target_c is None and result_json(result, path, spec)["t_cool_target_c"] is None


def test_stale_first_frames_wait_for_a_usable_reading_without_the_heated_wire():
    """A board just connected flags its first frames stale: the room comes from the next usable period, from
    the wires that are not driven (the driven one has been heating since the first period)."""
    from smatui.control.records import StepRecord
    from smatui.control.room import RoomWatch

    gen = C1Generator(60.0, 1)
    watch = RoomWatch(gen, channel=0)
    stale = int(ChannelStatus.STALE | ChannelStatus.HEATER_DISABLED)

    def record(temps, flags):
        return StepRecord(0.0, temps, 0.0, 0.5, 0.5, False, 1, int(Phase.HEAT), 0.0, flags, 0, 0)

    watch.on_step(record((math.nan,) * 3, (stale,) * 3))
    assert watch.room is None and gen.t_cool_target_c == 35.0
    watch.on_step(record((39.0, 36.2, 36.0), (0, 0, 0)))  # wire 0 already warmed by the first duty
    assert watch.room.room_c == 36.0 and gen.t_cool_target_c == 36.0 + ROOM_MARGIN_C
