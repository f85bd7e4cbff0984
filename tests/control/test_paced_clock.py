"""Simulated time at a speed factor survives host stalls (issue 13.1): the board's watchdog must not trip."""

import time

import pytest

from smatui.control.generators import C2Generator, C2Params
from smatui.control.loop import ControlLoop, LoopConfig
from smatui.control.supervisor import Supervisor
from smatui.core.clock import PacedClock, ScaledClock, VirtualClock, make_sim_clock
from smatui.rig.sim import SIM_NOMINAL_MODEL, SimulatedRig


class StallingRig:
    """A simulated rig whose host stalls once (as a UI redraw or a GC would) while heating, before a reading."""

    def __init__(self, rig, stall_at_read: int = 20, stall_s: float = 0.05):
        self.rig, self.stall_at, self.stall_s = rig, stall_at_read, stall_s
        self.reads = 0

    @property
    def info(self):
        return self.rig.info

    def read_sample(self):
        self.reads += 1
        if self.reads == self.stall_at:
            time.sleep(self.stall_s)
        return self.rig.read_sample()

    def set_duties(self, duties):
        self.rig.set_duties(duties)

    def all_off(self):
        self.rig.all_off()

    def close(self):
        self.rig.close()


def run_with_stall(clock):
    rig = StallingRig(SimulatedRig(clock))
    gen = C2Generator(140.0, 1, C2Params(heat_s=6.0, cool_s=2.0))
    loop = ControlLoop(rig, clock, gen, Supervisor(SIM_NOMINAL_MODEL, 140.0), LoopConfig(t_set_c=140.0))
    return loop.run()


def test_a_stall_at_200x_does_not_trip_the_simulated_watchdog():
    clock = PacedClock(200.0)
    res = run_with_stall(clock)
    assert res.status == "completed", res.reason
    assert not any(kind == "watchdog" for _, kind, _ in res.events)
    assert res.duration_s == pytest.approx(8.0, abs=0.3)  # rig time is the plan's, not plan + stall


def test_the_same_stall_trips_it_on_plain_scaled_time():
    # What the TUI did before: 50 ms of wall time is 10 s of rig time at 200x, past the 0.5 s watchdog.
    res = run_with_stall(ScaledClock(200.0))
    assert res.status == "fault"
    assert any(kind == "watchdog" for _, kind, _ in res.events)


def test_paced_time_only_moves_when_asked_and_never_backwards():
    clock = PacedClock(1000.0)
    assert clock.now() == 0.0
    time.sleep(0.01)
    assert clock.now() == 0.0  # a stall does not move simulated time
    clock.sleep_until(0.5)
    assert clock.now() == 0.5
    clock.sleep_until(0.2)
    assert clock.now() == 0.5
    clock.advance_idle()  # idle: follows the wall clock
    assert clock.now() > 0.5


def test_a_long_stall_restarts_the_pacing_instead_of_racing():
    clock = PacedClock(100.0, max_lag_s=0.1)
    clock.sleep_until(0.2)
    time.sleep(0.02)  # 2 s of simulated time behind
    clock.sleep_until(0.4)
    assert clock.stalls == 1
    assert clock.now() == 0.4


def test_speed_values_choose_the_clock():
    assert isinstance(make_sim_clock(None), VirtualClock)
    assert isinstance(make_sim_clock("max"), VirtualClock)
    assert type(make_sim_clock(1)) is ScaledClock
    assert isinstance(make_sim_clock(20), PacedClock)
    with pytest.raises(ValueError):
        PacedClock(0)
