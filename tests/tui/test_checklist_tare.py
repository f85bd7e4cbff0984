"""The checklist's load-cell step tares the load cell with one key (t, as `smatui tare`); the result is shown."""

from __future__ import annotations

import html
import re

from smatui.rig.sim import Fault, SimulatedRig
from smatui.store.bundles import BundleRegistry
from smatui.tui.app import SmaApp
from smatui.tui.screens.checklist import STEPS, ChecklistScreen

from .conftest import RigBox, make_settings, register, text, wait_for

LOAD_CELL = next(i for i, step in enumerate(STEPS) if step[0] == "rig_lc")


async def _at_the_load_cell_step(app, pilot) -> ChecklistScreen:
    app.open_step("checklist", "B01")
    await pilot.pause()
    screen = app.screen
    assert isinstance(screen, ChecklistScreen)
    for _ in range(LOAD_CELL):
        screen.status[screen.index] = "done"
        screen.index += 1
    screen.status[screen.index] = "current"
    screen.redraw()
    await pilot.pause()
    return screen


def screen_text(app) -> str:
    """What the terminal shows, line by line (the screenshot's text without its SVG)."""
    svg = html.unescape(app.export_screenshot()).replace("\xa0", " ")
    lines: dict[int, str] = {}
    for n, t in re.findall(r'clip-path="url\(#terminal-\d+-line-(\d+)\)">([^<]*)<', svg):
        lines[int(n)] = lines.get(int(n), "") + t
    return "\n".join(lines[n] for n in sorted(lines))


async def test_t_tares_the_load_cell_and_the_check_then_passes(tmp_path):
    register(tmp_path)
    box = RigBox(SimulatedRig, load_offset_n=0.3)  # the zero drifted by 0.3 N: the check alone would fail
    app = SmaApp(make_settings(tmp_path, box))
    async with app.run_test(size=(80, 24)) as pilot:
        screen = await _at_the_load_cell_step(app, pilot)
        assert "t Tare load cell" in screen_text(app).splitlines()[-1]  # the key is in the footer at 80x24
        assert "Press t to tare" in text(screen.query_one("#current"))
        await pilot.press("t")
        await wait_for(pilot, lambda: not screen.running and not screen.taring, what="tare")
        shown = text(screen.query_one("#current"))
        assert "Tared." in shown and "noise SD" in shown and screen.index == LOAD_CELL  # the step stays current
        assert "Tared." in screen_text(app)  # on screen at 80x24
        assert abs(box.rig.tare_n - 0.3) < 0.01
        assert box.rig.applied_duties == (0.0,) * 4
        checks = BundleRegistry(tmp_path / "sessions").get("B01").checks
        assert checks[-1]["step"] == "load cell tare" and checks[-1]["ok"]
        await pilot.press("enter")  # the load-cell check now passes and the list moves on
        await wait_for(pilot, lambda: not screen.running, what="load-cell check")
        assert screen.status[LOAD_CELL] == "done" and screen.index == LOAD_CELL + 1
        assert "Tare load cell" not in screen_text(app)  # only on its own step


async def test_a_refused_tare_says_what_to_do_on_the_step(tmp_path):
    register(tmp_path)
    box = RigBox(SimulatedRig, faults=[Fault("load_cell_stuck")])
    app = SmaApp(make_settings(tmp_path, box))
    async with app.run_test(size=(80, 24)) as pilot:
        screen = await _at_the_load_cell_step(app, pilot)
        await pilot.press("t")
        await wait_for(pilot, lambda: not screen.running and not screen.taring, what="tare")
        shown = text(screen.query_one("#current"))
        assert "Not tared:" in shown and "check the HX711 cable" in shown
        assert screen.failure is None and screen.status[LOAD_CELL] == "current"  # the check itself is still to do
        assert box.rig.tare_n == 0.0


async def test_after_a_failed_zero_t_tares_and_r_passes_the_check(tmp_path):
    register(tmp_path)
    box = RigBox(SimulatedRig, load_offset_n=0.3)
    app = SmaApp(make_settings(tmp_path, box))
    async with app.run_test(size=(80, 24)) as pilot:
        screen = await _at_the_load_cell_step(app, pilot)
        await pilot.press("enter")
        await wait_for(pilot, lambda: not screen.running, what="load-cell check")
        assert screen.failure is not None and "tare the load cell" in screen.failure.what_to_do
        assert "Press t to tare" in text(screen.query_one("#current"))
        await pilot.press("t")
        await wait_for(pilot, lambda: not screen.running and not screen.taring, what="tare")
        assert "Tared." in text(screen.query_one("#current"))
        await pilot.press("r")
        await wait_for(pilot, lambda: not screen.running, what="load-cell check again")
        assert screen.failure is None and screen.status[LOAD_CELL] == "done"
