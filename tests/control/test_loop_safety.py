"""The loop's own safety nets on the host: a reading that does not respond to heat, and a stalled loop."""

import random
import time

from smatui.control.generators import C1Generator, C2Generator, C2Params
from smatui.control.listener import RunListener
from smatui.control.loop import ControlLoop, LoopConfig
from smatui.control.supervisor import Supervisor
from smatui.core.clock import ScaledClock, VirtualClock
from smatui.rig.base import Sample
from smatui.rig.sim import SIM_NOMINAL_MODEL, SimulatedRig


class DetachedThermocouple:
    """Wraps a simulated rig: from ``at_s`` on, channel ``channel`` reads the room plus noise (the bead came off)."""

    def __init__(self, rig: SimulatedRig, channel: int, at_s: float, room_c: float = 24.0) -> None:
        self.rig, self.channel, self.at_s, self.room_c = rig, channel, at_s, room_c
        self._rng = random.Random(7)
        self._reading = None
        self.true_peak_c = -1e9
        self.detached_peak_true_c = -1e9

    info = property(lambda self: self.rig.info)

    def read_sample(self) -> Sample:
        s = self.rig.read_sample()
        true = self.rig.wires[self.channel].state.temp_c
        self.true_peak_c = max(self.true_peak_c, true)
        if s.t_s < self.at_s:
            return s
        self.detached_peak_true_c = max(self.detached_peak_true_c, true)
        prev = s.temps_c[self.channel] if self._reading is None else self._reading
        self._reading = self.room_c + (prev - self.room_c) * 0.5  # the bead cools to the room in about a second
        temps = list(s.temps_c)
        temps[self.channel] = round((self._reading + self._rng.gauss(0, 0.2)) * 16) / 16
        return Sample(s.t_s, tuple(temps), s.force_n, s.channel_status, s.status, s.seq)

    def set_duties(self, duties):
        self.rig.set_duties(duties)

    def all_off(self):
        self.rig.all_off()

    def close(self):
        self.rig.close()

    @property
    def applied_duties(self):
        return self.rig.applied_duties


class _Steps(RunListener):
    def __init__(self, fn):
        self.fn = fn

    def on_step(self, record):
        self.fn(record)


def _c1_loop(rig, clock, t_set=140.0, cycles=3, **config):
    gen = C1Generator(t_set, cycles)
    return ControlLoop(rig, clock, gen, Supervisor(SIM_NOMINAL_MODEL, t_set), LoopConfig(t_set_c=t_set, **config))


def test_a_thermocouple_that_comes_off_while_holding_at_t_set_ends_the_run_quickly_and_safely():
    clock = VirtualClock()
    rig = DetachedThermocouple(SimulatedRig(clock), channel=0, at_s=1e9)
    loop = _c1_loop(rig, clock)
    # Find when the first hold starts on an identical run, then detach 1 s into it.
    probe_clock = VirtualClock()
    probe = _c1_loop(SimulatedRig(probe_clock), probe_clock)
    hold_t = []
    probe.listener = _Steps(lambda r: hold_t.append(r.t_s) if r.phase == 2 and not hold_t else None)
    probe.run()
    rig.at_s = hold_t[0] + 1.0

    res = loop.run()
    events = [e[1] for e in res.events]
    assert res.status == "fault" and "tc_detached" in events, res.events
    t_fault = next(e[0] for e in res.events if e[1] == "tc_detached")
    assert t_fault - rig.at_s <= 2.0
    assert rig.detached_peak_true_c < 140.0 + 25.0
    assert rig.applied_duties == (0.0,) * 4


def test_the_response_check_never_fires_on_healthy_runs_across_the_paper_range():
    for t_set, gen in [(100.0, "C1"), (175.0, "C1"), (230.0, "C1"), (100.0, "C2"), (220.0, "C2")]:
        clock = VirtualClock()
        rig = SimulatedRig(clock, bundle_key=f"healthy-{gen}-{t_set:g}")
        g = C1Generator(t_set, 4) if gen == "C1" else C2Generator(t_set, 4)
        loop = ControlLoop(rig, clock, g, Supervisor(SIM_NOMINAL_MODEL, t_set), LoopConfig(t_set_c=t_set))
        res = loop.run()
        assert res.status == "completed", (gen, t_set, res.reason)
        assert loop._response.max_deficit_c < loop._response.check.bound_c


def test_each_cycle_carries_the_models_prediction_error():
    clock = VirtualClock()
    rig = SimulatedRig(clock)
    gen = C2Generator(140.0, 2, C2Params(heat_s=10.0, cool_s=20.0))
    res = ControlLoop(rig, clock, gen, Supervisor(SIM_NOMINAL_MODEL, 140.0), LoopConfig(t_set_c=140.0)).run()
    assert len(res.cycles) == 2
    for c in res.cycles:
        assert 0.0 < c.model_rmse_c < 5.0 and c.model_max_err_c >= c.model_rmse_c


def test_a_stalled_loop_gets_its_heaters_switched_off_by_the_host_watchdog():
    clock = ScaledClock(1.0)
    rig = SimulatedRig(clock)
    gen = C2Generator(140.0, 1, C2Params(heat_s=30.0, cool_s=5.0))
    loop = ControlLoop(
        rig,
        clock,
        gen,
        Supervisor(SIM_NOMINAL_MODEL, 140.0),
        LoopConfig(t_set_c=140.0, realtime=False, loop_watchdog_margin_s=0.1),
    )
    seen = {"n": 0, "duties_after_stall": None}

    def on_step(rec):
        seen["n"] += 1
        if seen["n"] == 5 and rec.u > 0:
            time.sleep(0.6)  # the control thread hangs with the heater on
            seen["duties_after_stall"] = rig.applied_duties  # before the loop touches the rig again

    loop.listener = _Steps(on_step)
    res = loop.run()
    assert seen["duties_after_stall"] == (0.0,) * 4  # the watchdog thread switched them off during the stall
    assert res.status == "fault" and "loop_stalled" in [e[1] for e in res.events]
    assert rig.applied_duties == (0.0,) * 4


def test_no_loop_watchdog_on_the_virtual_clock():
    clock = VirtualClock()
    rig = SimulatedRig(clock)
    loop = ControlLoop(
        rig,
        clock,
        C2Generator(140.0, 1, C2Params(heat_s=5.0, cool_s=5.0)),
        Supervisor(SIM_NOMINAL_MODEL, 140.0),
        LoopConfig(t_set_c=140.0),
    )
    loop.listener = _Steps(lambda rec: None)
    assert loop.run().status == "completed" and loop._watchdog is None
