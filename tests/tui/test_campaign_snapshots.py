"""Snapshots of the campaign screen with fixed data: a grid campaign with two of three trials done (simulated, a
virtual clock and fixed seeds, so the same numbers every time), and the new-campaign form with an error.

Regenerate after a deliberate change: python3 -m pytest tests/tui/test_campaign_snapshots.py --snapshot-update
"""

from __future__ import annotations

from pathlib import Path

import pytest

from smatui.procedures import campaign as cp
from smatui.tui.app import SmaApp
from smatui.tui.screens.campaign import CampaignScreen

from .conftest import RigBox, make_settings, wait_for

SIZE, SMALL = (120, 44), (80, 24)


@pytest.fixture
def root(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # relative folders: no temporary path on screen
    cp.new_campaign("grid3", Path("sessions"), grid="120,160,200", controllers=["C2"], cycles=40, seed=3)
    stops = iter([False, False, True])
    cp.run_campaign(Path("sessions"), "grid3", should_stop=lambda: next(stops))
    return Path(".")


async def campaign_shown(pilot) -> None:
    await pilot.press("m")
    await wait_for(pilot, lambda: isinstance(pilot.app.screen, CampaignScreen), what="campaign screen")
    await wait_for(pilot, lambda: pilot.app.screen.status is not None, what="status")
    await pilot.pause()


def test_campaign_two_of_three_done(root, snap_compare):
    assert snap_compare(SmaApp(make_settings(root, RigBox())), terminal_size=SIZE, run_before=campaign_shown)


def test_small_campaign(root, snap_compare):
    assert snap_compare(SmaApp(make_settings(root, RigBox())), terminal_size=SMALL, run_before=campaign_shown)


def test_new_campaign_form_with_an_error(root, snap_compare):
    async def before(pilot):
        await campaign_shown(pilot)
        await pilot.press("n")
        await pilot.pause()
        pilot.app.screen.query_one("#camp-name").value = "grid3"
        await pilot.press("ctrl+s")
        await pilot.pause()

    assert snap_compare(SmaApp(make_settings(root, RigBox())), terminal_size=SIZE, run_before=before)
