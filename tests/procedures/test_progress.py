"""Time left from the cycles already run (issue 13.7)."""

import math

import pytest

from smatui.control.planning import planned_cycle_s
from smatui.procedures.progress import RunProgress
from smatui.rig.sim import SIM_NOMINAL_MODEL


class FakeWall:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_time_left_uses_the_cycles_run_not_the_plan():
    p = RunProgress(cycles_total=10, planned_cycle_s=90.0)
    assert p.time_left_s(0.0) == 900.0
    p.cycle_done(0.0, 60.0)
    p.cycle_done(60.0, 120.0)
    assert p.time_left_s(120.0) == 8 * 60.0
    assert p.time_left_s(150.0) == 8 * 60.0 - 30.0


def test_time_left_does_not_count_down_while_paused():
    p = RunProgress(cycles_total=3, planned_cycle_s=60.0)
    p.cycle_done(0.0, 60.0)
    assert p.time_left_s(60.0 + 500.0, paused=True) == 2 * 60.0  # 500 s of pause changed nothing


def test_nothing_is_left_once_every_cycle_is_done():
    p = RunProgress(cycles_total=1, planned_cycle_s=60.0)
    p.cycle_done(0.0, 55.0)
    assert p.time_left_s(400.0) == 0.0


def test_wall_time_left_follows_the_observed_rate():
    wall = FakeWall()
    p = RunProgress(cycles_total=2, planned_cycle_s=100.0, wall=wall)
    assert math.isnan(p.wall_left_s(0.0))
    p.observe(0.0)
    wall.t += 1.0
    p.observe(20.0)  # 20 rig seconds in one wall second
    assert p.rate == pytest.approx(20.0)
    assert p.wall_left_s(20.0) == pytest.approx((200.0 - 20.0) / 20.0)


def test_the_plan_from_the_model_is_closer_than_the_rule_of_thumb():
    # Measured on the simulated bundle (C1, T_SET 140): 67.4 s per cycle; the rule of thumb says 88 s.
    rule = planned_cycle_s("C1", 140.0, None)
    planned = planned_cycle_s("C1", 140.0, SIM_NOMINAL_MODEL)
    assert rule == 88.0
    assert abs(planned - 67.4) < abs(rule - 67.4)
    assert planned_cycle_s("C2", 140.0, SIM_NOMINAL_MODEL) == pytest.approx(110.0, abs=0.3)
