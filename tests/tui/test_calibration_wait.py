"""The calibration screen waits for a warm wire to cool before it starts, and states the peak it reached (13.5)."""

from __future__ import annotations

from smatui.procedures.calibration import room_temperature_c
from smatui.store.session import read_session
from smatui.tui.app import SmaApp
from smatui.tui.screens.calibration import CalibrationScreen

from .conftest import RigBox, make_settings, register, text, wait_for


async def test_a_warm_wire_is_left_to_cool_then_calibrated(tmp_path):
    register(tmp_path)
    box = RigBox()
    app = SmaApp(make_settings(tmp_path, box))
    async with app.run_test(size=(120, 50)) as pilot:
        rig, clock = box.rig, app.clock
        for _ in range(100):  # a run just ended on ch0: the wire is hot
            clock.sleep_until(clock.now() + 0.2)
            rig.read_sample()
            rig.set_duties([0.5, 0.0, 0.0, 0.0])
        rig.all_off()
        warm = rig.read_sample().temps_c
        assert warm[0] > room_temperature_c(warm, 0) + 20
        app.open_step("calibrate", "B01")
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, CalibrationScreen)
        waits = []
        screen.show_records([rig.read_sample()])  # what the screen shows for a reading taken while waiting
        waits.append(text(screen.query_one("#cal-status")))
        assert "Waiting for the wire to cool" in waits[0] and "room 24" in waits[0]
        await pilot.press("ctrl+s")
        await wait_for(pilot, lambda: screen.phase != "running", timeout_s=60, what="calibration")
        assert screen.phase == "fitted", text(screen.query_one("#cal-status"))
        first = read_session(screen.session_path).samples["temp_c"][0]
        assert first[0] <= room_temperature_c(first, 0) + 3.0  # it started near room temperature
        assert "peak" in text(screen.query_one("#cal-result"))
