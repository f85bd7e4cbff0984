"""A MOSFET stuck on, seen by the TUI at 80x24: the heater state as measured on the home screen and in RigBar
("wire 2 heating with duty 0"), the alarm banner on every screen (a dialog's included), one key to acknowledge,
and the board's latches released only once the wire is cool."""

from __future__ import annotations

from dataclasses import replace

from smatui.rig.base import RigStatus
from smatui.rig.sim import Fault, SimulatedRig
from smatui.tui.alarm import AlarmBanner
from smatui.tui.app import SmaApp
from smatui.tui.screens.dialogs import ConfirmDialog
from smatui.tui.widgets.rig_bar import RigBar

from .conftest import RigBox, make_settings, register, text, wait_for

STUCK = [Fault("mosfet_stuck", channel=1, at_s=1.0)]


def _settings(root, box):
    return replace(make_settings(root, box), rig_poll_hz=10)  # each reading 0.1 s of the rig's clock


def _banner(app) -> AlarmBanner:
    banners = app.screen.query(AlarmBanner)
    assert banners, f"no alarm banner on {type(app.screen).__name__}"
    banner = banners.first()
    assert banner.region.height >= 3 and banner.region.bottom <= 24  # visible at 80x24
    return banner


async def test_the_home_screen_shows_the_measured_heat_and_the_alarm_until_acknowledged_and_cool(tmp_path):
    box = RigBox(faults=list(STUCK))
    app = SmaApp(_settings(tmp_path, box))
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause()
        home = app.screen
        assert not app.screen.query(AlarmBanner)  # no alarm: nothing mounted
        for _ in range(60):  # 6 s of the rig, read 10 times a second
            home.poll_rig()
        await pilot.pause()
        assert "wire 2 heating with duty 0" in text(home.query_one("#rig-status"))
        assert "cut the heater supply now" in text(_banner(app))
        app.push_screen(ConfirmDialog("Quit?", "Quit", "Stay"))
        await pilot.pause(0.7)
        assert isinstance(app.screen, ConfirmDialog) and "cut the heater supply now" in text(_banner(app))
        await pilot.press("f3")  # acknowledged while hot: the banner stays, the latches too
        await pilot.pause()
        assert "acknowledged" in text(_banner(app)) and "still hot" in text(_banner(app))
        assert box.rig.read_sample().status & RigStatus.SUPPLY_OFF
        await pilot.press("escape")
        await pilot.pause()
        app.clock.advance(180.0)  # the supply was cut: the wire cools
        home.poll_rig()
        app.refresh_alarm()
        await pilot.pause()
        assert not app.heat_alarm.active and not app.screen.query(AlarmBanner)
        assert not box.rig.read_sample().status & RigStatus.SUPPLY_OFF  # released on the acknowledgement, cool


async def test_rig_bar_shows_the_heater_state_as_measured_next_to_the_commanded(tmp_path):
    register(tmp_path)
    box = RigBox(faults=list(STUCK))
    app = SmaApp(_settings(tmp_path, box))
    async with app.run_test(size=(80, 24)) as pilot:
        app.open_step("fatigue", "B01")
        await pilot.pause()
        bar = app.screen.query_one(RigBar)
        for _ in range(60):
            bar.poll()
        await pilot.pause()
        assert "wire 2 heating with duty 0 (commanded: heaters off)" in text(bar)
        assert bar.has_class("-error") and "cut the heater supply now" in text(_banner(app))


async def test_no_alarm_without_the_fault(tmp_path):
    register(tmp_path)
    app = SmaApp(_settings(tmp_path, RigBox(SimulatedRig)))
    async with app.run_test(size=(80, 24)) as pilot:
        app.open_step("fatigue", "B01")
        await pilot.pause()
        bar = app.screen.query_one(RigBar)
        for _ in range(80):
            bar.poll()
        await pilot.pause()
        assert "heaters off" in text(bar) and not app.heat_alarm.active and not app.screen.query(AlarmBanner)


async def test_a_run_that_ends_with_uncommanded_heat_raises_the_banner(tmp_path):
    register(tmp_path)
    box = RigBox(faults=[Fault("mosfet_stuck", channel=2, at_s=20.0)])
    app = SmaApp(make_settings(tmp_path, box))
    async with app.run_test(size=(80, 24)) as pilot:
        app.open_step("fatigue", "B01")
        await pilot.pause()
        screen = app.screen
        screen.query_one("#controller").value = "C2"
        screen.query_one("#cycles").value = "2"
        await pilot.pause()
        await pilot.press("ctrl+s")
        # The banner goes on whichever screen is active, a fault dialog that the run's end pushes included (the app
        # re-checks every 0.5 s, so a dialog pushed just after the alarm gets it then).
        await wait_for(pilot, lambda: app.heat_alarm.active and bool(app.screen.query(AlarmBanner)), what="the alarm")
        assert "wire 3 heating with duty 0" in text(_banner(app))
