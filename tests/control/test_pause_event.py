"""The session's pause event names the cycle that had just ended (issue 13.11)."""

import pytest

from smatui.control.generators import C2Generator, C2Params
from smatui.control.listener import RunListener
from smatui.control.loop import ControlLoop, LoopConfig
from smatui.control.supervisor import Supervisor
from smatui.core.clock import VirtualClock
from smatui.rig.sim import SIM_NOMINAL_MODEL, SimulatedRig


@pytest.mark.parametrize("request_at_s, after_cycle", [(2.0, 1), (22.0, 2)])
def test_paused_event_names_the_cycle_that_ended(request_at_s, after_cycle):
    clock = VirtualClock()
    rig = SimulatedRig(clock)

    class PauseOnce(RunListener):
        paused_steps = 0

        def on_step(self, rec):
            if rec.t_s == pytest.approx(request_at_s):
                loop.request_pause()
            if loop.paused:
                self.paused_steps += 1
                if self.paused_steps == 5:
                    loop.resume()

    gen = C2Generator(140.0, 3, C2Params(heat_s=10.0, cool_s=10.0))
    loop = ControlLoop(
        rig, clock, gen, Supervisor(SIM_NOMINAL_MODEL, 140.0), LoopConfig(t_set_c=140.0), listener=PauseOnce()
    )
    res = loop.run()
    paused = [msg for _, kind, msg in res.events if kind == "paused"]
    assert paused == [f"after cycle {after_cycle}"]
