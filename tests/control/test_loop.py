"""Every way out of a run leaves every heater off; host-side protection ends runs as faults."""

import math

import pytest

from smatui.control.generators import C1Generator, C1Params, C2Generator, C2Params
from smatui.control.listener import RunListener
from smatui.control.loop import ControlLoop, LoopConfig
from smatui.control.supervisor import Supervisor
from smatui.core.clock import ScaledClock, VirtualClock
from smatui.core.model import ThermalModel
from smatui.rig.sim import SIM_NOMINAL_MODEL, Fault, SimulatedRig
from smatui.store.session import SessionWriter, read_session


class Spy:
    """Wraps a rig: counts all_off calls and can raise from set_duties after N commands."""

    def __init__(self, rig, raise_after=None, exc=RuntimeError("driver crashed")):
        self.rig, self.raise_after, self.exc = rig, raise_after, exc
        self.commands = 0
        self.all_off_calls = 0

    @property
    def info(self):
        return self.rig.info

    def read_sample(self):
        return self.rig.read_sample()

    def set_duties(self, duties):
        self.commands += 1
        if self.raise_after is not None and self.commands > self.raise_after:
            raise self.exc
        self.rig.set_duties(duties)

    def all_off(self):
        self.all_off_calls += 1
        self.rig.all_off()

    def close(self):
        self.rig.close()


def short_c2(cycles=2):
    return C2Generator(140.0, cycles, C2Params(heat_s=10.0, cool_s=10.0))


class StepListener(RunListener):
    def __init__(self, on_step):
        self.step = on_step

    def on_step(self, record):
        self.step(record)


def make_loop(rig, clock, gen=None, t_set=140.0, writer=None, on_step=None, keep_lateness=False, listener=None):
    gen = gen or short_c2()
    listener = listener or (StepListener(on_step) if on_step else None)
    return ControlLoop(
        rig,
        clock,
        gen,
        Supervisor(SIM_NOMINAL_MODEL, t_set),
        LoopConfig(t_set_c=t_set, keep_lateness=keep_lateness),
        writer=writer,
        listener=listener,
    )


def heating_duties(rig):
    return [d for d in rig.applied_duties if d > 0]


def test_completion_turns_heaters_off_and_records_cycles():
    clock = VirtualClock()
    rig = SimulatedRig(clock)
    loop = make_loop(rig, clock)
    res = loop.run()
    assert res.status == "completed" and res.cycles_completed == 2
    assert rig.applied_duties == (0.0,) * 4
    kinds = [e[1] for e in res.events]
    assert kinds[0] == "start" and kinds[-2:] == ["heaters_off", "end"]
    assert [c.cycle for c in res.cycles] == [1, 2]
    assert all(c.f_max_n > 0.5 for c in res.cycles)


def test_abort_during_heating_leaves_duty_zero():
    clock = VirtualClock()
    rig = SimulatedRig(clock)
    seen = []

    def on_step(rec):
        seen.append(rec.u)
        if len(seen) == 20:  # 4 s into heating
            assert heating_duties(rig)
            loop.request_stop("operator pressed abort")

    loop = make_loop(rig, clock, on_step=on_step)
    res = loop.run()
    assert res.status == "aborted" and "abort" in res.reason
    assert rig.applied_duties == (0.0,) * 4
    assert len(seen) == 20


def test_exception_in_the_driver_turns_heaters_off_and_propagates():
    clock = VirtualClock()
    spy = Spy(SimulatedRig(clock), raise_after=30)
    loop = make_loop(spy, clock)
    with pytest.raises(RuntimeError, match="driver crashed"):
        loop.run()
    assert spy.all_off_calls >= 1
    assert spy.rig.applied_duties == (0.0,) * 4
    assert loop.result.status == "fault"


def test_keyboard_interrupt_turns_heaters_off(tmp_path):
    clock = VirtualClock()
    rig = SimulatedRig(clock)
    writer = SessionWriter(tmp_path / "s.h5", n_channels=4, metadata={"protocol": "fatigue"})

    def on_step(rec):
        if rec.t_s > 3:
            raise KeyboardInterrupt

    loop = make_loop(rig, clock, writer=writer, on_step=on_step)
    with pytest.raises(KeyboardInterrupt):
        loop.run()
    assert rig.applied_duties == (0.0,) * 4
    s = read_session(tmp_path / "s.h5")
    assert s.status == "aborted"
    assert [e["kind"] for e in s.events][-2:] == ["heaters_off", "end"]


@pytest.mark.parametrize(
    "fault,event",
    [
        (Fault("open_tc", 0, at_s=5.0), "sensor_fault"),
        (Fault("stuck", 0, at_s=2.0), "sensor_stuck"),
        (Fault("force_saturation", 0, at_s=3.0), "force_fault"),
        (Fault("lost_link", 0, at_s=4.0), "lost_link"),
    ],
)
def test_faults_end_the_run_with_heaters_off(fault, event):
    clock = VirtualClock()
    rig = SimulatedRig(clock, faults=[fault])
    loop = make_loop(rig, clock, gen=C2Generator(140.0, 3, C2Params(heat_s=30.0, cool_s=10.0)))
    res = loop.run()
    assert res.status == "fault"
    assert event in [e[1] for e in res.events]
    assert rig.applied_duties == (0.0,) * 4
    assert res.duration_s < 30.0


def test_a_badly_wrong_model_is_caught_by_the_overtemperature_guard():
    clock = VirtualClock()
    rig = SimulatedRig(clock)
    # Thinks the wire sheds heat toward -2000 degC: the supervisor never limits, the wire runs away.
    wrong = ThermalModel.from_continuous(-2000.0, -0.08, 2.0)
    gen = C2Generator(120.0, 1, C2Params(heat_s=40.0, cool_s=5.0))
    loop = ControlLoop(rig, clock, gen, Supervisor(wrong, 120.0), LoopConfig(t_set_c=120.0, overtemp_margin_c=15.0))
    res = loop.run()
    assert res.status == "fault" and "overtemp" in [e[1] for e in res.events]
    assert rig.applied_duties == (0.0,) * 4
    assert res.max_temp_c < 120.0 + 15.0 + 10.0


def test_setpoint_never_reached_ends_with_a_timeout_event():
    clock = VirtualClock()
    rig = SimulatedRig(clock)
    gen = C1Generator(240.0, 3, C1Params(duty=0.1, heat_timeout_s=30.0))  # duty 0.1 cannot reach 240
    loop = make_loop(rig, clock, gen=gen, t_set=240.0)
    res = loop.run()
    assert res.status == "fault" and "heat_timeout" in res.reason
    assert "heat_timeout" in [e[1] for e in res.events]
    assert rig.applied_duties == (0.0,) * 4


def test_pause_waits_for_the_end_of_the_cycle_with_heaters_off():
    clock = VirtualClock()
    rig = SimulatedRig(clock)
    state = {"paused_steps": 0}

    def on_step(rec):
        if rec.t_s == pytest.approx(2.0):
            loop.request_pause()
        if loop.paused:
            state["paused_steps"] += 1
            assert rec.u == 0.0
            if state["paused_steps"] == 50:
                loop.resume()

    loop = make_loop(rig, clock, gen=short_c2(3), on_step=on_step)
    res = loop.run()
    assert res.status == "completed" and res.cycles_completed == 3
    kinds = [e[1] for e in res.events]
    assert kinds.count("paused") == 1 and kinds.count("resumed") == 1
    paused_at = next(e[0] for e in res.events if e[1] == "paused")
    assert paused_at == pytest.approx(20.0, abs=0.3)  # end of cycle 1, not at the request
    assert state["paused_steps"] >= 50


def test_real_time_clock_keeps_absolute_deadlines():
    clock = ScaledClock(20.0)  # 20x real time keeps the test short
    rig = SimulatedRig(clock)
    gen = C2Generator(140.0, 1, C2Params(heat_s=2.0, cool_s=2.0))
    loop = make_loop(rig, clock, gen=gen, keep_lateness=True)
    res = loop.run()
    assert res.status == "completed"
    assert len(res.lateness_s) == 21
    assert all(lat >= 0 for lat in res.lateness_s)
    # Deadlines are absolute: the run takes exactly its planned rig time, whatever the lateness.
    assert res.duration_s == pytest.approx(4.2, abs=0.2)


def test_channel_that_does_not_exist_is_refused():
    clock = VirtualClock()
    with pytest.raises(Exception, match="channel 7"):
        ControlLoop(SimulatedRig(clock), clock, short_c2(), None, LoopConfig(channel=7))


def test_100_cycle_c2_trial_at_140_stays_within_3_degrees(tmp_path):
    from smatui.procedures.fatigue import TrialSpec, run_trial

    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=0)
    res, path = run_trial(TrialSpec("C2", 140.0, 100, "B01"), rig, clock, rig.nominal_model(), tmp_path / "t.h5")
    assert res.status == "completed" and res.cycles_completed == 100
    assert res.max_temp_c <= 143.0
    s = read_session(path)
    assert len(s.samples) == res.samples == 100 * 550 + 1
    assert len(s.cycles) == 100
    f = s.cycles["f_max_n"]
    assert math.isfinite(f).all() if hasattr(math.isfinite(1.0), "all") else all(math.isfinite(x) for x in f)
    assert f[:5].mean() > f[-5:].mean()  # functional fatigue


class Flagging(Spy):
    """Adds status bits to samples from rig time ``at_s`` on, as the serial backend reports the board's state."""

    def __init__(self, rig, at_s, status=0, channel_bits=0):
        super().__init__(rig)
        self.at_s, self.status, self.channel_bits = at_s, status, channel_bits

    def read_sample(self):
        import dataclasses

        s = self.rig.read_sample()
        if s.t_s < self.at_s:
            return s
        flags = (s.channel_status[0] | self.channel_bits,) + s.channel_status[1:]
        return dataclasses.replace(s, status=s.status | self.status, channel_status=flags)


@pytest.mark.parametrize(
    "status,channel_bits,event",
    [
        (0x04, 0, "watchdog"),  # RigStatus.WATCHDOG_TRIPPED
        (0x08, 0, "stale_data"),  # RigStatus.STALE for over a second
        (0, 0x10, "firmware_cutoff"),  # ChannelStatus.OVERTEMP_CUTOFF
        (0, 0x20, "firmware_cutoff"),  # ChannelStatus.HEATER_DISABLED
    ],
)
def test_the_boards_own_protection_ends_the_run(status, channel_bits, event):
    clock = VirtualClock()
    rig = Flagging(SimulatedRig(clock), at_s=5.0, status=status, channel_bits=channel_bits)
    res = make_loop(rig, clock).run()
    assert res.status == "fault" and event in [e[1] for e in res.events]
    assert rig.rig.applied_duties == (0.0,) * 4
    assert res.duration_s < 7.0


class EventListener(RunListener):
    def __init__(self):
        self.calls = []

    def on_loop(self, loop):
        self.calls.append(("loop", loop))

    def on_cycle(self, summary):
        self.calls.append(("cycle", summary.cycle))

    def on_event(self, t_s, kind, text, fault=None):
        self.calls.append(("event", kind, text, fault))

    def on_finish(self):
        self.calls.append(("finish",))


@pytest.mark.parametrize(
    "fault,kind,what,todo",
    [
        (Fault("open_tc", 0, at_s=5.0), "sensor_fault", "thermocouple on channel 0 reports", "check its connection"),
        (Fault("lost_link", 0, at_s=4.0), "lost_link", "simulated link lost", "check the USB cable, then reconnect"),
    ],
)
def test_the_listener_hears_a_fault_as_a_record_whose_text_is_the_session_event(tmp_path, fault, kind, what, todo):
    clock = VirtualClock()
    rig = SimulatedRig(clock, faults=[fault])
    writer = SessionWriter(tmp_path / "f.h5", n_channels=4, metadata={"protocol": "fatigue"})
    heard = EventListener()
    loop = make_loop(
        rig, clock, gen=C2Generator(140.0, 3, C2Params(heat_s=30.0, cool_s=10.0)), writer=writer, listener=heard
    )
    loop.run()
    faults = [c for c in heard.calls if c[0] == "event" and c[3] is not None]
    assert len(faults) == 1
    _, got_kind, text, record = faults[0]
    assert record.kind == got_kind == kind
    assert record.what.startswith(what) and record.todo.startswith(todo)
    stored = [e for e in read_session(tmp_path / "f.h5").events if e["kind"] == kind]
    assert [e["message"] for e in stored] == [text] == [record.text]
    # benign events carry no record; on_finish comes after heaters_off and before end
    names = [c[1] if c[0] == "event" else c[0] for c in heard.calls]
    assert names.index("heaters_off") < names.index("finish") < names.index("end")


def test_overtemp_fault_record_keeps_todays_text():
    clock = VirtualClock()
    rig = SimulatedRig(clock)
    wrong = ThermalModel.from_continuous(-2000.0, -0.08, 2.0)
    gen = C2Generator(120.0, 1, C2Params(heat_s=40.0, cool_s=5.0))
    heard = EventListener()
    ControlLoop(rig, clock, gen, Supervisor(wrong, 120.0), LoopConfig(t_set_c=120.0), listener=heard).run()
    (record,) = [c[3] for c in heard.calls if c[0] == "event" and c[3] is not None]
    assert record.todo == "check the model and the thermocouple bond"
    assert record.text.endswith(
        "degC, above the 135 degC limit: heaters off; check the model and the thermocouple bond"
    )
