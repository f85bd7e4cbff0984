"""The reading must respond to the heat put in: a detached thermocouple is caught from physics."""

import math
import random
import threading
import time

import numpy as np
import pytest

from smatui.control.loop_watchdog import LoopWatchdog
from smatui.control.plausibility import (
    DEFAULT_FREE_RUN_RMSE_C,
    MIN_BOUND_C,
    CycleModelError,
    ResponseCheck,
    ResponseMonitor,
)
from smatui.core.model import ThermalModel
from smatui.rig.sim import SIM_NOMINAL_MODEL as MODEL


def _linear_run(n, duty_of, noise_c=0.2, seed=1, t0=25.0):
    """Readings of the model itself (plus noise): what an attached thermocouple on a well-calibrated wire shows."""
    rng = random.Random(seed)
    t, out = t0, []
    for k in range(n):
        u = duty_of(k, t)
        out.append((t + rng.gauss(0.0, noise_c), u))
        t = MODEL.a1 * t + MODEL.a2 * u + MODEL.a3
    return out


def _bang_bang(t_set):
    return lambda k, t: 1.0 if t < t_set else 0.0


def test_bound_follows_the_models_measured_free_run_error():
    assert ResponseCheck.for_model(MODEL).bound_c == max(MIN_BOUND_C, 4 * DEFAULT_FREE_RUN_RMSE_C)
    assert ResponseCheck.for_model(MODEL, free_run_rmse_c=6.0).bound_c == pytest.approx(24.0)
    assert ResponseCheck.for_model(MODEL, free_run_rmse_c=0.5).bound_c == MIN_BOUND_C
    assert ResponseCheck.for_model(MODEL, free_run_rmse_c=math.nan).bound_c == MIN_BOUND_C
    assert ResponseCheck.for_model(MODEL).window_steps == 5  # one second at 0.2 s


def test_an_attached_thermocouple_is_never_called_detached():
    mon = ResponseMonitor(MODEL, ResponseCheck.for_model(MODEL))
    for temp, u in _linear_run(3000, _bang_bang(180.0)):
        assert not mon.update(temp, u).detached
    assert mon.max_deficit_c < 3.0


def test_a_stale_18_bit_reading_that_repeats_for_two_periods_is_not_a_fault():
    mon = ResponseMonitor(MODEL, ResponseCheck.for_model(MODEL))
    run = _linear_run(2000, _bang_bang(200.0), noise_c=0.0)
    held = None
    for k, (temp, u) in enumerate(run):
        if k % 2 == 0:
            held = temp  # the MCP9600 at 18 bit: a new conversion every other period
        assert not mon.update(held, u).detached, k


def test_a_thermocouple_that_comes_off_while_heating_is_caught_within_a_few_periods():
    mon = ResponseMonitor(MODEL, ResponseCheck.for_model(MODEL))
    rng = random.Random(3)
    t_wire, reading = 25.0, 25.0
    detached_at, caught_at = 30, None
    for k in range(200):
        u = 1.0 if reading < 140.0 else 0.2  # what a controller does with a reading that never rises
        if k < detached_at:
            reading = t_wire + rng.gauss(0, 0.2)
        else:
            reading = 24.0 + (reading - 24.0) * 0.4 + rng.gauss(0, 0.2)  # the bead falls to room temperature
        if mon.update(reading, u).detached:
            caught_at = k
            break
        t_wire = MODEL.a1 * t_wire + MODEL.a2 * u + MODEL.a3
    assert caught_at is not None
    assert (caught_at - detached_at) * MODEL.dt_s <= 2.0


def test_a_thermocouple_that_was_never_on_the_wire_is_caught_at_the_first_heating():
    mon = ResponseMonitor(MODEL, ResponseCheck.for_model(MODEL))
    rng = random.Random(4)
    caught = next((k for k in range(100) if mon.update(24.0 + rng.gauss(0, 0.2), 1.0).detached), None)
    assert caught is not None and caught * MODEL.dt_s <= 2.0


def test_fast_cooling_with_the_heater_off_is_not_a_detached_thermocouple():
    mon = ResponseMonitor(MODEL, ResponseCheck.for_model(MODEL))
    temp = 200.0
    for _ in range(100):
        temp = 24.0 + (temp - 24.0) * 0.7  # a fan: cools far faster than the model thinks
        assert not mon.update(temp, 0.0).detached


def test_a_nan_reading_restarts_the_window():
    mon = ResponseMonitor(MODEL, ResponseCheck.for_model(MODEL))
    for _ in range(4):
        mon.update(25.0, 1.0)
    assert math.isnan(mon.update(math.nan, 1.0).deficit_c)
    assert math.isnan(mon.update(25.0, 1.0).deficit_c)


def test_cycle_model_error_is_zero_for_the_model_itself_and_grows_with_mismatch():
    err = CycleModelError(MODEL)
    for temp, u in _linear_run(200, _bang_bang(150.0), noise_c=0.0):
        err.update(temp, u)
    rms, worst = err.take()
    assert rms < 1e-6 and worst < 1e-6
    assert all(math.isnan(x) for x in err.take())  # nothing since the last take
    err = CycleModelError(MODEL)
    for temp, u in _linear_run(200, _bang_bang(150.0), noise_c=1.0):
        err.update(temp, u)
    rms, worst = err.take()
    assert 0.8 < rms < 2.5 and worst > rms


def test_loop_watchdog_switches_heaters_off_when_the_feeds_stop():
    offs = []
    wd = LoopWatchdog(lambda: offs.append(time.monotonic()), period_wall_s=0.05, margin_s=0.05).start()
    try:
        for _ in range(10):
            wd.feed()
            last_feed = time.monotonic()
            time.sleep(0.02)
        assert not wd.tripped and not offs
        assert _wait(lambda: wd.tripped, 5.0)
        assert len(offs) == 1 and offs[0] - last_feed >= wd.limit_s - 0.005  # never before the limit
        assert wd.late_by_s >= 0.1
    finally:
        wd.stop()


def test_loop_watchdog_all_off_failure_still_marks_the_trip():
    def boom():
        raise RuntimeError("port gone")

    seen = threading.Event()
    wd = LoopWatchdog(boom, period_wall_s=0.01, margin_s=0.01, on_trip=lambda s: seen.set())
    wd._thread.run = lambda: _swallow(wd._watch)  # keep the thread's exception out of pytest's warnings
    wd.start()
    try:
        assert _wait(lambda: wd.tripped, 5.0) and seen.is_set()
    finally:
        wd.stop()


def test_loop_watchdog_refuses_a_nonsense_period():
    with pytest.raises(ValueError):
        LoopWatchdog(lambda: None, period_wall_s=0.0)


def _swallow(fn):
    try:
        fn()
    except RuntimeError:
        pass


def _wait(cond, timeout_s):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.005)
    return cond()


def test_the_windowed_deficit_is_the_models_own_free_run_minus_the_reading():
    # The monitor's closed form (weights computed once) against ThermalModel.simulate over the same window.
    check = ResponseCheck.for_model(MODEL)
    mon = ResponseMonitor(MODEL, check)
    rng = random.Random(7)
    readings, duties = [], []
    for k in range(400):
        temp = 25.0 + 150.0 * rng.random()
        u = rng.choice([0.0, 0.0, rng.random()])  # windows with and without heat
        mon.update(temp, u)
        readings.append(temp)
        duties.append(u)
        w = check.window_steps
        if k >= w:
            free_run = MODEL.simulate(readings[k - w], np.array(duties[k - w : k]))
            assert mon.deficit_c == pytest.approx(free_run[-1] - temp, abs=1e-9)
            heat_only = ThermalModel(MODEL.a1, MODEL.a2, 0.0, MODEL.dt_s).simulate(0.0, np.array(duties[k - w : k]))
            assert mon.heating_c == pytest.approx(heat_only[-1], abs=1e-9)
