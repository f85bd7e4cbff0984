"""The set-up forms as a technician types into them (issue 13.2-13.4)."""

from __future__ import annotations

import pytest

from smatui.tui.app import SmaApp
from smatui.tui.fields import FieldError, whole_number
from smatui.tui.screens.calibration import CalibrationScreen
from smatui.tui.screens.fatigue import FatigueScreen
from smatui.tui.screens.lift import LiftScreen

from .conftest import RigBox, make_settings, register, text


async def test_fatigue_form_focuses_t_set_and_refuses_a_fractional_cycle_count(tmp_path):
    register(tmp_path)
    app = SmaApp(make_settings(tmp_path, RigBox()))
    async with app.run_test(size=(120, 50)) as pilot:
        app.open_step("fatigue", "B01")
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, FatigueScreen)
        assert app.focused is screen.query_one("#t-set")
        cycles = screen.query_one("#cycles")
        cycles.focus()
        cycles.value = ""
        await pilot.press("2", ".", "5")
        await pilot.pause()
        assert cycles.value == "2.5"  # kept as typed, not turned into 25
        assert "Cycles must be a whole number" in text(screen.query_one("#setup-error"))
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert screen.phase == "setup" and not screen.running


async def test_calibration_form_focuses_minutes_and_refuses_a_fractional_channel(tmp_path):
    register(tmp_path)
    app = SmaApp(make_settings(tmp_path, RigBox()))
    async with app.run_test(size=(120, 50)) as pilot:
        app.open_step("calibrate", "B01")
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, CalibrationScreen)
        assert app.focused is screen.query_one("#minutes")
        screen.query_one("#channel").value = "0.5"
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert screen.phase == "setup"
        assert "Channel must be a whole number" in text(screen.query_one("#cal-status"))


async def test_lift_shows_its_fixed_values_instead_of_dead_fields(tmp_path):
    register(tmp_path)
    app = SmaApp(make_settings(tmp_path, RigBox(), lift_cycles=50))
    async with app.run_test(size=(120, 50)) as pilot:
        app.open_step("lift", "B01")
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, LiftScreen)
        assert not screen.query("#t-set") and not screen.query("#cycles")
        fixed = text(screen.query_one("#lift-fixed"))
        assert "T_SET 140 degC" in fixed and "50 cycles" in fixed
        assert screen.read_spec().cycles == 50 and screen.read_spec().t_set_c == 140.0


@pytest.mark.parametrize("typed", ["2.5", "", "1e2", "ten", "3 4"])
def test_whole_number_refuses_what_is_not_one(typed):
    with pytest.raises(FieldError, match="whole number"):
        whole_number(typed, "Cycles")


def test_whole_number_reads_whole_numbers():
    assert whole_number(" 25 ", "Cycles") == 25


async def test_register_error_is_on_screen_at_80x24(tmp_path):
    app = SmaApp(make_settings(tmp_path, RigBox()))
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("n")
        await pilot.pause()
        await pilot.press("ctrl+s")
        await pilot.pause()
        error = app.screen.query_one("#form-error")
        assert "Cannot save" in text(error)
        footer = app.screen.query_one("Footer")
        assert error.region.height >= 1 and error.region.bottom <= footer.region.y  # visible, not under the footer
        assert all(field.compact for field in app.screen.query("Input"))  # one line per field at 24 rows
