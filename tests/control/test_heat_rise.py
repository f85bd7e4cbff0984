"""The heating watch without a model (control/heat_rise.py): calibration runs meet a thermocouple off the wire, and
the causes are named (reversed, swapped, weak heating) by both nets."""

from __future__ import annotations

import pytest

from smatui.control.generators import RandomPWMParams
from smatui.control.heat_rise import ARM_RISE_C, HeatRiseWatch, name_cause
from smatui.control.listener import RunListener
from smatui.core.clock import VirtualClock
from smatui.procedures.calibration import run_calibration
from smatui.procedures.fatigue import TrialSpec, run_trial
from smatui.rig.sim import Fault, SimulatedRig


class TruePeak(RunListener):
    """The plant's real wire temperature, every period (what a detached thermocouple no longer shows)."""

    def __init__(self, rig: SimulatedRig) -> None:
        self.rig = rig
        self.peak_c = -1e9
        self.faults = []

    def wants_steps(self) -> bool:
        return True

    def on_step(self, step) -> None:
        self.peak_c = max(self.peak_c, self.rig.true_temp_c(0))

    def on_event(self, t_s, kind, text, fault=None) -> None:
        if fault is not None:
            self.faults.append((t_s, fault))


def calibrate(tmp_path, faults=(), ceiling_c=110.0, duration_s=600.0, seed=0):
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=seed, faults=list(faults))
    listener = TruePeak(rig)
    params = RandomPWMParams(duration_s=duration_s, temp_limit_c=ceiling_c)
    fit, status, _ = run_calibration(rig, clock, tmp_path / "cal.h5", params=params, seed=seed, listener=listener)
    return fit, status, listener


@pytest.mark.parametrize(("at_s", "ceiling_c"), [(0.0, 110.0), (100.0, 110.0), (100.0, 180.0)])
def test_calibration_with_a_detached_thermocouple_ends_quickly_with_the_wire_bounded(tmp_path, at_s, ceiling_c):
    fit, status, seen = calibrate(tmp_path, [Fault("detached_tc", 0, at_s=at_s)], ceiling_c=ceiling_c)
    assert fit is None and status == "fault"
    (t_s, fault), *_ = seen.faults
    assert fault.kind == "tc_detached"
    assert t_s - at_s < 6.0  # measured: 4.2 s from a cold start, 0.4 s when it comes off a hot wire
    # The drill's acceptance: the true peak stays below the calibration's ceiling + 25 degC (measured: 102.5 degC
    # from a cold start, 117 and 182 degC when it comes off at 110 and 180 degC ceilings).
    assert seen.peak_c < ceiling_c + 25.0


@pytest.mark.parametrize(("seed", "ceiling_c"), [(0, 110.0), (1, 180.0), (2, 110.0)])
def test_calibration_without_a_fault_completes(tmp_path, seed, ceiling_c):
    fit, status, seen = calibrate(tmp_path, ceiling_c=ceiling_c, seed=seed)
    assert status == "completed" and not seen.faults
    assert fit is not None


@pytest.mark.parametrize(
    ("fault", "kind"),
    [
        (Fault("tc_reversed", 0), "tc_reversed"),
        (Fault("tc_swapped", 0), "tc_swapped"),
        (Fault("weak_supply", scale=0.2), "weak_heating"),
    ],
)
def test_calibration_names_the_cause(tmp_path, fault, kind):
    _, status, seen = calibrate(tmp_path, [fault], duration_s=60.0)
    assert status == "fault"
    assert [f.kind for _, f in seen.faults] == [kind]
    assert seen.faults[0][0] < 8.0


@pytest.mark.parametrize(
    ("fault", "kind"),
    [
        (Fault("tc_reversed", 0), "tc_reversed"),
        (Fault("tc_swapped", 0), "tc_swapped"),
        (Fault("tc_swapped", 0, at_s=30.0), "tc_swapped"),
        (Fault("tc_reversed", 0, at_s=30.0), "tc_reversed"),
        (Fault("detached_tc", 0, at_s=30.0), "tc_detached"),
    ],
)
def test_the_model_based_net_names_the_cause(tmp_path, fault, kind):
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=0, faults=[fault])
    res, _ = run_trial(TrialSpec("C1", 140.0, 2, "B"), rig, clock, rig.nominal_model(), tmp_path / "t.h5")
    assert res.status == "fault"
    faults = [k for _, k, _ in res.events if k not in ("start", "heaters_off", "end")]
    assert faults == [kind]
    if fault.at_s == 0.0:
        assert next(t for t, k, _ in res.events if k == kind) < 2.0  # measured: 1.4 s


def run_watch(temps, duties, period_s=0.2):
    watch = HeatRiseWatch(period_s)
    fired = [watch.update(t, u) for t, u in zip(temps, duties)]
    return watch, fired


def test_a_hot_steady_state_is_not_a_fault_but_a_reading_falling_to_the_room_is():
    # A wire heated from 24 degC at constant duty towards 150 degC (tau 19 s), held there: no fault.
    n = 1500
    temps = [24.0 + 126.0 * (1.0 - 0.99**k) for k in range(n)]
    watch, fired = run_watch(temps, [0.5] * n)
    assert not any(fired)
    assert watch.bound_c > ARM_RISE_C
    # The thermocouple comes off: the reading falls to the room while the same heat goes in.
    watch, fired = run_watch(temps + [24.0] * 10, [0.5] * (n + 10))
    assert fired.index(True) - n < 4


def test_no_heat_no_judgement():
    _, fired = run_watch([24.0] * 300, [0.0] * 300)
    assert not any(fired)


def test_name_cause_signatures():
    first = (24.0, 24.0, 24.0)
    assert name_cause(0, (10.0, 24.0, 24.0), first, False) == "tc_reversed"
    assert name_cause(0, (24.0, 80.0, 24.0), first, False) == "tc_swapped"
    assert name_cause(0, (40.0, 24.0, 24.0), first, True) == "weak_heating"
    assert name_cause(0, (24.0, 24.0, 24.0), first, False) == "tc_detached"
