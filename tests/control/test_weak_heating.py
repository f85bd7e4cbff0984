"""A weak heater supply is named as such (never a detached thermocouple), and a hold short of T_SET is flagged per
cycle and counted in the run's result."""

from __future__ import annotations

import pytest

from smatui.core.clock import VirtualClock
from smatui.procedures.fatigue import TrialSpec, run_trial
from smatui.rig.sim import Fault, SimulatedRig
from smatui.store.session import read_session


def trial(tmp_path, scale=None, controller="C1", t_set_c=140.0, cycles=2):
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=0, faults=[Fault("weak_supply", scale=scale)] if scale is not None else [])
    path = tmp_path / "t.h5"
    res, _ = run_trial(TrialSpec(controller, t_set_c, cycles, "B"), rig, clock, rig.nominal_model(), path)
    kinds = [k for _, k, _ in res.events if k not in ("start", "heaters_off", "end")]
    return res, kinds, path


@pytest.mark.parametrize("scale", [0.45, 0.35])
def test_a_weak_supply_that_barely_heats_is_weak_heating_not_a_detached_thermocouple(tmp_path, scale):
    res, kinds, _ = trial(tmp_path, scale)
    assert res.status == "fault" and kinds == ["weak_heating"]
    assert "heater supply" in res.events[-1][2] or "heater supply" in res.reason


def test_a_setpoint_never_reached_with_weak_heating_is_named_weak_heating(tmp_path):
    res, kinds, _ = trial(tmp_path, 0.5, cycles=1)
    assert res.status == "fault" and kinds == ["weak_heating"]
    assert res.reason == "weak_heating in cycle 1"
    text = next(m for _, k, m in res.events if k == "weak_heating")
    assert "setpoint was never reached" in text and "48 %" in text


@pytest.mark.parametrize(("scale", "controller"), [(0.8, "C1"), (0.55, "C1"), (0.7, "C2")])
def test_a_run_that_completes_on_a_weak_supply_says_so(tmp_path, scale, controller):
    res, kinds, path = trial(tmp_path, scale, controller)
    assert res.status == "completed"
    assert kinds.count("weak_heating") == 1  # the warning, once a run
    assert kinds.count("hold_below_set") == 2 and res.holds_below_set == 2
    assert all(c.hold_below_set and c.hold_max_c < 138.0 for c in res.cycles)
    assert all(c.heating_gain < 0.85 for c in res.cycles)
    cycles = read_session(path).cycles
    assert list(cycles["hold_below_set"]) == [1, 1]
    assert cycles["heating_gain"] == pytest.approx([c.heating_gain for c in res.cycles], rel=1e-5)


@pytest.mark.parametrize("controller", ["C1", "C2"])
def test_a_normal_run_reaches_t_set_and_warns_nothing(tmp_path, controller):
    res, kinds, path = trial(tmp_path, None, controller)
    assert res.status == "completed" and kinds == []
    assert res.holds_below_set == 0
    assert all(abs(c.hold_max_c - 140.0) < 1.0 and c.heating_gain > 0.95 for c in res.cycles)
    assert list(read_session(path).cycles["hold_below_set"]) == [0, 0]


@pytest.mark.parametrize("scale", [0.2, 0.3, 0.45])
def test_a_supply_that_weakens_mid_run_is_weak_heating(tmp_path, scale):
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=0, faults=[Fault("weak_supply", scale=scale, at_s=30.0)])
    res, _ = run_trial(TrialSpec("C1", 140.0, 2, "B"), rig, clock, rig.nominal_model(), tmp_path / "t.h5")
    kinds = [k for _, k, _ in res.events if k not in ("start", "heaters_off", "end")]
    assert res.status == "fault" and kinds == ["weak_heating"]
