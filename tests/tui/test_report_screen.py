"""The report screen as found at the rig (issue 13.13-13.15): lift results shown, 0-cycle sessions not ticked
nor counted, one legend entry per trial at most, export beside the sessions with the full path."""

from __future__ import annotations

import json

import pytest

from smatui.cli import main
from smatui.store.session import SessionWriter
from smatui.tui.app import SmaApp
from smatui.tui.screens.report import ReportScreen

from .conftest import RigBox, make_settings, text, wait_for


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rig") / "sessions"
    common = ["--rig", "sim", "--t-set", "140", "--controller", "C1", "--sessions", str(folder), "--quiet", "--json"]
    for bundle in ("B01", "B02"):
        assert main(["run", *common, "--cycles", "3", "--bundle", bundle]) == 0
    assert main(["run", *common, "--protocol", "lift", "--cycles", "2", "--bundle", "B01"]) in (0, 1)
    # An aborted trial that never finished a cycle.
    w = SessionWriter(
        folder / "B03_fatigue_C1_140C_20250314-100000.h5",
        n_channels=4,
        metadata={"protocol": "fatigue", "controller": "C1", "t_set_c": 140.0, "bundle_id": "B03"},
    )
    w.event(0.0, "start", "C1 on channel 0")
    w.close("aborted")
    return folder


async def test_report_shows_lift_results_and_leaves_zero_cycle_sessions_out(sessions, tmp_path, capsys):
    capsys.readouterr()
    settings = make_settings(tmp_path, RigBox())
    settings.sessions_dir = sessions
    settings.reports_dir = (sessions.parent / "reports").absolute()
    app = SmaApp(settings)
    async with app.run_test(size=(120, 40)) as pilot:
        app.open_step("report")
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, ReportScreen)
        sl = screen.query_one("#session-list")
        labels = {
            str(sl.get_option_at_index(i).prompt): sl.get_option_at_index(i).value for i in range(sl.option_count)
        }
        aborted = next(v for k, v in labels.items() if k.startswith("B03_"))
        assert aborted not in sl.selected and len(sl.selected) == 3  # two trials and the lift
        assert any("lift, C1" in k for k in labels)
        status = text(screen.query_one("#report-status"))
        assert "3 fatigue and 1 lift sessions" in status and "1 without a completed cycle left unticked" in status
        out_dir = screen.query_one("#out-dir").value
        assert out_dir == str((sessions.parent / "reports").absolute())
        await pilot.press("ctrl+r")
        await wait_for(pilot, lambda: screen.report is not None, timeout_s=60, what="report")
        assert "2 fatigue trials analysed and the validation lift" in text(screen.query_one("#report-status"))
        assert screen.query_one("#trial-table").row_count == 2
        lift = text(screen.query_one("#lift-text"))
        assert lift and "B01" in lift
        await pilot.press("ctrl+e")
        await wait_for(
            pilot, lambda: "Exported" in text(screen.query_one("#report-status")), timeout_s=60, what="export"
        )
        assert str(sessions.parent / "reports") in text(screen.query_one("#report-status"))
        doc = json.loads((sessions.parent / "reports" / "report.json").read_text())
        assert "lift" in doc and len(doc["trials"]) == 2


def test_reports_go_beside_the_sessions_by_default(tmp_path, monkeypatch):
    from smatui.tui.settings import TuiSettings

    monkeypatch.chdir(tmp_path)
    s = TuiSettings(sessions_dir=tmp_path / "lab" / "sessions")
    assert s.reports_dir == tmp_path / "lab" / "reports" and s.reports_dir.is_absolute()
    assert TuiSettings(sessions_dir="sessions").reports_dir == tmp_path / "reports"
