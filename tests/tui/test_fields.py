"""tui.fields: a number field is one parameter of core.limits; typed text is ASCII digits only, never a traceback."""

from __future__ import annotations

import pytest

from smatui.control.generators import RandomPWMParams
from smatui.core.limits import LIMITS
from smatui.tui.fields import FieldError, hint, initial, number, read, whole_number
from smatui.tui.settings import TuiSettings


@pytest.mark.parametrize("typed", ["²", "٣", "١٠٠", "１", "2²"])
def test_a_non_ascii_number_is_one_clear_line(typed):
    for call in (lambda: whole_number(typed, "Cycles"), lambda: number(typed, "T_SET", "140")):
        with pytest.raises(FieldError, match="digits 0-9") as err:
            call()
        assert "\n" not in str(err.value)
    with pytest.raises(FieldError, match="digits 0-9"):
        read("cycles", typed, "Cycles")


def test_read_checks_the_kind_then_the_range():
    assert read("cycles", " 25 ", "Cycles") == 25
    assert read("t_set_c", "140.5", "T_SET") == 140.5
    with pytest.raises(FieldError, match="Cycles must be a whole number, e.g. 100"):
        read("cycles", "1e2", "Cycles")
    with pytest.raises(FieldError, match="Cycles 0 is out of range: use 1 to 100000"):
        read("cycles", "0", "Cycles")
    with pytest.raises(FieldError, match="T_SET 30 degC is out of range"):
        read("t_set_c", "30", "T_SET")
    with pytest.raises(FieldError, match="Channel must be a whole number, e.g. 0"):
        read("channel", "0.5", "Channel")


def test_initial_and_hint_come_from_the_table():
    assert initial("channel") == "0" and initial("gamma") == "0.15" and initial("tag_size_mm") == ""
    assert hint("seed") == "random seed (0 to 4294967295)"


def test_the_forms_defaults_are_the_tables():
    s = TuiSettings()
    assert s.default_t_set_c == LIMITS["t_set_c"].default and s.default_cycles == LIMITS["cycles"].default
    assert s.calibration_minutes == LIMITS["minutes"].default and s.lift_cycles == LIMITS["lift_cycles"].default
    # The calibration generator keeps its own defaults (compiled hot path): they must agree with the table's.
    pwm = RandomPWMParams()
    assert pwm.temp_limit_c == LIMITS["temp_limit_c"].default and pwm.duty_max == LIMITS["duty_max"].default


async def test_the_fatigue_form_says_so_for_a_non_ascii_digit(tmp_path):
    from smatui.tui.app import SmaApp

    from .conftest import RigBox, make_settings, register, text

    register(tmp_path)
    app = SmaApp(make_settings(tmp_path, RigBox()))
    async with app.run_test(size=(120, 50)) as pilot:
        app.open_step("fatigue", "B01")
        await pilot.pause()
        screen = app.screen
        screen.query_one("#cycles").value = "٣"  # int("٣") is 3: refused all the same
        await pilot.pause()
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert "Cycles must be written with the digits 0-9" in text(screen.query_one("#setup-error"))
        assert screen.phase == "setup" and not screen.running
