"""The simulated plant's own long-life curve, and the demo's seeded bundle draws."""

import random

import numpy as np
import pytest

from smatui.control.generators import make_generator
from smatui.control.loop import ControlLoop, LoopConfig
from smatui.control.supervisor import Supervisor
from smatui.core.clock import VirtualClock
from smatui.procedures.demo import demo_jobs, plant_recommended_c
from smatui.rig.plant import (
    PlantParams,
    WirePlant,
    draw_bundle,
    long_life_curve_n,
    long_life_force_n,
    with_overrides,
)
from smatui.rig.sim import SimulatedRig

QUIET = dict(
    force_noise_n=0.0,
    spike_prob=0.0,
    h_scatter_per_c=0.0,
    spread_f_cap=0.0,
    spread_t50_c=0.0,
    spread_h_floor=0.0,
    spread_hot_slope=0.0,
)


@pytest.mark.parametrize("controller,t_set_c", [("C1", 130.0), ("C2", 160.0), ("C1", 200.0)])
def test_long_life_force_is_what_the_noise_free_plant_settles_on(controller, t_set_c):
    # Fast fatigue rates: the plant reaches its floor in a few cycles, so the last cycle shows F_inf itself.
    params = with_overrides(PlantParams(), fatigue_rate_fast=8.0, fatigue_rate_slow=8.0, **QUIET)
    clock = VirtualClock()
    rig = SimulatedRig(clock, params=params, bundle_key="x")
    peaks = []

    class PeakSpy(WirePlant):
        """The same wire, noting each cycle's peak as the plant ends the cycle."""

        def _end_cycle(self) -> None:
            peaks.append(self.state.peak_c)
            super()._end_cycle()

    wire = rig.wires[0]
    rig.wires[0] = PeakSpy(wire.p, wire.bundle, wire.rng)  # a fresh wire of the same draw: nothing ran yet
    loop = ControlLoop(
        rig,
        clock,
        make_generator(controller, t_set_c, 5),
        Supervisor(rig.nominal_model(), t_set_c, 0.15),
        LoopConfig(channel=0, t_set_c=t_set_c, hard_limit_c=250.0),
    )
    result = loop.run()
    assert result.status == "completed", result.reason
    last = result.cycles[-1].f_max_n
    assert last == pytest.approx(long_life_force_n(params, peaks[-1]), abs=0.01)
    assert abs(peaks[-1] - t_set_c) < 3.0  # the supervisor holds the peak near T_SET (the curve's assumption)


def test_plant_curve_rises_plateaus_and_falls_past_the_knee():
    p = PlantParams()
    f = dict(
        zip((100, 118, 130, 140, 160, 175, 200, 230), long_life_curve_n(p, (100, 118, 130, 140, 160, 175, 200, 230)))
    )
    assert f[100] < f[118] < f[130] < f[140] < f[160]
    assert f[160] == pytest.approx(p.f_cap_n * p.h_floor, abs=0.01)
    assert f[230] < 0.55 * f[160]


def test_plant_recommended_temperature_by_the_report_rule():
    p = PlantParams()
    rec, tol = plant_recommended_c(p, 100.0, 240.0)
    top = max(long_life_curve_n(p, np.arange(100, 240.5, 0.5)))
    f118, f130 = long_life_curve_n(p, (118.0, 130.0))
    assert f118 < top - tol < f130 and 118 < rec < 130  # the "130" is the first tested T past it
    assert rec == 122


def test_demo_draws_follow_the_seed_and_none_keeps_the_old_draws():
    p = PlantParams()
    old = SimulatedRig(VirtualClock(), bundle_key="D-C1-140").wires[0].bundle
    assert old == draw_bundle(p, random.Random("bundle-D-C1-140"))
    one = SimulatedRig(VirtualClock(), bundle_key="D-C1-140", draw_seed=1).wires[0].bundle
    two = SimulatedRig(VirtualClock(), bundle_key="D-C1-140", draw_seed=2).wires[0].bundle
    assert one != two and one != old
    assert one == SimulatedRig(VirtualClock(), bundle_key="D-C1-140", draw_seed=1).wires[0].bundle
    rig = SimulatedRig(VirtualClock(), bundle_key="other", draw_seed=1)
    rig.swap_bundle("D-C1-140")  # the lift swaps the same bundle back in: same draw
    assert rig.wires[0].bundle == one


def test_campaign_jobs_carry_the_seed():
    jobs = demo_jobs("/tmp/x", 100, 7)
    assert len(jobs) == 14 and {j[-1] for j in jobs} == {7}
    assert [j[4] for j in jobs][:2] == ["D-C1-100", "D-C1-118"]
