"""On start-up the TUI offers to resume a run that died (its session reads 'running'); a campaign's trial is
offered as its campaign; what cannot be resumed is shown with its reason and never offered."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from smatui.core.clock import VirtualClock
from smatui.procedures import campaign as cp
from smatui.procedures.resume import resume_point, resumed_session_path, run_resumed_trial
from smatui.rig.sim import SimulatedRig
from smatui.store.bundles import BundleRegistry
from smatui.store.session import read_session
from smatui.tui.app import SmaApp
from smatui.tui.screens.campaign import CampaignScreen
from smatui.tui.screens.dialogs import ConfirmDialog
from smatui.tui.screens.resume import ResumeScreen
from smatui.tui.stopped_runs import find_stopped_runs

from .conftest import RigBox, make_settings, text, wait_for

# A 6-cycle C2 trial on bundle B9 that kills itself (SIGKILL) in cycle KILL_IN + 1, after waiting a little over
# the writer's one-second flush so cycles 1..KILL_IN are on disk as they would be on a real rig.
CHILD = textwrap.dedent("""
    import os, signal, sys, time
    from pathlib import Path
    from smatui.control.listener import RunListener
    from smatui.core.clock import VirtualClock
    from smatui.procedures.fatigue import TrialSpec, run_trial
    from smatui.rig.sim import SimulatedRig

    kill_in = int(sys.argv[2])

    class Killer(RunListener):
        waited = False

        def on_step(self, rec):
            if rec.cycle == kill_in + 1 and rec.t_s > kill_in * 110.0 + 30.0:
                if not self.waited:
                    self.waited = True
                    time.sleep(1.2)
                    return
                os.kill(os.getpid(), signal.SIGKILL)

    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=4, bundle_key="B9")
    run_trial(TrialSpec("C2", 150.0, 6, "B9", seed=4), rig, clock, rig.nominal_model(), Path(sys.argv[1]),
              listener=Killer())
""")

# A campaign of one 6-cycle trial, killed in its cycle 4 (cycle 3 surely on disk).
KILLED = Path(__file__).resolve().parents[1] / "support" / "killed_in_cycle_4.py"


def backdate(path, s: float = 60.0) -> None:
    """A dead writer's file is older than a live one's last flush."""
    t = time.time() - s
    os.utime(path, (t, t))


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
    """Two dead sessions: one after 3 completed cycles, one in its first cycle."""
    folder = tmp_path_factory.mktemp("killed")
    procs = {
        k: subprocess.Popen([sys.executable, "-c", CHILD, str(folder / f"dead{k}.h5"), str(k)], stderr=subprocess.PIPE)
        for k in (3, 0)
    }
    for p in procs.values():
        _, err = p.communicate(timeout=120)
        assert p.returncode == -signal.SIGKILL, err.decode()
    assert read_session(folder / "dead3.h5").status == "running"
    assert len(read_session(folder / "dead0.h5").cycles) == 0
    return folder


@pytest.fixture(scope="module")
def killed_campaign(tmp_path_factory):
    folder = tmp_path_factory.mktemp("killed-campaign")
    cp.new_campaign("killed", folder, grid="140", controllers=["C2"], cycles=6, seed=2)
    out = subprocess.run(
        [sys.executable, str(KILLED), "campaign", str(folder), "killed"], capture_output=True, timeout=120
    )
    assert out.returncode == -signal.SIGKILL, out.stderr.decode()
    return folder


def sessions_with(tmp_path, killed, *names):
    sessions = tmp_path / "sessions"
    sessions.mkdir(parents=True, exist_ok=True)
    for name in names:
        shutil.copy(killed / name, sessions / name)
        backdate(sessions / name)
    return sessions


def recording_notify(app) -> list:
    seen: list = []
    app.notify = lambda message, **kw: seen.append((message, kw))
    return seen


async def test_a_killed_session_is_offered_and_resuming_writes_a_linked_session(tmp_path, killed):
    sessions = sessions_with(tmp_path, killed, "dead3.h5")
    app = SmaApp(make_settings(tmp_path, RigBox()))
    async with app.run_test(size=(120, 44)) as pilot:
        await wait_for(pilot, lambda: isinstance(app.screen, ConfirmDialog), what="the resume offer")
        question = text(app.screen.query_one("#question"))
        assert question.startswith("Session dead3 stopped at cycle 3 of 6 (bundle B9, C2 at 150 degC)")
        assert "Resume (y)" in str(app.screen.query_one("#yes").label)
        assert "Not now (n)" in str(app.screen.query_one("#no").label)
        await pilot.press("y")
        await wait_for(pilot, lambda: isinstance(app.screen, ResumeScreen), what="the resume screen")
        screen = app.screen
        await wait_for(pilot, lambda: screen.phase == "finished", timeout_s=60, what="the resumed trial")
        assert screen.result.status == "completed" and screen.result.cycles_completed == 3
    second = sessions / "dead3_r1.h5"
    s = read_session(second)
    assert s.status == "completed" and s.meta("cycle_offset") == 3
    assert s.meta("resumed_from") == str(sessions / "dead3.h5")
    assert any(e["kind"] == "resumed" and "after cycle 3 of 6" in e["message"] for e in s.events)
    assert find_stopped_runs(sessions, "sim") == []  # continued now: never offered again
    rec = BundleRegistry(sessions).get("B9")  # each cycle counted once: the dead run's 3 and the resumed 3
    assert rec.cycles_done == 6 and [p.rsplit("/", 1)[-1] for p in rec.sessions] == ["dead3.h5", "dead3_r1.h5"]


async def test_not_now_offers_nothing_more_and_runs_nothing(tmp_path, killed):
    sessions = sessions_with(tmp_path, killed, "dead3.h5")
    app = SmaApp(make_settings(tmp_path, RigBox()))
    async with app.run_test(size=(120, 44)) as pilot:
        await wait_for(pilot, lambda: isinstance(app.screen, ConfirmDialog), what="the resume offer")
        await pilot.press("n")
        await pilot.pause()
        assert not isinstance(app.screen, ConfirmDialog) and not app.busy()
    assert sorted(p.name for p in sessions.glob("*.h5")) == ["dead3.h5"]


async def test_a_session_that_cannot_be_resumed_is_shown_with_its_reason_never_offered(tmp_path, killed):
    sessions_with(tmp_path, killed, "dead0.h5")
    app = SmaApp(make_settings(tmp_path, RigBox()))
    seen = recording_notify(app)
    async with app.run_test(size=(120, 44)) as pilot:
        await wait_for(pilot, lambda: seen, what="the notice")
        await pilot.pause(0.2)
        assert not isinstance(app.screen, ConfirmDialog)
        message, kw = seen[0]
        assert message.startswith(
            "Session dead0 stopped at cycle 0 of 6 (bundle B9, C2 at 150 degC): no cycle finished"
        )
        assert kw["title"] == "Stopped runs that cannot be resumed" and kw["severity"] == "warning"


def test_what_is_found_and_why_not(tmp_path, killed):
    sessions = sessions_with(tmp_path, killed, "dead3.h5", "dead0.h5")
    runs = {r.path.name: r for r in find_stopped_runs(sessions, "sim")}
    assert runs["dead3.h5"].offered and runs["dead3.h5"].point.cycles_done == 3
    assert not runs["dead0.h5"].offered and "no cycle finished" in runs["dead0.h5"].reason
    elsewhere = {r.path.name: r for r in find_stopped_runs(sessions, "serial")}
    assert elsewhere["dead3.h5"].reason == "it ran on the sim rig: start smatui with --rig sim to resume it there"
    os.utime(sessions / "dead3.h5")  # written to just now: another program may still be running it
    assert "may still be running" in {r.path.name: r for r in find_stopped_runs(sessions, "sim")}["dead3.h5"].reason


def test_a_running_session_whose_bundle_is_held_by_another_run_is_not_offered(tmp_path, killed):
    sessions = sessions_with(tmp_path, killed, "dead3.h5")
    with BundleRegistry(sessions).bundle_in_use("B9"):
        (run,) = find_stopped_runs(sessions, "sim")
    assert not run.offered and "in use by another run" in run.reason


def test_a_session_continued_by_a_resumed_piece_is_not_listed(tmp_path, killed):
    sessions = sessions_with(tmp_path, killed, "dead3.h5")
    point = resume_point(sessions / "dead3.h5")
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=4, bundle_key="B9")
    run_resumed_trial(point, rig, clock, rig.nominal_model(), resumed_session_path(point, sessions, "other-name"))
    assert find_stopped_runs(sessions, "sim") == []


async def test_a_killed_campaign_trial_is_offered_as_its_campaign_and_resumes_through_it(tmp_path, killed_campaign):
    sessions = tmp_path / "sessions"
    shutil.copytree(killed_campaign, sessions)
    backdate(sessions / "killed" / "t01_C2_140C.h5")
    runs = find_stopped_runs(sessions, "sim")
    assert [(r.campaign, r.offered) for r in runs] == [("killed", True)]  # once, as the campaign, not as a session
    app = SmaApp(make_settings(tmp_path, RigBox()))
    async with app.run_test(size=(120, 44)) as pilot:
        await wait_for(pilot, lambda: isinstance(app.screen, ConfirmDialog), what="the resume offer")
        question = text(app.screen.query_one("#question"))
        assert question.startswith(
            "Campaign killed stopped in trial 1 (t01_C2_140C.h5) at cycle 3 of 6 (bundle killed-01-C2-140, C2 at 140"
        )
        assert "Resume campaign killed (y)" in str(app.screen.query_one("#yes").label)
        await pilot.press("y")
        await wait_for(pilot, lambda: isinstance(app.screen, CampaignScreen), what="the campaign screen")
        screen = app.screen
        await wait_for(pilot, lambda: screen.last_run is not None, timeout_s=60, what="the campaign run")
        await pilot.pause()
        assert [r[4] for r in (screen.query_one("#plan").get_row_at(0),)] == ["done"]
    st = cp.campaign_status(sessions, cp.load_plan(sessions, "killed"), analyse=False)
    t = st.trials[0]
    assert t.state == "done" and t.cycles_completed == 6 and [p.name for p in t.sessions][1] == "t01_C2_140C_r1.h5"
    s = read_session(t.sessions[1])
    assert any(e["kind"] == "resumed" for e in s.events) and s.meta("cycle_offset") == 3
