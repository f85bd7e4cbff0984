"""A sped-up simulated run in the TUI survives host stalls, and faults are worded for the rig in use (issue 13.1)."""

from __future__ import annotations

import time

from smatui.core.clock import PacedClock
from smatui.core.faults import FaultRecord
from smatui.rig.sim import SimulatedRig
from smatui.tui.app import SmaApp
from smatui.tui.faults import word_fault
from smatui.tui.screens.fatigue import FatigueScreen

from .conftest import make_settings, register, text, wait_for


class StallingRig(SimulatedRig):
    """The host stalls for 60 ms (a redraw, a garbage collection) in the middle of the heating."""

    reads = 0

    def read_sample(self):
        self.reads += 1
        if self.reads == 40:
            time.sleep(0.06)
        return super().read_sample()


async def test_a_200x_fatigue_run_completes_through_a_host_stall(tmp_path):
    register(tmp_path)
    box = {}

    def factory(clock):
        box["rig"] = StallingRig(clock=clock)
        return box["rig"]

    app = SmaApp(make_settings(tmp_path, factory, speed=200))
    assert isinstance(app.clock, PacedClock)
    async with app.run_test(size=(120, 50)) as pilot:
        app.open_step("fatigue", "B01")
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, FatigueScreen)
        screen.query_one("#cycles").value = "2"
        await pilot.pause()
        await pilot.press("ctrl+s")
        await wait_for(pilot, lambda: screen.phase == "finished", timeout_s=60, what="the 200x run")
        assert box["rig"].reads > 40
        status = text(screen.query_one("#run-status"))
        assert "Run completed: 2 cycles" in status, status
        assert screen.last_fault is None


def test_the_watchdog_is_worded_for_the_simulated_rig():
    fault = FaultRecord(
        "watchdog",
        "the board's link watchdog switched every heater off (commands arrived too late)",
        "check the USB link and host load",
    )
    title, what, todo = word_fault(fault.kind, fault.what, fault.todo, "sim")
    assert "simulated" in title and "USB" not in todo and "--speed" in todo
    assert what == fault.what
    title, what, todo = word_fault(fault.kind, fault.what, fault.todo, "serial")
    assert title == "The board's link watchdog tripped" and todo == "check the USB link and host load"
