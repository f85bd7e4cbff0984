"""A lost link shows on the home screen, which reconnects and resumes its live view."""

from __future__ import annotations

from smatui.rig.base import LinkLost
from smatui.rig.sim import SimulatedRig
from smatui.tui.app import SmaApp

from .conftest import make_settings, text, wait_for


class FlakyRig(SimulatedRig):
    lost = False
    reconnects = 0

    def read_sample(self):
        if self.lost:
            raise LinkLost("no telemetry for 1.0 s on /dev/ttyACM0")
        return super().read_sample()

    def reconnect(self):
        self.reconnects += 1
        self.lost = False


async def test_home_screen_reconnects_after_a_lost_link(tmp_path):
    rigs = []

    def factory(clock):
        rigs.append(FlakyRig(clock=clock))
        return rigs[-1]

    settings = make_settings(tmp_path, None)
    settings.rig_factory = factory
    settings.rig_poll_hz = 10.0
    app = SmaApp(settings)
    async with app.run_test(size=(120, 40)) as pilot:
        await pilot.pause()
        status = app.screen.query_one("#rig-status")
        assert "ch0" in text(status)
        rigs[0].lost = True
        await wait_for(pilot, lambda: rigs[0].reconnects == 1, timeout_s=10, what="reconnect")
        await wait_for(
            pilot, lambda: "ch0" in text(status) and "lost" not in text(status), timeout_s=10, what="live view back"
        )
