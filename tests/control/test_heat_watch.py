"""The host's uncommanded-heat watch: every wire, judged on its reading, never on the commanded duty."""

import math
import random

import pytest

from smatui.control.heat_watch import UNCOMMANDED_HEAT, HeatWatchBounds, UncommandedHeatWatch

DT = 0.2


def run(watch, temps_of_t, duties_of_t, t0, t1):
    """Feed the watch from t0 to t1; returns the first fault and its time."""
    t = t0
    while t <= t1 + 1e-9:
        fault = watch.update(t, duties_of_t(t), temps_of_t(t))
        if fault is not None:
            return fault, t
        t += DT
    return None, None


def test_a_wire_heating_with_duty_0_is_caught_on_whichever_wire_and_says_cut_the_supply():
    rng = random.Random(1)
    watch = UncommandedHeatWatch(4)
    room = 24.0

    def temps(t):  # wire 3 (index 2) starts heating by itself at t = 10 s, 15 degC/s
        return [room + rng.gauss(0, 0.25) + (15.0 * (t - 10.0) if i == 2 and t > 10.0 else 0.0) for i in range(4)]

    fault, t = run(watch, temps, lambda t: [0.0, 0.0, 0.0, 0.0], 0.0, 30.0)
    assert fault is not None and fault.kind == UNCOMMANDED_HEAT
    assert "wire 3 heating with duty 0" in fault.text and "cut the heater supply now" in fault.text
    assert 10.0 < t <= 10.0 + 3 * DT
    assert watch.latched() == [2] and watch.heating_with_duty_0() == [False, False, True, False]


def test_no_fault_from_noise_a_warming_room_or_heat_still_on_its_way_after_a_pulse():
    rng = random.Random(2)
    watch = UncommandedHeatWatch(2)

    def heat(t):  # wire 1 heated from 10 to 20 s, coasting up 10 degC for 2.5 s after its duty went to 0
        if t < 10.0:
            return 0.0
        if t < 20.0:
            return 4.0 * (t - 10.0)
        if t < 22.5:
            return 40.0 + 4.0 * (t - 20.0)
        return 50.0 * math.exp(-(t - 22.5) / 20.0)

    def temps(t):
        room = 24.0 + 0.4 * t / 60.0  # a room warming 0.4 degC a minute
        return [room + rng.gauss(0, 0.25) + heat(t), room + rng.gauss(0, 0.25)]

    def duties(t):
        return [0.5 if 10.0 <= t < 20.0 else 0.0, 0.0]

    fault, _ = run(watch, temps, duties, 0.0, 1800.0)
    assert fault is None


def test_a_commanded_duty_is_never_called_uncommanded_and_the_operator_release_rearms():
    watch = UncommandedHeatWatch(1)
    fault, _ = run(watch, lambda t: [24.0 + 5.0 * t], lambda t: [0.3], 0.0, 20.0)
    assert fault is None  # heating on purpose
    watch = UncommandedHeatWatch(1)
    fault, t = run(watch, lambda t: [24.0 + (3.0 * (t - 6.0) if t > 6.0 else 0.0)], lambda t: [0.0], 0.0, 20.0)
    assert fault is not None
    assert watch.update(t + DT, [0.0], [80.0]) is None  # reported once
    assert not watch.back_near_reference(0, 40.0) and watch.back_near_reference(0, 25.0)
    watch.release(0, t + 1.0)
    assert watch.latched() == []
    # re-armed only after the settle time: a rise right after the release is not judged yet
    assert watch.update(t + 2.0, [0.0], [60.0]) is None


def test_readings_that_are_not_numbers_are_skipped_and_bad_bounds_refused():
    watch = UncommandedHeatWatch(1)
    fault, _ = run(watch, lambda t: [math.nan], lambda t: [0.0], 0.0, 10.0)
    assert fault is None
    with pytest.raises(ValueError, match="rise_c"):
        HeatWatchBounds(rise_c=math.nan)
