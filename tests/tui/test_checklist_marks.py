"""Done steps show their mark on screen (issue 13.8): "[x]" inside markup must not be eaten."""

from __future__ import annotations

from textual.content import Content

from smatui.tui.app import SmaApp
from smatui.tui.screens.checklist import ChecklistScreen
from smatui.tui.screens.lift import LiftScreen

from .conftest import RigBox, make_settings, register


def shown(widget) -> str:
    """What Textual draws for a Static (its own markup parser, not Rich's)."""
    return Content.from_markup(str(widget.content)).plain


async def test_checklist_and_lift_steps_show_the_done_mark(tmp_path):
    register(tmp_path)
    app = SmaApp(make_settings(tmp_path, RigBox()))
    async with app.run_test(size=(120, 50)) as pilot:
        app.open_step("checklist", "B01")
        await pilot.pause()
        assert isinstance(app.screen, ChecklistScreen)
        await pilot.press("enter")
        await pilot.pause()
        steps = shown(app.screen.query_one("#steps")).splitlines()
        assert steps[0].startswith("[x]  1.") and steps[2].startswith("[ ]  3.")
        await pilot.press("escape")
        await pilot.pause()
        app.open_step("lift", "B01")
        await pilot.pause()
        assert isinstance(app.screen, LiftScreen)
        await pilot.press("enter")
        await pilot.pause()
        lines = shown(app.screen.query_one("#lift-steps")).splitlines()
        assert lines[0].startswith("[x] 1.") and lines[2].startswith("[ ] 3.")
