"""Pilot test of the whole flow on the simulated rig at full speed, checking screens and what was saved."""

from __future__ import annotations

from smatui.store.bundles import BundleRegistry
from smatui.store.session import read_session
from smatui.tui.app import SmaApp
from smatui.tui.screens.calibration import CalibrationScreen
from smatui.tui.screens.checklist import ChecklistScreen
from smatui.tui.screens.fatigue import FatigueScreen
from smatui.tui.screens.home import HomeScreen
from smatui.tui.screens.register import RegisterScreen
from smatui.tui.screens.report import ReportScreen

from .conftest import RigBox, make_settings, text, wait_for


async def test_register_check_calibrate_fatigue_report(tmp_path):
    box = RigBox()
    app = SmaApp(make_settings(tmp_path, box))
    async with app.run_test(size=(120, 50)) as pilot:
        await pilot.pause()
        assert isinstance(app.screen, HomeScreen)
        assert "press n to register" in text(app.screen.query_one("#next-step")).lower()
        assert "sim" in text(app.screen.query_one("#rig-status"))

        # --- register: a validation error first, then a good form
        await pilot.press("n")
        await pilot.pause()
        assert isinstance(app.screen, RegisterScreen)
        await pilot.press(*"B 1")  # a space is not allowed in an id
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert "not a plain name" in text(app.screen.query_one("#form-error"))
        app.screen.query_one("#bundle-id").value = "B01"
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert "operator" in text(app.screen.query_one("#form-error"))
        app.screen.query_one("#operator").value = "JD"
        app.screen.query_one("#thermocouples").value = "TC-A, TC-B"
        await pilot.press("ctrl+s")
        await pilot.pause()

        # --- checklist: manual steps, then the three rig checks
        assert isinstance(app.screen, ChecklistScreen)
        reg = BundleRegistry(tmp_path / "sessions")
        assert reg.get("B01").thermocouples == ["TC-A", "TC-B"]
        for _ in range(7):
            await pilot.press("enter")
        assert "(rig check)" in text(app.screen.query_one("#current"))
        for _ in range(3):
            await pilot.press("enter")
            await wait_for(pilot, lambda: not app.screen.running, what="rig check")
        results = text(app.screen.query_one("#results"))
        assert results.count("pass") == 2 + 1 + 2 and "FAIL" not in results
        assert "heat pulse ch1" in results and "force peak" in results
        assert "All steps passed" in text(app.screen.query_one("#current"))
        rec = reg.get("B01")
        assert rec.state == "checked"
        assert len(rec.checks) == 7 + 2 + 1 + 2 and all(c["ok"] for c in rec.checks)

        # --- calibration (3 simulated minutes)
        await pilot.press("k")
        await pilot.pause()
        assert isinstance(app.screen, CalibrationScreen)
        await pilot.press("ctrl+s")
        await wait_for(pilot, lambda: app.screen.phase != "running", what="calibration")
        assert app.screen.phase == "fitted", text(app.screen.query_one("#cal-status"))
        shown = text(app.screen.query_one("#cal-result"))
        assert "T_amb" in shown and "alpha1" in shown and "free-run error" in shown
        await pilot.press("a")
        await pilot.pause()
        rec = reg.get("B01")
        assert rec.state == "calibrated" and rec.model["a1"] == app.screen.fit.to_json()["a1"]
        cal_session = rec.model["session"]
        assert read_session(cal_session).status == "completed"

        # --- fatigue run, 3 cycles, using the accepted model
        await pilot.press("f")
        await pilot.pause()
        assert isinstance(app.screen, FatigueScreen)
        assert "accepted calibration" in text(app.screen.query_one("#model-line"))
        app.screen.query_one("#t-set").value = "400"
        await pilot.pause()
        assert "above the hard limit" in text(app.screen.query_one("#setup-error"))
        app.screen.query_one("#t-set").value = "140"
        app.screen.query_one("#cycles").value = "3"
        await pilot.pause()
        assert "Expected duration" in text(app.screen.query_one("#estimate"))
        await pilot.press("ctrl+s")
        await wait_for(pilot, lambda: app.screen.phase == "finished", what="fatigue run")
        status = text(app.screen.query_one("#run-status"))
        assert "Run completed: 3 cycles" in status and "duties 0, 0, 0, 0" in status
        assert app.screen.query_one("#cycle-table").row_count == 3
        assert "needs 8 cycles" in text(app.screen.query_one("#fit"))
        session_path = app.screen.session_path
        s = read_session(session_path)
        assert s.status == "completed" and len(s.cycles) == 3
        assert s.meta("model_source") == "bundle:B01"
        rec = reg.get("B01")
        assert rec.state == "fatigued" and rec.cycles_done == 3 and rec.highest_t_set_c == 140
        assert str(session_path) in rec.sessions and cal_session in rec.sessions

        # --- report over the session, then export
        await pilot.press("r")
        await pilot.pause()
        assert isinstance(app.screen, ReportScreen)
        await pilot.press("ctrl+r")
        await wait_for(pilot, lambda: app.screen.report is not None, what="report")
        assert session_path.name in text(app.screen.query_one("#report-text"))
        assert "No maximum-life temperature" in text(app.screen.query_one("#recommend"))
        await pilot.press("ctrl+e")
        await wait_for(pilot, lambda: "Exported" in text(app.screen.query_one("#report-status")), what="export")
        assert (tmp_path / "reports" / "report.md").is_file() and (tmp_path / "reports" / "report.json").is_file()

        # --- home shows the history
        await pilot.press("escape")
        await pilot.pause()
        assert isinstance(app.screen, HomeScreen)
        table = app.screen.query_one("#bundles")
        row = table.get_row("B01")
        assert row[1] == "fatigued" and row[2] == "3" and row[6] == "accepted"
        assert app.screen.query_one("#sessions").row_count == 2
    assert box.rig.applied_duties == (0.0, 0.0, 0.0, 0.0) and box.rig.closed
