"""The TUI's calibration asks the run service's interlock as `smatui calibrate` does: on the real rig an unchecked
bundle is refused (one line that says what to do) unless overridden with who and why, kept in the session."""

from __future__ import annotations

from smatui.core.clock import VirtualClock
from smatui.rig.capabilities import applied_duties
from smatui.store.session import read_session
from smatui.tui.app import SmaApp
from smatui.tui.screens.calibration import CalibrationScreen
from smatui.tui.screens.dialogs import OverrideDialog

from .conftest import RigBox, make_settings, register, text, wait_for


async def test_an_unchecked_bundle_on_the_real_rig_needs_an_override_kept_in_the_session(tmp_path):
    """rig_kind 'serial' with a simulated rig object in its place: the real rig's rules at simulated speed."""
    register(tmp_path)  # registered, its hot-swap checks never run
    box = RigBox()
    app = SmaApp(make_settings(tmp_path, box, rig_kind="serial", clock_factory=VirtualClock))
    sessions = tmp_path / "sessions"
    async with app.run_test(size=(120, 50)) as pilot:
        app.open_step("calibrate", "B01")
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, CalibrationScreen)
        screen.query_one("#minutes").value = "0.5"

        await pilot.press("ctrl+s")
        await pilot.pause()
        assert isinstance(app.screen, OverrideDialog)
        assert "a calibration on the real rig is refused" in text(app.screen.query_one("#question"))
        await pilot.press("escape")  # no override: nothing heats, and the line says why and what to do
        await pilot.pause()
        said = text(screen.query_one("#cal-status"))
        assert app.screen is screen and screen.phase == "setup" and not screen.running
        assert said.startswith("Cannot start: a calibration on the real rig is refused") and "checklist" in said
        assert "\n" not in said and not list(sessions.glob("*.h5"))

        await pilot.press("ctrl+s")
        await pilot.pause()
        app.screen.query_one("#override").value = "nobody"  # who and why are both needed
        await pilot.press("enter")
        await pilot.pause()
        assert app.screen is screen and "an override needs who and why" in text(screen.query_one("#cal-status"))
        assert not list(sessions.glob("*.h5"))

        await pilot.press("ctrl+s")
        await pilot.pause()
        app.screen.query_one("#override").value = "JD: checks done by hand"
        await pilot.press("enter")
        await wait_for(pilot, lambda: screen.phase not in ("setup", "running"), timeout_s=60, what="calibration")
        assert screen.phase in ("fitted", "refused"), text(screen.query_one("#cal-status"))
        assert not any(applied_duties(box.rig))
    session = read_session(screen.session_path)
    assert session.meta("override")["who"] == "JD" and session.meta("override")["why"] == "checks done by hand"
