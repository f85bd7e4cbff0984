"""The run panel: time left from the cycles run, on hold while paused, gone once finished (issue 13.7);
live values on the form screens (13.9); the warning before a trial on a used bundle (13.10)."""

from __future__ import annotations

from pathlib import Path

from smatui.control.loop import CycleSummary, StepRecord
from smatui.procedures.fatigue import TrialSpec
from smatui.store.bundles import BundleRegistry
from smatui.tui.app import SmaApp
from smatui.tui.messages import CycleDone
from smatui.tui.screens.dialogs import ConfirmDialog
from smatui.tui.screens.fatigue import FatigueScreen
from smatui.tui.widgets.rig_bar import RigBar

from .conftest import RigBox, make_settings, register, text


def step(t_s: float, temp_c: float = 80.0, cycle: int = 3) -> StepRecord:
    return StepRecord(t_s, (temp_c, 24.0, 24.0, 24.0), 0.5, 0.0, 0.0, False, cycle, 3, 0.0, (0, 0, 0, 0), 0, 0)


async def test_time_left_comes_from_the_cycles_run_and_holds_while_paused(tmp_path):
    register(tmp_path)
    app = SmaApp(make_settings(tmp_path, RigBox()))
    async with app.run_test(size=(120, 50)) as pilot:
        app.open_step("fatigue", "B01")
        await pilot.pause()
        s = app.screen
        s.show_running(TrialSpec("C1", 140.0, 10, "B01"), Path("sessions/x.h5"), 90.0)  # the plan: 90 s a cycle
        for v in (1, 2):
            s.on_cycle_done(CycleDone(CycleSummary(v, 60.0 * (v - 1), 60.0 * v, 141.0, 1.2, 0, 0, 0, 300, 0.3)))
        s.show_records([step(130.0)])
        await pilot.pause()
        status = text(s.query_one("#run-status"))
        assert "time left about 7:50" in status  # 8 cycles x 60 s - 10 s into cycle 3, not from the 90 s plan
        s.paused = True
        s.show_state()
        s.show_records([step(700.0)])  # ten minutes paused
        await pilot.pause()
        status = text(s.query_one("#run-status"))
        assert "time left about 8:00" in status and "on hold while paused" in status
        assert s.panel.has_class("-paused")
        s.panel.finish("aborted", "Run aborted: by operator; 2 cycles done, heaters off.")
        await pilot.pause()
        status = text(s.query_one("#run-status"))
        assert "time left" not in status and "Run aborted" in status and "2 of 10 cycles" in status
        assert s.panel.has_class("-aborted") and not s.panel.has_class("-paused")


async def test_form_checklist_and_calibration_screens_show_the_rig_bar(tmp_path):
    register(tmp_path)
    app = SmaApp(make_settings(tmp_path, RigBox()))
    async with app.run_test(size=(120, 50)) as pilot:
        for step_name in ("fatigue", "checklist", "calibrate", "lift"):
            app.open_step(step_name, "B01")
            await pilot.pause()
            bar = app.screen.query_one(RigBar)
            shown = text(bar)
            assert "ch0" in shown and "degC" in shown and "heaters off" in shown, (step_name, shown)
            await pilot.press("escape")
            await pilot.pause()


async def test_a_trial_on_a_used_bundle_warns_and_asks_first(tmp_path):
    register(tmp_path)
    reg = BundleRegistry(tmp_path / "sessions")
    rec = reg.get("B01")
    rec.state, rec.cycles_done = "lifted", 50
    reg.save(rec)
    app = SmaApp(make_settings(tmp_path, RigBox()))
    async with app.run_test(size=(120, 50)) as pilot:
        app.open_step("fatigue", "B01")
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, FatigueScreen)
        line = screen.query_one("#bundle-line")
        assert "already run 50 cycles" in text(line) and "fresh bundle" in text(line) and line.has_class("-warning")
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert isinstance(app.screen, ConfirmDialog) and "Run it anyway?" in text(app.screen.query_one("#question"))
        await pilot.press("n")
        await pilot.pause()
        assert app.screen is screen and screen.phase == "setup" and not screen.running
