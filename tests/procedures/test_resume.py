"""A trial killed mid-cycle (SIGKILL) resumes at the next cycle in a linked session; the report sees one trial."""

import json
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from smatui.analysis.sessions import load_trials
from smatui.core.clock import VirtualClock
from smatui.procedures.fatigue import TrialError, TrialSpec, run_trial
from smatui.procedures.resume import resume_point, run_resumed_trial
from smatui.rig.sim import SimulatedRig
from smatui.store.session import read_session

CYCLES = 8

# Runs an 8-cycle trial and kills itself half-way through cycle 5. After cycle 4 it waits a little over the
# writer's one-second flush interval, so cycles 1-4 are on disk as they would be on a real rig (60 s cycles).
CHILD = textwrap.dedent("""
    import os, signal, sys, time
    from pathlib import Path
    from smatui.control.listener import RunListener
    from smatui.core.clock import VirtualClock
    from smatui.procedures.fatigue import TrialSpec, run_trial
    from smatui.rig.sim import SimulatedRig

    class Killer(RunListener):
        def on_cycle(self, summary):
            if summary.cycle == 4:
                time.sleep(1.2)

        def on_step(self, rec):
            if rec.cycle == 5 and rec.t_s > 4 * 110.0 + 30.0:
                os.kill(os.getpid(), signal.SIGKILL)

    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=4, bundle_key="B9")
    run_trial(TrialSpec("C2", 150.0, {cycles}, "B9", seed=4), rig, clock, rig.nominal_model(), Path(sys.argv[1]),
              listener=Killer())
""").format(cycles=CYCLES)


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
    path = tmp_path_factory.mktemp("killed") / "first.h5"
    out = subprocess.run([sys.executable, "-c", CHILD, str(path)], capture_output=True, text=True, timeout=120)
    assert out.returncode == -signal.SIGKILL, out.stderr
    return path


def test_killed_session_reads_running_with_its_completed_cycles(killed):
    s = read_session(killed)
    assert s.status == "running"
    assert list(s.cycles["cycle"]) == [1, 2, 3, 4]
    assert list(s.series["rig_state"]["cycle"]) == [1, 2, 3, 4]


def test_resume_continues_at_the_next_cycle_with_the_fatigue_state(killed, tmp_path):
    point = resume_point(killed)
    assert (point.cycles_done, point.cycles_left, point.spec.controller, point.spec.t_set_c) == (4, 4, "C2", 150.0)
    assert point.sim_state is not None
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=4, bundle_key="B9")
    res, second = run_resumed_trial(point, rig, clock, rig.nominal_model(), tmp_path / "second.h5")
    assert res.status == "completed" and res.cycles_completed == 4
    s2 = read_session(second)
    assert s2.meta("resumed_from") == str(killed) and s2.meta("cycle_offset") == 4
    assert any(e["kind"] == "resumed" and "after cycle 4 of 8" in e["message"] for e in s2.events)
    # The plant went on from cycle 4: its wire had seen 4 cycles before the resumed run began.
    assert json.loads(s2.series["rig_state"]["state"][-1].decode())[0]["cycles_seen"] == 8

    # The uninterrupted trial, for comparison: the resumed cycles fatigue like cycles 5-8, not like a fresh bundle.
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=4, bundle_key="B9")
    full, _ = run_trial(
        TrialSpec("C2", 150.0, CYCLES, "B9", seed=4), rig, clock, rig.nominal_model(), tmp_path / "full.h5"
    )
    f_full = np.array([c.f_max_n for c in full.cycles])
    f_resumed = np.array([c.f_max_n for c in res.cycles])
    assert np.allclose(f_resumed, f_full[4:], rtol=0.03)
    assert not np.allclose(f_resumed[0], f_full[0], rtol=0.03)  # a fresh bundle would start as cycle 1 did

    trials, skipped, _ = load_trials([killed.parent, tmp_path / "second.h5"])
    assert not skipped and len(trials) == 1
    assert list(trials[0].cycles) == list(range(1, CYCLES + 1))


def test_resuming_a_completed_trial_is_refused(tmp_path):
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=1)
    _, path = run_trial(TrialSpec("C2", 140.0, 2, "B1"), rig, clock, rig.nominal_model(), tmp_path / "done.h5")
    with pytest.raises(TrialError, match="completed its trial"):
        resume_point(path)


def test_a_moved_sessions_folder_still_joins_the_pieces(killed, tmp_path):
    """`resumed_from` names the old path; after the folder is moved or copied the report finds the earlier
    piece by its name beside the later one, and still reads one trial with every cycle once."""
    import shutil

    point = resume_point(killed)
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=4, bundle_key="B9")
    run_resumed_trial(point, rig, clock, rig.nominal_model(), tmp_path / "second.h5")
    moved = tmp_path / "moved"
    moved.mkdir()
    shutil.copy2(killed, moved / killed.name)
    shutil.copy2(tmp_path / "second.h5", moved / "second.h5")
    trials, skipped, _ = load_trials([moved])
    assert not skipped and len(trials) == 1
    assert list(trials[0].cycles) == list(range(1, CYCLES + 1))


def test_a_session_already_resumed_is_not_resumed_again(killed, tmp_path):
    """Resuming the dead piece a second time would run cycles 5-8 twice, on a bundle whose state is no longer
    the one saved in the dead piece: refused with one line naming the piece that goes on from it, also after
    the folder was moved (the later piece found by the earlier one's name)."""
    import shutil

    first = tmp_path / killed.name
    shutil.copy2(killed, first)
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=4, bundle_key="B9")
    run_resumed_trial(resume_point(first), rig, clock, rig.nominal_model(), tmp_path / "second.h5")
    with pytest.raises(TrialError, match=r"first.h5 was already resumed in second.h5; its trial went on there and "):
        resume_point(first)
    moved = tmp_path / "moved"
    moved.mkdir()
    for name in (first.name, "second.h5"):
        shutil.copy2(tmp_path / name, moved / name)
    with pytest.raises(TrialError, match="already resumed in second.h5"):
        resume_point(moved / first.name)
    assert sorted(p.name for p in moved.iterdir()) == ["first.h5", "second.h5"]  # nothing new written


def test_a_resumed_piece_that_stopped_too_is_named_as_the_one_to_resume(killed, tmp_path):
    import shutil

    from smatui.control.listener import RunListener

    class CtrlC(RunListener):  # the resumed piece is interrupted in its turn, after one cycle
        def on_cycle(self, summary):
            raise KeyboardInterrupt

    first = tmp_path / killed.name
    shutil.copy2(killed, first)
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=4, bundle_key="B9")
    with pytest.raises(KeyboardInterrupt):
        run_resumed_trial(
            resume_point(first), rig, clock, rig.nominal_model(), tmp_path / "second.h5", listener=CtrlC()
        )
    assert read_session(tmp_path / "second.h5").status == "aborted"
    with pytest.raises(TrialError, match=r"resume the trial from its last piece instead: smatui run --resume .*second"):
        resume_point(first)
    assert resume_point(tmp_path / "second.h5").cycles_done == 5  # the trial goes on from there
