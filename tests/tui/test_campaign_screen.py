"""The campaign screen: plan one (bad input says what to do), run it, watch the table and the F_inf curve grow,
and on a real rig stop after each trial for the hot swap. Every way out leaves the heaters off."""

from __future__ import annotations

import threading

import pytest

from smatui.core.clock import VirtualClock
from smatui.procedures import campaign as cp
from smatui.rig.capabilities import applied_duties
from smatui.store.session import read_session
from smatui.tui.app import SmaApp
from smatui.tui.screens.campaign import (
    CampaignScreen,
    next_line,
    plan_rows,
    progress_line,
    recommendation_lines,
)
from smatui.tui.screens.dialogs import ConfirmDialog, OverrideDialog
from smatui.tui.screens.new_campaign import NewCampaignDialog
from smatui.tui.widgets.finf_plot import plot_lines

from .conftest import RigBox, make_settings, text, wait_for


def shown_states(screen) -> list[str]:
    table = screen.query_one("#plan")
    return [str(table.get_row_at(r)[4]) for r in range(table.row_count)]


async def open_campaigns(pilot):
    await pilot.pause()
    await pilot.press("m")  # from the home screen
    await wait_for(pilot, lambda: isinstance(pilot.app.screen, CampaignScreen), what="campaign screen")
    return pilot.app.screen


async def fill(pilot, **values):
    dialog = pilot.app.screen
    assert isinstance(dialog, NewCampaignDialog)
    for fid, value in values.items():
        dialog.query_one(f"#camp-{fid}").value = value
    await pilot.press("ctrl+s")
    await pilot.pause()


@pytest.mark.parametrize(
    "values, says",
    [
        ({"name": ""}, "Name is empty"),
        ({"name": "a b"}, "plain name"),
        ({"name": "ok", "cycles": "2.5"}, "Cycles per trial must be a whole number"),
        ({"name": "ok", "cycles": "0"}, "Cycles per trial 0 is out of range"),
        ({"name": "ok", "seed": "-1"}, "Seed -1 is out of range"),
        ({"name": "ok", "grid": "hot,hotter"}, "Grid takes 'paper' or temperatures like 100,140,180"),
        ({"name": "ok", "grid": "30,140"}, "Grid temperature 30 degC is out of range: use above 40 and at most 250"),
        ({"name": "ok", "grid": "140,300"}, "Grid temperature 300 degC is out of range"),
    ],
)
async def test_bad_input_gives_one_line_that_says_what_to_do_and_writes_nothing(tmp_path, values, says):
    app = SmaApp(make_settings(tmp_path, RigBox()))
    async with app.run_test(size=(120, 44)) as pilot:
        await open_campaigns(pilot)
        await pilot.press("n")
        await pilot.pause()
        await fill(pilot, **values)
        dialog = app.screen
        assert isinstance(dialog, NewCampaignDialog)
        error = text(dialog.query_one("#camp-error"))
        assert error.startswith("Cannot create: ") and says in error and "\n" not in error
        assert "--" not in error  # the form's words, not the command line's flags
    assert not list((tmp_path / "sessions").glob("*.campaign.toml"))


async def test_an_existing_name_is_refused(tmp_path):
    cp.new_campaign("twice", tmp_path / "sessions", grid="140", controllers=["C2"], cycles=2)
    app = SmaApp(make_settings(tmp_path, RigBox()))
    async with app.run_test(size=(120, 44)) as pilot:
        await open_campaigns(pilot)
        await pilot.press("n")
        await pilot.pause()
        await fill(pilot, name="twice", grid="160")
        assert "already exists" in text(app.screen.query_one("#camp-error"))


async def test_create_run_and_watch_the_table_and_the_curve_grow(tmp_path, monkeypatch):
    # Each trial after the first waits until the test has seen the one before on screen: the growth is observed,
    # not raced.
    gates = {i: threading.Event() for i in (2, 3)}
    real_run_job = cp.run_job

    def gated(job, **kw):
        if job.trial.index in gates:
            assert gates[job.trial.index].wait(60)
        return real_run_job(job, **kw)

    monkeypatch.setattr(cp, "run_job", gated)
    app = SmaApp(make_settings(tmp_path, RigBox(), speed="max"))
    async with app.run_test(size=(120, 44)) as pilot:
        screen = await open_campaigns(pilot)
        assert "No campaign" in text(screen.query_one("#progress"))
        await pilot.press("n")
        await pilot.pause()
        dialog = app.screen
        dialog.query_one("#camp-controllers").value = "C2"
        await fill(pilot, name="small", grid="120,160,200", cycles="40", seed="0")
        assert app.screen is screen
        await wait_for(pilot, lambda: screen.status is not None, what="status")
        assert (tmp_path / "sessions" / "small.campaign.toml").is_file()
        assert shown_states(screen) == ["planned"] * 3
        assert text(screen.query_one("#progress")).startswith("0 of 3 trials done")
        assert "no settled trial yet" in text(screen.query_one("#finf-plot"))
        assert text(screen.query_one("#next-line")).startswith("next: trial 1, C2 at 120 degC")

        await pilot.press("ctrl+s")
        await wait_for(pilot, lambda: shown_states(screen)[:2] == ["done", "running"], what="trial 1 shown done")
        assert text(screen.query_one("#progress")).startswith("1 of 3 trials done")
        assert "running trial 2" in text(screen.query_one("#progress"))
        assert screen.running and app.busy()
        gates[2].set()
        await wait_for(pilot, lambda: shown_states(screen)[:3] == ["done", "done", "running"], what="trial 2 done")
        plot_after_two = text(screen.query_one("#finf-plot"))
        gates[3].set()
        await wait_for(pilot, lambda: screen.last_run is not None, timeout_s=120, what="the campaign's end")
        await pilot.pause()

        assert shown_states(screen) == ["done"] * 3
        assert text(screen.query_one("#progress")).startswith("3 of 3 trials done")
        assert "every trial done" in text(screen.query_one("#run-line"))
        assert text(screen.query_one("#next-line")) == "next: nothing: every planned trial is done"
        plot = text(screen.query_one("#finf-plot"))
        assert "x C2" in plot and plot.count("x") > plot_after_two.count("x")  # the curve grew
        points = screen.status.points["C2"]
        rec = text(screen.query_one("#recommendation"))
        assert rec.startswith("No recommendation yet: ") and "5 trials" in rec  # the plain reason
        assert all(f"{t:g}: {f:.3f}" in rec for t, f, _ in points)
        assert not app.busy()
    st = cp.campaign_status(tmp_path / "sessions", cp.load_plan(tmp_path / "sessions", "small"), analyse=False)
    assert [t.state for t in st.trials] == ["done"] * 3 and all(t.cycles_completed == 40 for t in st.trials)


async def test_abort_stops_the_trial_and_the_next_run_resumes_it(tmp_path):
    cp.new_campaign("long", tmp_path / "sessions", grid="140,180", controllers=["C2"], cycles=100, seed=1)
    app = SmaApp(make_settings(tmp_path, RigBox(), speed=400.0))  # about 0.3 s a cycle: time to abort mid-trial
    async with app.run_test(size=(120, 44)) as pilot:
        screen = await open_campaigns(pilot)
        await wait_for(pilot, lambda: screen.status is not None, what="status")
        await pilot.press("ctrl+s")
        await wait_for(pilot, lambda: screen.running_cycles >= 2, what="two cycles")
        await pilot.press("a")
        await pilot.pause()
        assert isinstance(app.screen, ConfirmDialog)
        await pilot.press("y")
        await wait_for(pilot, lambda: screen.last_run is not None, what="the stop")
        await pilot.pause()
        assert "stopped by the operator" in text(screen.query_one("#run-line")).lower()
        assert shown_states(screen)[0] == "aborted"
        assert "next: resume trial 1" in text(screen.query_one("#next-line"))
    first = tmp_path / "sessions" / "long" / "t01_C2_140C.h5"
    s = read_session(first)
    assert s.status == "aborted" and not (tmp_path / "sessions" / "long" / "t02_C2_180C.h5").exists()


async def test_quitting_during_a_campaign_stops_the_trial_and_closes_its_session(tmp_path):
    cp.new_campaign("quit", tmp_path / "sessions", grid="140", controllers=["C2"], cycles=100, seed=1)
    app = SmaApp(make_settings(tmp_path, RigBox(), speed=400.0))
    async with app.run_test(size=(120, 44)) as pilot:
        screen = await open_campaigns(pilot)
        await wait_for(pilot, lambda: screen.status is not None, what="status")
        await pilot.press("ctrl+s")
        await wait_for(pilot, lambda: screen.running_cycles >= 1, what="a cycle")
        runner = screen.runner
        await pilot.press("ctrl+q")
        await pilot.pause()
        assert isinstance(app.screen, ConfirmDialog)
        await pilot.press("y")
        await pilot.pause()
    assert not runner.running
    s = read_session(tmp_path / "sessions" / "quit" / "t01_C2_140C.h5")
    assert s.status == "aborted" and any("quit by operator" in e["message"] for e in s.events)


async def test_heat_off_during_a_campaign_holds_the_heat_and_ending_stops_the_campaign(tmp_path):
    cp.new_campaign("f2", tmp_path / "sessions", grid="140,160", controllers=["C2"], cycles=100, seed=1)
    app = SmaApp(make_settings(tmp_path, RigBox(), speed=400.0))
    async with app.run_test(size=(120, 44)) as pilot:
        screen = await open_campaigns(pilot)
        await wait_for(pilot, lambda: screen.status is not None, what="status")
        await pilot.press("ctrl+s")
        await wait_for(pilot, lambda: screen.running_cycles >= 1 and screen.runner.loop is not None, what="a cycle")
        loop = screen.runner.loop
        await pilot.press("f2")
        await pilot.pause()
        assert loop.heat_held and isinstance(app.screen, ConfirmDialog)
        await pilot.press("n")  # end the run
        await wait_for(pilot, lambda: screen.last_run is not None, what="the stop")
        assert len(screen.last_run.ran) == 1 and screen.last_run.ran[0]["status"] == "aborted"
    assert not (tmp_path / "sessions" / "f2" / "t02_C2_160C.h5").exists()


async def test_on_a_real_rig_one_trial_runs_then_the_screen_asks_for_the_hot_swap(tmp_path):
    """rig_kind 'serial' with a simulated rig object in its place: the real rig's path (the app's own rig, the
    interlock with its override, one trial, then the hot swap) runs at simulated speed."""
    cp.new_campaign("swap", tmp_path / "sessions", grid="120,160", controllers=["C2"], cycles=3, seed=1)
    box = RigBox()
    settings = make_settings(tmp_path, box, rig_kind="serial", clock_factory=VirtualClock)
    app = SmaApp(settings)
    async with app.run_test(size=(120, 44)) as pilot:
        screen = await open_campaigns(pilot)
        await wait_for(pilot, lambda: screen.status is not None, what="status")
        nxt = text(screen.query_one("#next-line"))
        assert nxt == "next: fit a fresh bundle for C2 at 120 degC (bundle swap-01-C2-120), then press ctrl+s to run it"
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert isinstance(app.screen, OverrideDialog)  # the bundle has no passed hot-swap checks
        app.screen.query_one("#override").value = "JD: campaign test"
        await pilot.press("enter")
        await wait_for(pilot, lambda: screen.last_run is not None, what="one trial")
        await pilot.pause()
        assert shown_states(screen) == ["done", "planned"]
        assert "hot swap now" in text(screen.query_one("#run-line"))
        assert (
            text(screen.query_one("#next-line"))
            == "next: fit a fresh bundle for C2 at 160 degC (bundle swap-02-C2-160), then press ctrl+s to run it"
        )
        assert not any(applied_duties(box.rig))  # the app's own rig ran the trial, and its heaters are off
    s = read_session(tmp_path / "sessions" / "swap" / "t01_C2_120C.h5")
    assert s.status == "completed" and s.meta("override")["who"] == "JD" and s.meta("campaign") == "swap"


async def test_a_damaged_trial_is_shown_and_nothing_runs_over_it(tmp_path):
    """A trial file cut short (a full disk, a copy stopped half-way) reads 'damaged'; the next line says to restore
    it, and ctrl+s stops before it with the reason instead of resuming or overwriting it."""
    folder = tmp_path / "sessions"
    cp.new_campaign("cut", folder, grid="120,140", controllers=["C2"], cycles=2, seed=0)
    cp.run_campaign(folder, "cut", should_stop=iter([False, True]).__next__)  # trial 1 done, trial 2 planned
    first = folder / "cut" / "t01_C2_120C.h5"
    with open(first, "r+b") as fh:
        fh.truncate(first.stat().st_size // 2)
    size = first.stat().st_size
    app = SmaApp(make_settings(tmp_path, RigBox(), speed="max"))
    async with app.run_test(size=(120, 44)) as pilot:
        screen = await open_campaigns(pilot)
        await wait_for(pilot, lambda: screen.status is not None, what="status")
        assert shown_states(screen) == ["damaged", "planned"]
        assert text(screen.query_one("#next-line")).startswith("next: restore trial 1's session, or move it aside")
        await pilot.press("ctrl+s")
        await wait_for(pilot, lambda: screen.last_run is not None, what="the stop")
        await pilot.pause()
        assert "Trial 1's session cannot be read" in text(screen.query_one("#run-line"))
        assert not app.busy()
    assert first.stat().st_size == size and not (folder / "cut" / "t02_C2_140C.h5").exists()


# --- what the screen says, from a CampaignStatus alone ------------------------------------------------------------
@pytest.fixture(scope="module")
def one_done(tmp_path_factory):
    folder = tmp_path_factory.mktemp("camp")
    cp.new_campaign("grid", folder, grid="120,160", controllers=["C2"], cycles=40, seed=0)
    cp.run_campaign(folder, "grid", should_stop=iter([False, True]).__next__)
    return folder, cp.campaign_status(folder, cp.load_plan(folder, "grid"))


def test_the_next_line_on_a_real_rig_is_the_hot_swap(one_done):
    _, status = one_done
    assert next_line(status, "serial") == (
        "next: fit a fresh bundle for C2 at 160 degC (bundle grid-02-C2-160), then press ctrl+s to run it"
    )
    assert next_line(status, "emulated").startswith("next: fit a fresh bundle for C2 at 160 degC")
    assert next_line(status, "sim") == "next: trial 2, C2 at 160 degC (simulated bundle grid-02-C2-160); ctrl+s runs it"


def test_table_progress_and_recommendation_from_a_status(one_done):
    folder, status = one_done
    rows = plan_rows(status)
    assert [r[:5] for r in rows] == [
        ("1", "C2", "120", "grid-01-C2-120", "done"),
        ("2", "C2", "160", "grid-02-C2-160", "planned"),
    ]
    assert rows[0][5] == "40/40" and rows[1][5] == "0/40" and rows[1][7] == "-"
    assert plan_rows(status, running_index=2)[1][4] == "running"
    assert progress_line(status).startswith("1 of 2 trials done; rig time 1.22 h spent, about 1.22 h left")
    lines = recommendation_lines(status, folder)
    assert lines[0].startswith("No recommendation yet: no maximum-life temperature")
    assert str(folder) not in lines[0]  # the campaign's files by name


def test_a_killed_trial_reads_stopped_and_the_next_line_says_resume(one_done):
    _, status = one_done
    status.trials[1].state, status.trials[1].sessions = "running", [status.trials[0].sessions[0]]
    status.next_why = "resume where it stopped"
    assert plan_rows(status)[1][4] == "stopped"
    assert next_line(status, "serial").startswith("next: resume trial 2 (C2 at 160 degC) at its next cycle: keep")


def test_the_plot_places_each_generator_and_the_recommendation():
    points = {"C1": [(120.0, 1.60, 0.01)], "C2": [(120.0, 1.60, 0.01), (200.0, 1.40, 0.02)]}
    lines = plot_lines(points, 100.0, 200.0, 50, 10, recommended_c=150.0)
    assert len(lines) == 10 and all(len(line) <= 50 for line in lines)
    assert "o C1" in lines[0] and "x C2" in lines[0] and "^ recommended" in lines[0]
    body = "\n".join(lines[1:-2])
    assert "*" in body and "x" in body  # C1 and C2 share a cell at 120; C2 alone at 200
    assert "^" in lines[-2] and lines[-1].split() == ["degC", "100", "150", "200"]
    empty = plot_lines({}, 100.0, 200.0, 50, 10)
    assert any("no settled trial yet" in line for line in empty)
