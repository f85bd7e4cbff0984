"""The simulated rig follows the board's heat-permission rule and has the emulator's fault set."""

from __future__ import annotations

import math

import pytest

from smatui.core.clock import VirtualClock
from smatui.rig.base import ChannelStatus, LinkLost, RigStatus
from smatui.rig.sim import SimulatedRig
from smatui.rig.sim_faults import FAULT_KINDS, Fault


def make(**kw):
    clock = VirtualClock()
    return clock, SimulatedRig(clock=clock, seed=3, **kw)


def run(clock, rig, seconds, duties=None, dt=0.05):
    """Advance the clock, reading samples (the serial rig's pings do no more), optionally sending duties."""
    samples = []
    for _ in range(int(round(seconds / dt))):
        clock.advance(dt)
        samples.append(rig.read_sample())
        if duties is not None:
            rig.set_duties(duties)
    return samples


def test_reading_alone_does_not_keep_the_heaters_on():
    clock, rig = make()
    rig.set_duties([0.3, 0, 0, 0])
    samples = run(clock, rig, 2.0)
    assert rig.applied_duties == (0, 0, 0, 0)
    assert samples[-1].status & RigStatus.WATCHDOG_TRIPPED and samples[-1].status & RigStatus.HEAT_EXPIRED
    # Off within the watchdog time (0.5 s) plus one read period.
    first_tripped = next(s.t_s for s in samples if s.status & RigStatus.WATCHDOG_TRIPPED)
    assert first_tripped <= 0.55 + 0.05
    # Duties every period keep it heating.
    clock, rig = make()
    run(clock, rig, 2.0, duties=[0.3, 0, 0, 0])
    assert rig.applied_duties[0] == 0.3


def test_detached_thermocouple_reads_room_temperature_while_the_wire_heats():
    clock, rig = make(faults=[Fault("detached_tc", 0, at_s=0.0)])
    samples = run(clock, rig, 5.0, duties=[0.5, 0, 0, 0])
    s = samples[-1]
    assert s.channel_status[0] == 0
    assert abs(s.temps_c[0] - rig.params.t_room_c) < 1.5
    assert rig.true_temp_c(0) > rig.params.t_room_c + 40


def test_tc_open_turns_the_wire_off_like_the_firmware():
    clock, rig = make(faults=[Fault("tc_open", 1, at_s=1.0)])
    samples = run(clock, rig, 2.0, duties=[0.3, 0.3, 0.3, 0.3])
    s = samples[-1]
    assert math.isnan(s.temps_c[1]) and s.channel_status[1] & ChannelStatus.TC_OPEN
    assert s.channel_status[1] & ChannelStatus.HEATER_DISABLED
    assert rig.applied_duties == (0.3, 0.0, 0.3, 0.3)


def test_i2c_stuck_for_a_while_then_recovered():
    clock, rig = make(faults=[Fault("i2c_stuck", at_s=1.0, duration_s=0.5)])
    samples = run(clock, rig, 2.0, duties=[0.3] * 4)
    stuck = [s for s in samples if 1.0 <= s.t_s < 1.5]
    assert stuck and all(all(c & ChannelStatus.SENSOR_MISSING for c in s.channel_status) for s in stuck)
    assert all(math.isfinite(t) for t in samples[-1].temps_c) and samples[-1].channel_status == (0, 0, 0, 0)
    assert rig.applied_duties == (0.3,) * 4


def test_load_cell_stuck():
    clock, rig = make(faults=[Fault("load_cell_stuck", at_s=0.5)])
    samples = run(clock, rig, 1.0, duties=[0, 0, 0, 0])
    assert not samples[0].status & RigStatus.FORCE_STUCK and math.isfinite(samples[0].force_n)
    assert samples[-1].status & RigStatus.FORCE_STUCK and math.isnan(samples[-1].force_n)


def test_board_reset_turns_everything_off_and_needs_a_reconnect():
    clock, rig = make(faults=[Fault("board_reset", at_s=1.0)])
    run(clock, rig, 0.9, duties=[0.4] * 4)
    assert rig.applied_duties == (0.4,) * 4
    clock.advance(0.2)
    with pytest.raises(LinkLost, match="restarted"):
        rig.read_sample()
    with pytest.raises(LinkLost):
        rig.set_duties([0.4] * 4)
    assert rig.applied_duties == (0.0,) * 4
    rig.reconnect()
    rig.read_sample()
    assert rig.applied_duties == (0.0,) * 4  # nothing heats until the host asks again
    rig.set_duties([0.2] * 4)
    assert rig.applied_duties == (0.2,) * 4


def test_true_temp_follows_the_heater_map():
    clock, rig = make(heater_map=[1, 0, 2, 3])
    run(clock, rig, 3.0, duties=[0.5, 0, 0, 0])
    assert rig.true_temp_c(0) > rig.true_temp_c(1) + 20  # channel 0 heats wire 1


def test_fault_kinds_and_bad_values():
    assert {"detached_tc", "tc_open", "i2c_stuck", "load_cell_stuck", "board_reset"} <= set(FAULT_KINDS)
    with pytest.raises(ValueError, match="unknown fault"):
        Fault("serial_flood")
    with pytest.raises(ValueError, match="duration"):
        Fault("i2c_stuck", duration_s=0)


def test_weak_supply_heats_with_a_share_of_the_power():
    clock, rig = make()
    run(clock, rig, 2.0, duties=[0.5, 0, 0, 0])
    full = rig.true_temp_c(0) - rig.params.t_room_c
    clock, rig = make(faults=[Fault("weak_supply", scale=0.5)])
    run(clock, rig, 2.0, duties=[0.5, 0, 0, 0])
    assert rig.true_temp_c(0) - rig.params.t_room_c == pytest.approx(full / 2, rel=0.1)
    assert rig.applied_duties[0] == 0.5  # the board still switches the duty it was sent
    with pytest.raises(ValueError):
        Fault("weak_supply", scale=1.5)


def test_swapped_thermocouples_read_each_others_wire():
    clock, rig = make(faults=[Fault("tc_swapped", 0, other=2)])
    s = run(clock, rig, 3.0, duties=[0.5, 0, 0, 0])[-1]
    assert abs(s.temps_c[0] - rig.params.t_room_c) < 1.5
    assert s.temps_c[2] > rig.params.t_room_c + 40 and abs(s.temps_c[1] - rig.params.t_room_c) < 1.5


def test_a_reversed_thermocouple_falls_as_its_wire_heats():
    clock, rig = make(faults=[Fault("tc_reversed", 0)])
    s = run(clock, rig, 3.0, duties=[0.5, 0, 0, 0])[-1]
    assert s.temps_c[0] == pytest.approx(2 * rig.params.t_room_c - rig.wires[0].state.tc_c, abs=1.0)
    assert s.temps_c[0] < rig.params.t_room_c - 40


def test_a_stuck_mosfet_heats_its_wire_with_every_duty_at_0():
    clock, rig = make(faults=[Fault("mosfet_stuck", 2, at_s=0.0)])
    run(clock, rig, 3.0, duties=[0, 0, 0, 0])
    assert rig.applied_duties == (0.0, 0.0, 1.0, 0.0)  # what the heater really does
    temps = rig.true_state()[2]
    assert temps[2] > rig.params.t_room_c + 40 and abs(temps[0] - rig.params.t_room_c) < 5


def test_a_weak_supply_heats_its_share_for_the_same_duty():
    clock, rig = make()
    run(clock, rig, 5.0, duties=[0.3, 0, 0, 0])
    clock_w, weak = make(faults=[Fault("weak_supply", at_s=0.0, scale=0.25)])
    run(clock_w, weak, 5.0, duties=[0.3, 0, 0, 0])
    room = rig.params.t_room_c
    assert weak.applied_duties[0] == 0.3  # the PWM is the same, the heat is not
    assert 0.15 < (weak.true_temp_c(0) - room) / (rig.true_temp_c(0) - room) < 0.4


def test_swapped_thermocouples_read_each_other_s_wire():
    clock, rig = make(faults=[Fault("tc_swapped", 0, at_s=0.0)])  # with the next channel, 1
    s = run(clock, rig, 5.0, duties=[0.5, 0, 0, 0])[-1]
    tc = [w.state.tc_c for w in rig.wires]  # what each wire's junction is at (it lags the wire while heating)
    assert abs(s.temps_c[1] - tc[0]) < 1 and abs(s.temps_c[0] - tc[1]) < 1
    assert s.temps_c[1] > rig.params.t_room_c + 40 and s.channel_status == (0, 0, 0, 0)
