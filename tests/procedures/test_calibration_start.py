"""Calibration starts with the wire near room temperature and states the limit it really held (issue 13.5)."""

import math

from smatui.control.generators import RandomPWMParams
from smatui.core.clock import VirtualClock
from smatui.procedures.calibration import limit_summary, run_calibration, wait_for_room_temperature
from smatui.rig.sim import SimulatedRig


def heat(rig, clock, channel=0, seconds=20.0):
    for _ in range(int(seconds / 0.2)):
        clock.sleep_until(clock.now() + 0.2)
        rig.read_sample()
        duties = [0.0] * rig.info.n_channels
        duties[channel] = 0.5
        rig.set_duties(duties)
    rig.all_off()


def test_waits_for_a_warm_wire_to_reach_the_room_showing_each_reading():
    clock = VirtualClock()
    rig = SimulatedRig(clock)
    heat(rig, clock)
    seen = []
    state = wait_for_room_temperature(rig, clock, 0, on_state=seen.append)
    assert seen[0].temp_c > seen[0].room_c + 10  # it started hot
    assert state.ready and state.temp_c <= state.room_c + 3.0 and state.t_s > 10
    assert all(s.room_c is not None and math.isfinite(s.room_c) for s in seen)
    assert rig.applied_duties == (0.0, 0.0, 0.0, 0.0)


def test_a_cool_wire_starts_at_once_and_a_stop_ends_the_wait():
    clock = VirtualClock()
    rig = SimulatedRig(clock)
    assert wait_for_room_temperature(rig, clock, 0).t_s == 0.0
    heat(rig, clock)
    state = wait_for_room_temperature(rig, clock, 0, stop=lambda: True)
    assert not state.ready


def test_the_limit_summary_states_the_peak_the_run_reached(tmp_path):
    clock = VirtualClock()
    rig = SimulatedRig(clock)
    params = RandomPWMParams(duration_s=180.0)
    fit, status, path = run_calibration(rig, clock, tmp_path / "cal.h5", params=params)
    summary = limit_summary(path, params.temp_limit_c)
    assert summary.peak_c > 0 and 0.0 <= summary.above_fraction <= 1.0
    if summary.above_fraction > 0:  # the wire runs on past the point where heating stops: say so
        assert f"peak {summary.peak_c:.1f} degC" in summary.text and "ran on past it" in summary.text
    else:
        assert "below the 110 degC limit" in summary.text
