"""The end-of-test rule over a resumed trial: it sees every earlier piece's cycles, numbered by the trial.

A trial cut at cycle 60 (or at 30 and again at 60) and resumed with the rule on stops exactly where the rule,
run over the joined trial as the report reads it, stops; that is within one check of where the uncut trial
stops, with an F_inf that agrees. (Not always the same cycle: the simulated continuation draws new noise and
starts with a cold wire, and the rule is a threshold; on other seeds the two differ by a few checks either way.)
A trial resumed at cycle 30 never stops before the rule's minimum counted over the whole trial.
"""

import pytest

from smatui.analysis.fits import fit_decay
from smatui.analysis.sessions import load_trials, trial_record
from smatui.analysis.stopping import StopRule, settle_cycle
from smatui.control.listener import RunListener
from smatui.core.clock import VirtualClock
from smatui.procedures.fatigue import TrialOptions, TrialSpec, run_trial
from smatui.procedures.resume import resume_point, run_resumed_trial
from smatui.rig.sim import SimulatedRig
from smatui.store.session import read_session

SPEC = TrialSpec("C2", 120.0, 100, "B1", seed=3)
# Loose enough that this trial settles as soon as the rule allows: the minimum alone decides where it stops.
EAGER = StopRule(max_width_n=1.0, drift_share=50.0, stable_checks=1, trend_cycles=5)


class Cut(RunListener):
    """Ends the run (as an abort) right after its cycle ``at``: a trial cut short, as a kill leaves it."""

    def __init__(self, at: int) -> None:
        self.at = at
        self.loop = None

    def on_loop(self, loop) -> None:
        self.loop = loop

    def on_cycle(self, summary) -> None:
        if summary.cycle == self.at:
            self.loop.request_stop(f"cut after cycle {self.at}")


def _rig():
    # Seed 15: noise with which the uncut trial settles between the cut and its 100 cycles, the resumed one within a
    # check of it, and the eager rule at its minimum (re-picked when the sensor noise stream changed: the tests need
    # that outcome, which only some seeds give, old stream or new).
    clock = VirtualClock()
    return SimulatedRig(clock, seed=15, bundle_key="C2-120"), clock


def _uncut(path, rule):
    rig, clock = _rig()
    res, _ = run_trial(SPEC, rig, clock, rig.nominal_model(), path, options=TrialOptions(stop_rule=rule))
    assert res.status == "completed"
    return res.cycles_completed, trial_record(read_session(path))


def _cut_and_resume(tmp_path, cuts, rule):
    """The trial cut after each trial cycle in ``cuts``, each cut piece resumed; returns (pieces, last result)."""
    rig, clock = _rig()
    first = tmp_path / "t.h5"
    res, _ = run_trial(
        SPEC, rig, clock, rig.nominal_model(), first, options=TrialOptions(stop_rule=rule), listener=Cut(cuts[0])
    )
    assert res.status == "aborted" and res.cycles_completed == cuts[0]
    pieces = [first]
    for k, nxt in enumerate([*cuts[1:], None], start=1):
        point = resume_point(pieces[-1])
        rig, clock = _rig()
        listener = Cut(nxt - point.cycles_done) if nxt is not None else None
        res, path = run_resumed_trial(
            point,
            rig,
            clock,
            rig.nominal_model(),
            tmp_path / f"t_r{k}.h5",
            options=TrialOptions(stop_rule=rule),
            listener=listener,
        )
        pieces.append(path)
    return pieces, point, res


@pytest.mark.parametrize("cuts", [(60,), (30, 60)], ids=["cut-at-60", "cut-at-30-and-60"])
def test_a_resumed_trial_stops_where_the_uncut_trial_stops(tmp_path, cuts):
    stop_at, uncut = _uncut(tmp_path / "uncut.h5", StopRule())
    assert 60 < stop_at < 100  # the uncut trial settles after the cut: the resumed piece must find it
    uncut_fit = fit_decay(uncut.cycles, uncut.f_max_n)

    pieces, point, res = _cut_and_resume(tmp_path / "cut", cuts, StopRule())
    trial_stop = point.cycles_done + res.cycles_completed
    assert res.status == "completed" and abs(trial_stop - stop_at) <= StopRule().check_every
    last = read_session(pieces[-1])
    settled = [e["message"] for e in last.events if e["kind"] == "settled"]
    assert len(settled) == 1 and f"after {trial_stop} cycles of the trial" in settled[0]
    assert f"{res.cycles_completed} of them in this session" in settled[0]
    assert any("end-of-test rule goes on from the trial's 60 earlier cycles" in e["message"] for e in last.events)

    trials, skipped, _ = load_trials(pieces)
    assert not skipped and len(trials) == 1
    assert list(trials[0].cycles) == list(range(1, trial_stop + 1))  # each cycle once, numbered by the trial
    # The rule saw the whole trial: over the joined cycles (the report's F_max) it settles at that very cycle.
    assert settle_cycle(trials[0].cycles, trials[0].f_max_n).cycles == trial_stop
    joined = fit_decay(trials[0].cycles, trials[0].f_max_n)
    assert joined.ok and uncut_fit.ok
    half = (joined.f_inf_ci_n[1] - joined.f_inf_ci_n[0] + uncut_fit.f_inf_ci_n[1] - uncut_fit.f_inf_ci_n[0]) / 2
    assert abs(joined.f_inf_n - uncut_fit.f_inf_n) <= half  # the two 95 % intervals overlap


def test_a_trial_resumed_at_30_never_stops_before_the_minimum_over_the_whole_trial(tmp_path):
    stop_at, _ = _uncut(tmp_path / "uncut.h5", EAGER)
    assert stop_at == EAGER.min_cycles  # this rule is met as soon as the minimum allows
    pieces, point, res = _cut_and_resume(tmp_path / "cut", (30,), EAGER)
    assert point.cycles_done == 30 and res.status == "completed"
    # Not after 50 cycles of its own (trial cycle 80), nor before the trial's 50th: at the trial's 50th.
    assert point.cycles_done + res.cycles_completed == EAGER.min_cycles
    settled = [e["message"] for e in read_session(pieces[-1]).events if e["kind"] == "settled"]
    assert len(settled) == 1 and f"after {EAGER.min_cycles} cycles of the trial" in settled[0]


def test_without_the_rule_a_resumed_piece_reads_no_history(tmp_path, monkeypatch):
    import smatui.procedures.resume as resume

    def never(point):
        raise AssertionError("the history is only read for the end-of-test rule")

    monkeypatch.setattr(resume, "stop_history", never)
    pieces, point, res = _cut_and_resume(tmp_path, (95,), None)
    assert res.status == "completed" and point.cycles_done + res.cycles_completed == 100


def test_the_history_follows_a_moved_folder_and_says_when_a_piece_is_missing(tmp_path):
    from smatui.procedures.resume import stop_history

    rig, clock = _rig()
    first = tmp_path / "a" / "t.h5"
    first.parent.mkdir()
    run_trial(SPEC, rig, clock, rig.nominal_model(), first, listener=Cut(30))
    rig, clock = _rig()
    _, second = run_resumed_trial(
        resume_point(first), rig, clock, rig.nominal_model(), first.parent / "t_r1.h5", listener=Cut(30)
    )
    joined = load_trials([first.parent])[0][0]
    assert list(joined.cycles) == list(range(1, 61))
    moved = tmp_path / "b"
    first.parent.rename(moved)  # resumed_from still names the old folder
    point = resume_point(moved / "t_r1.h5")
    whole = stop_history(point)
    assert point.cycles_done == 60 and whole.cycle_offset == 60
    assert list(whole.cycles) == list(range(1, 61)) and "60 earlier cycles (t.h5, t_r1.h5)" in whole.note
    assert list(whole.f_max_n) == list(joined.f_max_n)  # the report's F_max, cycle for cycle

    (moved / "t.h5").unlink()
    part = stop_history(point)
    assert list(part.cycles) == list(range(31, 61)) and list(part.f_max_n) == list(joined.f_max_n[30:])
    assert "cycles 31-60 (t_r1.h5)" in part.note and "t.h5 was not found" in part.note
