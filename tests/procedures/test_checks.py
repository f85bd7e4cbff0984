"""Hot-swap rig checks on the simulated rig: healthy bundle passes; each wiring fault fails with advice."""

from __future__ import annotations

from smatui.core.clock import VirtualClock
from smatui.procedures.checks import CheckParams, check_heat_pulse, check_load_cell, check_thermocouples, run_all_checks
from smatui.rig.base import RigInfo, Sample
from smatui.rig.sim import Fault, SimulatedRig


def rig(**kw):
    clock = VirtualClock()
    return SimulatedRig(clock=clock, **kw), clock


def test_healthy_bundle_passes_every_check_and_leaves_heaters_off():
    r, c = rig()
    results = run_all_checks(r, c, [0, 1, 2, 3])
    assert [x.step for x in results] == [
        "thermocouple ch0",
        "thermocouple ch1",
        "thermocouple ch2",
        "thermocouple ch3",
        "load cell",
        "heat pulse ch0",
        "heat pulse ch1",
        "heat pulse ch2",
        "heat pulse ch3",
    ]
    assert all(x.ok for x in results), [x.detail for x in results if not x.ok]
    pulse = results[5]
    assert pulse.data["rise_c"][0] > 10 and all(abs(v) < 2 for v in pulse.data["rise_c"][1:])
    assert "force peak" in pulse.detail and "peak_force_n" in pulse.data
    assert r.applied_duties == (0.0, 0.0, 0.0, 0.0)


def test_open_thermocouple_fails_its_channel_only():
    r, c = rig(faults=[Fault("open_tc", 2)])
    results = check_thermocouples(r, c, [0, 1, 2, 3])
    assert [x.ok for x in results] == [True, True, False, True]
    assert "open thermocouple" in results[2].detail
    assert "thermocouple ch2" in results[2].what_to_do


def test_swapped_heaters_fail_the_pulse_with_the_wire_that_warmed():
    r, c = rig(heater_map=[1, 0, 2, 3])
    res = check_heat_pulse(r, c, 0)
    assert not res.ok
    assert "warmed ch1 instead" in res.detail
    assert "different wires" in res.what_to_do
    assert r.applied_duties == (0.0, 0.0, 0.0, 0.0)
    # the untouched wires still pass
    assert check_heat_pulse(r, c, 2).ok


class OpenHeaterRig(SimulatedRig):
    """Channel 1's heater circuit is open: its duty never reaches the wire."""

    def set_duties(self, duties):
        d = list(duties)
        d[1] = 0.0
        super().set_duties(d)


def test_open_heater_fails_with_crimp_advice():
    c = VirtualClock()
    r = OpenHeaterRig(clock=c)
    res = check_heat_pulse(r, c, 1)
    assert not res.ok and "warmed only" in res.detail
    assert "crimps" in res.what_to_do


def test_pulse_stops_early_when_the_wire_gets_warm():
    r, c = rig()
    res = check_heat_pulse(r, c, 0, CheckParams(pulse_max_c=35.0))
    assert res.data["stopped_early"].endswith("degC reached")
    assert res.data["rise_c"][0] < 25  # far less than a full 3 s pulse (+34 degC)


def test_load_cell_saturation_fails():
    r, c = rig(faults=[Fault("force_saturation")])
    res = check_load_cell(r, c)
    assert not res.ok and "saturated" in res.detail and res.what_to_do


class FixedRig:
    """A rig whose readings are given: for offsets the simulator does not produce."""

    def __init__(self, temps, force=0.0, force_sd=0.0):
        self.temps, self.force, self.force_sd = temps, force, force_sd
        self.k = 0
        self.off_calls = 0
        self.info = RigInfo("fixed", len(temps))

    def read_sample(self):
        self.k += 1
        f = self.force + (self.force_sd if self.k % 2 else -self.force_sd)
        return Sample(self.k * 0.2, tuple(self.temps), f, (0,) * len(self.temps))

    def set_duties(self, d):
        pass

    def all_off(self):
        self.off_calls += 1

    def close(self):
        pass


def test_warm_wire_and_offset_load_cell_fail_with_advice():
    r = FixedRig([24.0, 55.0], force=0.4)
    c = VirtualClock()
    tc = check_thermocouples(r, c, [0, 1])
    assert tc[0].ok and not tc[1].ok and "not a room temperature" in tc[1].detail
    lc = check_load_cell(r, c)
    assert not lc.ok and "tare" in lc.what_to_do
    noisy = check_load_cell(FixedRig([24.0], force=0.0, force_sd=0.3), c)
    assert not noisy.ok and "wanders" in noisy.detail
    assert r.off_calls >= 4  # before and after each check


def test_stop_callback_ends_a_check_early():
    r, c = rig()
    calls = []
    res = check_thermocouples(r, c, [0], stop=lambda: len(calls) >= 3, on_sample=calls.append)
    assert len(calls) == 3 and res[0].step == "thermocouple ch0"


def test_run_all_checks_stops_at_first_failed_group():
    r, c = rig(faults=[Fault("open_tc", 0)])
    results = run_all_checks(r, c, [0, 1])
    assert [x.step for x in results] == ["thermocouple ch0", "thermocouple ch1"]
    rec = results[0].to_record("2025-01-01T00:00:00")
    assert rec["ok"] is False and rec["at"] == "2025-01-01T00:00:00" and rec["what_to_do"]


def test_one_load_cell_glitch_is_ignored_but_several_fail():
    class Glitchy(FixedRig):
        def __init__(self, glitches):
            super().__init__([24.0], force=0.0, force_sd=0.005)
            self.glitches = glitches

        def read_sample(self):
            import dataclasses

            s = super().read_sample()
            return dataclasses.replace(s, force_n=s.force_n + 1.5) if self.k in self.glitches else s

    c = VirtualClock()
    one = check_load_cell(Glitchy({5}), c)
    assert one.ok and "1 glitch ignored" in one.detail
    many = check_load_cell(Glitchy({3, 7, 11}), c)
    assert not many.ok and "glitches" in many.detail and "cable" in many.what_to_do


def test_a_thermocouple_off_level_with_the_others_fails():
    # 27.5 degC against 24.0 on the others: steady and a room temperature, but not the room's (issue 13.6).
    r = FixedRig([24.0, 27.5, 24.0, 24.1])
    res = check_thermocouples(r, VirtualClock(), [0, 1, 2, 3])
    assert [x.ok for x in res] == [True, False, True, True]
    assert "+3.5 degC from the others" in res[1].detail and "polarity" in res[1].what_to_do
    assert res[1].data["reference_c"] == 24.0


def test_a_wire_still_cooling_after_a_run_is_told_to_wait():
    r, c = rig()
    for k in range(100):  # 20 s of heating, commands every period as the loop sends them
        c.sleep_until(0.2 * k)
        r.read_sample()
        r.set_duties([0.5, 0.0, 0.0, 0.0])
    r.all_off()
    c.sleep_until(60.0)  # 40 s later the wire is cooling, not yet at room temperature
    res = check_thermocouples(r, c, [0, 1])
    assert not res[0].ok and res[1].ok
    assert res[0].detail.startswith("still cooling") and "wait" in res[0].what_to_do
    assert "bond" not in res[0].what_to_do
