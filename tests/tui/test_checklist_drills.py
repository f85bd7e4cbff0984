"""On a rig that runs in real time, the hot-swap checklist ends with the safe fault drills; their outcomes are kept
with the bundle's checks."""

from __future__ import annotations

import pytest

from smatui.store.bundles import BundleRegistry
from smatui.tui.app import SmaApp
from smatui.tui.screens.checklist import DRILL_STEP, STEPS, ChecklistScreen

from .conftest import RigBox, make_settings, register, text, wait_for


async def test_the_simulated_rig_has_no_drill_step(tmp_path):
    register(tmp_path)
    app = SmaApp(make_settings(tmp_path, RigBox()))
    async with app.run_test(size=(120, 50)) as pilot:
        app.open_step("checklist", "B01")
        await pilot.pause()
        assert app.screen.steps == STEPS


@pytest.mark.slow
async def test_the_board_checklist_runs_the_safe_drills_and_keeps_their_outcome(tmp_path):
    register(tmp_path)
    box = RigBox()
    # rig_kind "emulated": a real-time clock, as on the board; the rig itself is the simulated plant.
    app = SmaApp(make_settings(tmp_path, box, rig_kind="emulated"))
    async with app.run_test(size=(120, 50)) as pilot:
        app.open_step("checklist", "B01")
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, ChecklistScreen) and screen.steps[-1] == DRILL_STEP
        # Straight to the drill step (the other steps have tests of their own).
        for i in range(len(STEPS)):
            screen.status[i] = "done"
        screen.index = len(STEPS)
        screen.status[screen.index] = "current"
        screen.redraw()
        await pilot.press("enter")
        await wait_for(pilot, lambda: not screen.running, what="drills", timeout_s=120)
        assert screen.complete, text(screen.query_one("#current"))
        checks = BundleRegistry(tmp_path / "sessions").get("B01").checks
        drills = {c["step"]: c for c in checks if c["step"].startswith("drill ")}
        assert set(drills) == {"drill stalled-loop", "drill host-killed"}
        for c in drills.values():
            assert c["ok"] and c["data"]["heaters_off_after_s"] <= 0.6
            assert c["data"]["evidence"]["stall_s"] >= 1.8  # the stall really happened: what the pass rests on
        assert box.rig.applied_duties == (0.0,) * 4


async def test_the_heat_pulse_waits_for_a_bundle_another_run_holds(tmp_path):
    """The checklist's heating checks hold the bundle as a run does: with another run of it going, one line and
    nothing heats; once that run is over the check starts."""
    register(tmp_path)
    box = RigBox()
    app = SmaApp(make_settings(tmp_path, box))
    async with app.run_test(size=(80, 24)) as pilot:
        app.open_step("checklist", "B01")
        await pilot.pause()
        screen = app.screen
        pulse = next(i for i, step in enumerate(screen.steps) if step[0] == "rig_pulse")
        for i in range(pulse):
            screen.status[i] = "done"
        screen.index = pulse
        screen.status[pulse] = "current"
        with BundleRegistry(tmp_path / "sessions").bundle_in_use("B01"):
            screen.start_check("rig_pulse")
            await pilot.pause()
            assert not screen.running and "Cannot start" in screen.results[-1] and "in use" in screen.results[-1]
            assert box.rig.applied_duties == (0.0,) * 4
        screen.start_check("rig_pulse")
        await wait_for(pilot, lambda: not screen.running, what="heat pulse", timeout_s=60)
        assert any("pass" in line for line in screen.results)
