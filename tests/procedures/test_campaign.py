"""Campaign plans, status from the sessions, running, the hot-swap stop, resuming a killed campaign, adaptive."""

import re
import signal
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from smatui.analysis.adaptive import AdaptiveRule
from smatui.analysis.stopping import extension_rule
from smatui.procedures import campaign as cp
from smatui.procedures.campaign import runner
from smatui.store.bundles import BundleRegistry


def test_paper_grid_plan_has_the_papers_fourteen_trials(tmp_path):
    plan = cp.new_campaign("paper", tmp_path, seed=3)
    got = [(t.controller, t.t_set_c) for t in plan.trials]
    assert got == [("C1", t) for t in (100, 118, 130, 140, 160, 175, 200, 230)] + [
        ("C2", t) for t in (100, 120, 140, 160, 190, 220)
    ]
    assert len({t.bundle for t in plan.trials}) == 14
    doc = tomllib.loads((tmp_path / "paper.campaign.toml").read_text())
    assert doc["seed"] == 3 and len(doc["trial"]) == 14
    assert cp.load_plan(tmp_path, "paper").trials == plan.trials
    with pytest.raises(cp.CampaignError, match="already exists"):
        cp.new_campaign("paper", tmp_path)


@pytest.mark.parametrize(
    "kwargs, msg",
    [
        ({"controllers": ["C3"]}, "unknown controller"),
        ({"grid": "1x0"}, "--grid"),
        ({"cycles": 0}, "cycles 0 is out of range: use 1 to 100000"),
        ({"cycles": 10**6}, "cycles 1000000 is out of range"),
        ({"cycles": 2.5}, "whole number"),
        ({"seed": -1}, "seed -1 is out of range: use 0 to 4294967295"),
        ({"seed": float("nan")}, "seed must be a finite number"),
        ({"adaptive": True, "cycles": 10**6}, "out of range"),  # an adaptive plan has no trial to check yet
        ({"grid": "30"}, "--grid temperature 30 degC is out of range"),
        ({"grid": "120,1e9"}, "--grid temperature 1e\\+09 degC is out of range"),  # was a traceback (bundle name)
        ({"grid": "nan"}, "--grid temperature must be a finite number"),
    ],
)
def test_bad_plans_are_refused_and_nothing_is_written(tmp_path, kwargs, msg):
    with pytest.raises(cp.CampaignError, match=msg):
        cp.new_campaign("bad", tmp_path, **kwargs)
    assert not (tmp_path / "bad.campaign.toml").exists()


def test_a_hand_edited_plan_out_of_range_is_refused_with_one_line(tmp_path):
    cp.new_campaign("edited", tmp_path)
    path = tmp_path / "edited.campaign.toml"
    path.write_text(path.read_text().replace("cycles = 100", "cycles = -5"))
    with pytest.raises(cp.CampaignError, match="unreadable .*the plan's cycles -5 is out of range"):
        cp.load_plan(tmp_path, "edited")


@pytest.mark.parametrize(
    "old, new, msg",
    [
        ("adaptive_safe_max_c = 230.0", "adaptive_safe_max_c = 400.0", "safe_max_c 400 degC is out of range"),
        ("adaptive_target_width_c = 25.0", "adaptive_target_width_c = inf", "target_width_c must be a finite"),
        ("adaptive_step_c = 30.0", "adaptive_step_c = nan", "step_c must be a finite number"),
        ("adaptive_max_trials = 6", "adaptive_max_trials = 1000000000", "max_trials 1000000000 is out of range"),
        ("adaptive_max_trials = 6", "adaptive_max_trials = 2.5", "max_trials must be a whole number"),
        ("adaptive_max_extension_share = 0.5", "adaptive_max_extension_share = -1", "max_extension_share -1 is out"),
        (
            "adaptive_seeds_c = [100.0, 115.0, 130.0, 145.0, 160.0]",
            "adaptive_seeds_c = 100",
            "must be a list of temperatures",
        ),
        (
            "adaptive_seeds_c = [100.0, 115.0, 130.0, 145.0, 160.0]",
            "adaptive_seeds_c = [100.0, 300.0]",
            "seed temperature 300",
        ),
    ],
)
def test_a_hand_edited_adaptive_rule_out_of_range_is_refused_with_one_line(tmp_path, old, new, msg):
    """The rule's numbers go through the one table of ranges: a safe maximum above the firmware's cut-off, an
    endless trial budget or a NaN step would otherwise plan trials no rig may run."""
    cp.new_campaign("edited", tmp_path, adaptive=True)
    path = tmp_path / "edited.campaign.toml"
    assert old in path.read_text()
    path.write_text(path.read_text().replace(old, new))
    with pytest.raises(cp.CampaignError, match=f"unreadable .*{re.escape(msg)}"):
        cp.load_plan(tmp_path, "edited")


def test_a_hand_edited_trial_out_of_range_is_refused(tmp_path):
    cp.new_campaign("edited", tmp_path, grid="120", controllers=["C2"])
    path = tmp_path / "edited.campaign.toml"
    path.write_text(path.read_text().replace("t_set_c = 120.0", "t_set_c = nan"))
    with pytest.raises(cp.CampaignError, match="unreadable .*trial 1's t_set_c must be a finite number"):
        cp.load_plan(tmp_path, "edited")


def test_run_then_status_then_nothing_left(tmp_path):
    cp.new_campaign("small", tmp_path, grid="120,160", controllers=["C2"], cycles=3, seed=1)
    st = cp.campaign_status(tmp_path, cp.load_plan(tmp_path, "small"))
    assert st.next_trial.index == 1 and st.rig_s_spent == 0 and st.rig_s_left == pytest.approx(2 * 3 * 110.0)
    run = cp.run_campaign(tmp_path, "small", workers=2)
    assert run.stopped_for == "" and [o["cycles"] for o in run.ran] == [3, 3]
    doc = run.status.to_json()
    assert doc["done"] == [1, 2] and doc["next"] is None and doc["finished"]
    for t in doc["trials"]:
        assert set(t) >= {"session", "controller", "t_set_c", "cycles_completed", "stopped_early", "rig_s"}
        assert t["cycles_completed"] == 3 and t["rig_s"] == pytest.approx(330.0, abs=1.0)
    assert doc["rig_hours"] == pytest.approx(660.0 / 3600, abs=1e-3)
    assert BundleRegistry(tmp_path).get("small-01-C2-120").cycles_done == 3
    assert cp.run_campaign(tmp_path, "small").ran == []  # done is done


def test_a_real_rig_stops_after_one_trial_for_the_hot_swap(tmp_path, monkeypatch):
    cp.new_campaign("swap", tmp_path, grid="120,160", controllers=["C2"], cycles=2)
    real_run_job = cp.run_job  # replaced where run_campaign looks it up
    monkeypatch.setattr(runner, "run_job", lambda job: real_run_job(cp.TrialJob(**{**job.__dict__, "rig": "sim"})))
    run = cp.run_campaign(tmp_path, "swap", rig="serial")
    assert len(run.ran) == 1 and run.stopped_for.startswith("fit bundle swap-02-C2-160 next")
    run = cp.run_campaign(tmp_path, "swap", rig="serial")
    assert len(run.ran) == 1 and run.stopped_for == ""


# Runs the campaign and kills itself in trial 1's cycle 4, after cycle 3 is surely flushed to disk.
KILLED = Path(__file__).resolve().parents[1] / "support" / "killed_in_cycle_4.py"


def test_a_killed_campaign_resumes_where_it_stopped(tmp_path):
    cp.new_campaign("killed", tmp_path, grid="140", controllers=["C2"], cycles=6, seed=2)
    argv = [sys.executable, str(KILLED), "campaign", str(tmp_path), "killed"]
    out = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert out.returncode == -signal.SIGKILL, out.stderr
    plan = cp.load_plan(tmp_path, "killed")
    st = cp.campaign_status(tmp_path, plan)
    assert st.trials[0].state == "running" and st.trials[0].cycles_completed == 3
    assert st.next_trial.index == 1 and st.next_why == "resume where it stopped"
    run = cp.run_campaign(tmp_path, "killed")
    t = run.status.trials[0]
    assert t.state == "done" and t.cycles_completed == 6 and len(t.sessions) == 2
    assert t.sessions[1].name == "t01_C2_140C_r1.h5"


def test_an_adaptive_campaign_bisects_and_stops(tmp_path):
    rule = AdaptiveRule(seeds_c=(100.0, 160.0), max_trials=4)
    cp.new_campaign("adapt", tmp_path, adaptive=True, cycles=100, seed=0, rule=rule)  # fits settle by 100 cycles
    run = cp.run_campaign(tmp_path, "adapt")
    temps = [t.trial.t_set_c for t in run.status.trials]
    assert temps == [100.0, 160.0, 190.0, 130.0]  # 160 was the hottest: still rising until 190 said otherwise
    assert all(t.trial.controller == "C1" for t in run.status.trials)  # C1's cycles are the shorter
    assert run.status.trials[2].trial.chosen_by == "adaptive" and "test hotter" in run.status.trials[2].trial.why
    assert "bisect" in run.status.trials[3].trial.why
    # Four trials are too few for the report's curve (five at four temperatures): the budget ends it, unanswered.
    assert run.status.recommended_c is None and run.status.next_why == "trial budget of 4 spent: no recommendation yet"
    assert [p[0] for p in run.status.points["C1"]] == [100.0, 130.0, 160.0, 190.0]  # every trial settled
    plan = cp.load_plan(tmp_path, "adapt")
    assert [t.t_set_c for t in plan.trials] == temps and plan.stop_when_settled


def test_an_unsettled_trial_runs_on_with_the_same_bundle(tmp_path):
    """Trial 1 (120 degC, 60 planned cycles) ends with its decay unfinished: it is continued, as a linked piece,
    instead of spending a fresh bundle, up to 50 % more cycles, and stops once its decay fit settles (the
    extension's own end-of-test rule); the report reads one settled trial."""
    from smatui.analysis.report import analyse
    from smatui.analysis.sessions import load_trials
    from smatui.store.session import read_session

    rule = AdaptiveRule(seeds_c=(120.0,), max_trials=1)
    # Seed 2: a bundle and noise whose 60-cycle fit is unfinished and settles by cycle 80 (any seed with that
    # outcome shows the same behaviour; seeds 1 and 7 do too).
    cp.new_campaign("ext", tmp_path, adaptive=True, cycles=60, seed=2, rule=rule)
    run = cp.run_campaign(tmp_path, "ext")
    (t,) = run.status.trials
    assert t.state == "done" and t.cycles_planned == 90 and len(t.sessions) == 2
    assert 60 < t.cycles_completed < 90 and t.stopped_early  # settled before the ceiling
    plan = cp.load_plan(tmp_path, "ext")
    assert plan.trials[0].cycles == 90 and "had not settled after 60 (unfinished)" in plan.trials[0].extended_why
    second = read_session(t.sessions[1])
    assert second.meta("cycle_offset") == 60 and second.meta("resumed_from") == str(t.sessions[0])
    assert any(e["kind"] == "resumed" for e in second.events)
    assert any(e["kind"] == "settled" for e in second.events)
    assert second.meta("stop_rule") == extension_rule(60).to_dict()
    trials, _skipped, _others = load_trials(t.sessions)
    (trial,) = analyse(trials).trials
    assert len(trial.record.cycles) == t.cycles_completed and trial.fit.settled
    assert [o["index"] for o in run.ran] == [1, 1]  # the same trial twice: no hot swap in between
    assert "budget of 1 spent" in run.status.next_why  # the extension did not count as a trial


def test_a_campaign_already_running_elsewhere_is_refused_and_nothing_runs(tmp_path):
    from smatui.store.locks import campaign_in_use

    cp.new_campaign("twice", tmp_path, grid="140", controllers=["C2"], cycles=2)
    with campaign_in_use(tmp_path, "twice"):  # another `campaign run twice`, still going
        with pytest.raises(cp.CampaignError, match="campaign twice is being run by another program"):
            cp.run_campaign(tmp_path, "twice")
    assert not (tmp_path / "twice").exists() or not list((tmp_path / "twice").glob("*.h5"))
    assert cp.run_campaign(tmp_path, "twice").status.finished  # once it has stopped, the campaign runs


def test_a_trial_whose_bundle_is_in_use_is_refused_before_heating(tmp_path):
    cp.new_campaign("busy", tmp_path, grid="140", controllers=["C2"], cycles=2)
    bundle = cp.load_plan(tmp_path, "busy").trials[0].bundle
    with BundleRegistry(tmp_path).bundle_in_use(bundle):  # e.g. a `smatui run --bundle` of the same bundle
        with pytest.raises(cp.CampaignError, match=f"trial 1: bundle {bundle} is in use by another run"):
            cp.run_campaign(tmp_path, "busy")
    assert not list(tmp_path.rglob("*.h5"))


def test_a_full_disk_while_saving_the_plan_keeps_the_old_plan_and_says_so(tmp_path, monkeypatch):
    import errno
    import os

    cp.new_campaign("full", tmp_path, adaptive=True)
    path = tmp_path / "full.campaign.toml"
    before = path.read_bytes()
    plan = cp.load_plan(tmp_path, "full")
    plan.add_trial("C1", 100.0, "adaptive", "seed temperature 100 degC")

    def no_space(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", no_space)  # the one save_plan (campaign/plan.py) calls
    with pytest.raises(cp.CampaignError, match="No space left on device.*the plan as it was before is unchanged"):
        cp.save_plan(plan, tmp_path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full.campaign.toml"]  # no temporary file left
