"""A MOSFET stuck on (the simulated rig's ``mosfet_stuck``): the loop's UncommandedHeat rule ends the run whatever
wire it is on, the board cuts the supply, and the true peak stays bounded; without the fault the run completes."""

import pytest

from smatui.control.generators import make_generator
from smatui.control.heat_watch import CUT_SUPPLY
from smatui.control.loop import ControlLoop, LoopConfig
from smatui.control.supervisor import Supervisor
from smatui.core.clock import VirtualClock
from smatui.core.status import RunStatus
from smatui.rig.base import ChannelStatus, RigStatus
from smatui.rig.sim import SIM_NOMINAL_MODEL, Fault, SimulatedRig

T_SET = 140.0


class PeakRig(SimulatedRig):
    """Keeps every wire's true peak temperature as the loop reads."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.peaks = [-1e9] * len(self.wires)

    def read_sample(self):
        s = super().read_sample()
        self.peaks = [max(p, w.state.temp_c) for p, w in zip(self.peaks, self.wires)]
        return s


def _run(faults=(), cycles=2):
    clock = VirtualClock()
    rig = PeakRig(clock, seed=3, faults=faults)
    loop = ControlLoop(
        rig,
        clock,
        make_generator("C2", T_SET, cycles),
        Supervisor(SIM_NOMINAL_MODEL, T_SET),
        LoopConfig(t_set_c=T_SET, force_required=False),
    )
    return rig, clock, loop.run()


def _watch_on(rig, clock, seconds):
    for _ in range(int(seconds / 0.2)):
        clock.sleep_until(clock.now() + 0.2)
        sample = rig.read_sample()
    return sample


@pytest.mark.parametrize(("channel", "at_s"), [(2, 20.0), (0, 70.0)], ids=["other wire", "run's wire cooling"])
def test_a_stuck_mosfet_ends_the_run_as_uncommanded_heat_and_the_board_cuts_the_supply(channel, at_s):
    rig, clock, res = _run([Fault("mosfet_stuck", channel=channel, at_s=at_s)])
    assert res.status == RunStatus.FAULT
    t_fault, kind, message = next(e for e in res.events if e[1] not in ("start",))
    assert kind == "uncommanded_heat", res.events
    assert f"wire {channel + 1} heating with duty 0" in message and CUT_SUPPLY in message
    assert at_s < t_fault < at_s + 3.0  # within a few seconds of the fault
    sample = _watch_on(rig, clock, 10.0)  # the board latches and cuts the supply on its own
    assert sample.channel_status[channel] & ChannelStatus.UNCOMMANDED_HEAT
    assert sample.status & RigStatus.SUPPLY_OFF
    assert rig.applied_duties == (0.0,) * 4  # every heater off, the stuck one through the supply
    assert rig.peaks[channel] < 200.0, rig.peaks  # the true peak stays far from the firmware's 250 degC


def test_without_the_fault_the_run_completes():
    rig, _, res = _run()
    assert res.status == RunStatus.COMPLETED, res.reason
    assert all(kind != "uncommanded_heat" for _, kind, _ in res.events)


def test_the_board_releases_its_latch_only_on_the_acknowledgement_of_a_cooled_wire():
    clock = VirtualClock()
    rig = SimulatedRig(clock, faults=[Fault("mosfet_stuck", channel=1, at_s=6.0, duration_s=4.0)])
    sample = _watch_on(rig, clock, 12.0)
    assert sample.status & RigStatus.SUPPLY_OFF
    rig.clear_faults(release_temperature_latches=True)  # still hot: kept
    assert rig.read_sample().status & RigStatus.SUPPLY_OFF
    _watch_on(rig, clock, 120.0)
    rig.clear_faults()  # no acknowledgement: kept
    assert rig.read_sample().status & RigStatus.SUPPLY_OFF
    rig.clear_faults(release_temperature_latches=True)
    sample = rig.read_sample()
    assert not sample.status & RigStatus.SUPPLY_OFF and not sample.channel_status[1]
