"""Failed rig check blocks the checklist; abort, quit and a sensor fault all leave the heaters off."""

from __future__ import annotations

from smatui.core.phases import Phase
from smatui.rig.sim import Fault
from smatui.store.bundles import BundleRegistry
from smatui.store.session import read_session
from smatui.tui.app import SmaApp
from smatui.tui.screens.checklist import STEPS, ChecklistScreen
from smatui.tui.screens.dialogs import ConfirmDialog, FaultDialog
from smatui.tui.screens.fatigue import FatigueScreen
from smatui.tui.widgets.rig_bar import RigBar

from .conftest import RigBox, make_settings, register, text, wait_for

OFF = (0.0, 0.0, 0.0, 0.0)


async def _do_manual_steps(pilot):
    for _ in range(sum(1 for s in STEPS if not s[2])):
        await pilot.press("enter")


async def test_swapped_wires_block_the_checklist(tmp_path):
    register(tmp_path)
    box = RigBox(heater_map=[1, 0, 2, 3])
    app = SmaApp(make_settings(tmp_path, box))
    async with app.run_test(size=(120, 50)) as pilot:
        app.open_step("checklist", "B01")
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, ChecklistScreen)
        await _do_manual_steps(pilot)
        for _ in range(3):
            await pilot.press("enter")
            await wait_for(pilot, lambda: not screen.running, what="check")
        current = text(screen.query_one("#current"))
        assert "Check failed: heat pulse ch0" in current and "warmed ch1 instead" in current
        assert "different wires" in current and "stays blocked" in current
        assert screen.status[-1] == "failed" and not screen.complete
        # Enter does not move on; r retries (still failing); the calibrate key does nothing.
        await pilot.press("enter")
        await pilot.pause()
        assert screen.index == 9 and not screen.running
        await pilot.press("r")
        await wait_for(pilot, lambda: not screen.running, what="retry")
        await pilot.press("k")
        await pilot.pause()
        assert app.screen is screen and screen.status[-1] == "failed"
        rec = BundleRegistry(tmp_path / "sessions").get("B01")
        assert rec.state == "registered"
        failed = [c for c in rec.checks if not c["ok"]]
        assert len(failed) == 2 and failed[0]["step"] == "heat pulse ch0" and failed[0]["what_to_do"]
        assert box.rig.applied_duties == OFF


async def test_open_thermocouple_blocks_at_the_thermocouple_check(tmp_path):
    register(tmp_path)
    app = SmaApp(make_settings(tmp_path, RigBox(faults=[Fault("open_tc", 1)])))
    async with app.run_test(size=(120, 50)) as pilot:
        app.open_step("checklist", "B01")
        await pilot.pause()
        screen = app.screen
        await _do_manual_steps(pilot)
        await pilot.press("enter")
        await wait_for(pilot, lambda: not screen.running, what="check")
        assert "open thermocouple" in text(screen.query_one("#current"))
        assert screen.index == 7 and screen.status[8] == "pending"  # the load-cell check is not reachable


async def _start_run(pilot, app, controller="C2", cycles="100"):
    app.open_step("fatigue", "B01")
    await pilot.pause()
    screen = app.screen
    assert isinstance(screen, FatigueScreen)
    screen.query_one("#controller").value = controller
    screen.query_one("#cycles").value = cycles
    await pilot.pause()
    await pilot.press("ctrl+s")
    await wait_for(pilot, lambda: screen.phase != "setup", what="run start")
    return screen


async def test_abort_during_heating_leaves_duty_zero(tmp_path):
    register(tmp_path)
    box = RigBox()
    app = SmaApp(make_settings(tmp_path, box, speed=1.0))  # real time: C2 heats from its first period
    async with app.run_test(size=(120, 50)) as pilot:
        screen = await _start_run(pilot, app)
        await wait_for(
            pilot,
            lambda: (
                box.rig.applied_duties[0] > 0
                and screen.last_record is not None
                and screen.last_record.phase == Phase.HEAT
            ),
            what="heating",
        )
        await pilot.press("a")
        await pilot.pause()
        assert isinstance(app.screen, ConfirmDialog) and "Abort the run" in text(app.screen.query_one("#question"))
        assert screen.running  # nothing stops before the answer
        await pilot.press("y")
        await wait_for(pilot, lambda: screen.phase == "finished", what="abort", timeout_s=10)
        assert box.rig.applied_duties == OFF
        assert "Run aborted" in text(screen.query_one("#run-status"))
        assert screen.query_one(RigBar).reading.source == "rig"  # live again from the rig, not the run's last step
        s = read_session(screen.session_path)
        assert s.status == "aborted"
        assert [e["kind"] for e in s.events][-2:] == ["heaters_off", "end"]


async def test_quit_during_a_run_asks_then_leaves_heaters_off(tmp_path):
    register(tmp_path)
    box = RigBox()
    app = SmaApp(make_settings(tmp_path, box, speed=1.0))
    async with app.run_test(size=(120, 50)) as pilot:
        screen = await _start_run(pilot, app)
        await wait_for(pilot, lambda: box.rig.applied_duties[0] > 0, what="heating")
        await pilot.press("ctrl+q")
        await pilot.pause()
        assert isinstance(app.screen, ConfirmDialog) and "run is in progress" in text(app.screen.query_one("#question"))
        await pilot.press("n")  # keep running
        await pilot.pause()
        assert app.screen is screen and screen.running, (screen.fault_text, screen.runner.error)
        await pilot.press("ctrl+q")
        await pilot.pause()
        await pilot.press("y")
        await pilot.pause()
    assert not screen.runner.running
    assert box.rig.applied_duties == OFF and box.rig.closed
    s = read_session(screen.session_path)
    assert s.status == "aborted" and "quit by operator" in s.events[-1]["message"], s.events[-4:]


async def test_sensor_fault_shows_the_modal_and_stops_the_run(tmp_path):
    register(tmp_path)
    box = RigBox(faults=[Fault("open_tc", 0, at_s=30.0)])
    app = SmaApp(make_settings(tmp_path, box))
    async with app.run_test(size=(120, 50)) as pilot:
        screen = await _start_run(pilot, app, controller="C1", cycles="5")
        await wait_for(pilot, lambda: screen.phase == "finished", what="fault")
        await wait_for(pilot, lambda: isinstance(app.screen, FaultDialog), what="fault dialog")
        dialog = app.screen
        assert "Thermocouple fault" in text(dialog.query_one("#fault-title"))
        assert "channel 0" in text(dialog.query_one("#fault-what"))
        assert "check its connection" in text(dialog.query_one("#fault-todo"))
        assert "heaters are off" in text(dialog.query_one("#fault-state"))
        await pilot.press("enter")
        await pilot.pause()
        assert app.screen is screen
        assert "stopped by a fault" in text(screen.query_one("#run-status"))
        assert box.rig.applied_duties == OFF
        assert read_session(screen.session_path).status == "fault"


async def test_stop_heating_from_the_app_ends_a_run_with_heaters_off(tmp_path):
    register(tmp_path)
    box = RigBox()
    app = SmaApp(make_settings(tmp_path, box, speed=1.0))
    async with app.run_test(size=(120, 50)) as pilot:
        screen = await _start_run(pilot, app)
        await wait_for(pilot, lambda: box.rig.applied_duties[0] > 0, what="heating")
        app.stop_heating("heaters stopped by the operator")
        await wait_for(pilot, lambda: screen.phase == "finished", what="stop", timeout_s=10)
        assert box.rig.applied_duties == OFF
        assert read_session(screen.session_path).status == "aborted"
