"""F2 stops heating at once on every screen (asking afterwards); a summary is confirmed before heating; the real
rig's interlock refuses an unchecked bundle unless overridden in the TUI too."""

from __future__ import annotations

from smatui.core.phases import Phase
from smatui.store.session import read_session
from smatui.tui.app import SmaApp
from smatui.tui.screens.dialogs import ConfirmDialog, OverrideDialog
from smatui.tui.screens.fatigue import FatigueScreen

from .conftest import RigBox, make_settings, register, text, wait_for

OFF = (0.0, 0.0, 0.0, 0.0)


async def _setup(pilot, app, controller="C2", cycles="100"):
    app.open_step("fatigue", "B01")
    await pilot.pause()
    screen = app.screen
    assert isinstance(screen, FatigueScreen)
    screen.query_one("#controller").value = controller
    screen.query_one("#cycles").value = cycles
    await pilot.pause()
    return screen


async def test_f2_switches_the_heaters_off_at_once_then_asks_whether_to_resume(tmp_path):
    register(tmp_path)
    box = RigBox()
    app = SmaApp(make_settings(tmp_path, box, speed=1.0))
    async with app.run_test(size=(120, 50)) as pilot:
        screen = await _setup(pilot, app)
        await pilot.press("ctrl+s")
        await wait_for(
            pilot,
            lambda: (
                box.rig.applied_duties[0] > 0
                and screen.last_record is not None
                and screen.last_record.phase == Phase.HEAT
            ),
            what="heating",
        )
        await pilot.press("f2")
        assert box.rig.applied_duties == OFF  # at once: before any question, before the loop's next period
        await pilot.pause()
        assert isinstance(app.screen, ConfirmDialog) and "Every heater is off" in text(
            app.screen.query_one("#question")
        )
        await wait_for(pilot, lambda: screen.runner.loop.heat_held, what="hold")
        await pilot.pause(0.6)
        assert box.rig.applied_duties == OFF and screen.running  # the run waits, heaters off
        await pilot.press("y")  # resume: heating again, the interrupted cycle starts over
        await wait_for(pilot, lambda: box.rig.applied_duties[0] > 0, what="heating again")
        await pilot.press("f2")
        await pilot.pause()
        await pilot.press("n")  # end the run
        await wait_for(pilot, lambda: screen.phase == "finished", what="end", timeout_s=10)
        assert box.rig.applied_duties == OFF
        kinds = [e["kind"] for e in read_session(screen.session_path).events]
        assert "heat_held" in kinds and "heat_released" in kinds


async def test_f2_works_on_every_screen_even_with_nothing_running(tmp_path):
    register(tmp_path)
    app = SmaApp(make_settings(tmp_path, RigBox()))
    async with app.run_test(size=(120, 50)) as pilot:
        assert "HEAT OFF" in str(app.screen.active_bindings.get("f2").binding.description)
        await pilot.press("f2")
        await pilot.pause()
        assert not isinstance(app.screen, ConfirmDialog)  # nothing ran: nothing to ask


async def test_a_summary_of_what_will_heat_is_confirmed_before_heating(tmp_path):
    register(tmp_path)
    box = RigBox()
    app = SmaApp(make_settings(tmp_path, box, confirm_heating=True))
    async with app.run_test(size=(120, 50)) as pilot:
        screen = await _setup(pilot, app, cycles="3")
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert isinstance(app.screen, ConfirmDialog)
        question = text(app.screen.query_one("#question"))
        for words in ("Start heating?", "bundle B01", "generator C2", "T_SET 140 degC", "3 cycles", "model "):
            assert words in question, question
        assert screen.phase == "setup" and box.rig.applied_duties == OFF  # nothing heats before the answer
        await pilot.press("n")
        await pilot.pause()
        assert screen.phase == "setup" and not screen.running
        await pilot.press("ctrl+s")
        await pilot.pause()
        await pilot.press("y")
        await wait_for(pilot, lambda: screen.phase != "setup", what="run start")


async def test_the_real_rig_refuses_an_unchecked_bundle_unless_overridden(tmp_path, monkeypatch):
    import smatui.procedures.interlocks as interlocks

    monkeypatch.setattr(interlocks, "ENFORCING_RIGS", ("serial", "sim"))  # the simulated rig stands in for a board
    register(tmp_path)  # registered, never checked
    app = SmaApp(make_settings(tmp_path, RigBox()))
    async with app.run_test(size=(120, 50)) as pilot:
        screen = await _setup(pilot, app, cycles="1")
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert isinstance(app.screen, OverrideDialog) and "refused" in text(app.screen.query_one("#question"))
        await pilot.press("escape")
        await pilot.pause()
        assert screen.phase == "setup" and not screen.running
        await pilot.press("ctrl+s")
        await pilot.pause()
        for ch in "Ana: checked by hand":
            await pilot.press("space" if ch == " " else ch)
        await pilot.press("enter")
        await wait_for(pilot, lambda: screen.phase == "finished", what="run", timeout_s=60)
        stored = read_session(screen.session_path).meta("override")
        assert stored["who"] == "Ana" and stored["why"] == "checked by hand"
