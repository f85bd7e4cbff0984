"""The validation lift from the TUI: set-up checklist, then a tracked C1 run on a fatigued simulated bundle."""

from __future__ import annotations

import math

from smatui.store.bundles import BundleRecord
from smatui.store.session import read_session
from smatui.tui.app import SmaApp
from smatui.tui.screens.lift import LIFT_STEPS, LiftScreen

from .conftest import RigBox, make_settings, text, wait_for


async def test_lift_runs_with_the_tracker_and_saves_the_displacement(tmp_path):
    box = RigBox()
    app = SmaApp(make_settings(tmp_path, box, lift_cycles=2))
    async with app.run_test(size=(120, 50)) as pilot:
        app.registry.register(BundleRecord(id="B01", operator="JD"))
        app.open_step("lift", "B01")
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, LiftScreen)
        await pilot.press("ctrl+s")  # refused until the set-up is ticked
        await pilot.pause()
        assert "tick every set-up step" in text(screen.query_one("#setup-error"))
        for _ in LIFT_STEPS:
            await pilot.press("enter")
        await pilot.press("ctrl+s")
        await wait_for(pilot, lambda: screen.phase == "finished", timeout_s=120, what="lift run")
        assert screen.tracker_seen, (screen.fault_text, screen.runner.error if screen.runner else None)
        assert "tracker connected" in text(screen.query_one("#disp-status"))
        assert "Peak tip displacement over 2 cycles" in text(screen.query_one("#fit"))
        assert box.rig.applied_duties == (0.0,) * 4
        assert box.rig.lift is None  # the limb is back on the force plate for the next fatigue run
    s = read_session(screen.session_path)
    assert s.meta("protocol") == "lift" and s.status == "completed"
    rows = s.series["lift"]
    assert len(rows) > 100 and rows["detected"].all()
    peak = max(float(rows["d_mm"][rows["cycle"] == c].max()) for c in (1, 2))
    assert math.isfinite(peak) and peak > 10.0  # a fresh bundle lifts the 50 g clearly
