"""run_campaign's hooks for a front end that runs trials itself: ``run_one`` and ``should_stop``."""

from functools import partial

from smatui.control.listener import RunListener
from smatui.procedures import campaign as cp


class StopInCycle(RunListener):
    """Asks the loop to stop (as the TUI's abort does) once cycle ``n`` has ended."""

    def __init__(self, n: int) -> None:
        self.n, self.loop = n, None

    def on_loop(self, loop) -> None:
        self.loop = loop

    def on_cycle(self, summary) -> None:
        if summary.cycle == self.n:
            self.loop.request_stop("aborted by operator")


def test_should_stop_ends_the_campaign_before_the_next_trial_and_a_new_run_goes_on(tmp_path):
    cp.new_campaign("hk", tmp_path, grid="120,160", controllers=["C2"], cycles=2, seed=1)
    asked = []

    def stop_after_first() -> bool:
        asked.append(1)
        return len(asked) > 1

    run = cp.run_campaign(tmp_path, "hk", run_one=cp.run_job, should_stop=stop_after_first)
    assert [o["index"] for o in run.ran] == [1] and run.stopped_for.startswith("stopped by the operator")
    assert [t.state for t in run.status.trials] == ["done", "planned"]
    run = cp.run_campaign(tmp_path, "hk")
    assert [o["index"] for o in run.ran] == [2] and run.status.finished


def test_a_listener_passed_through_run_one_stops_the_trial_and_the_next_run_resumes_it(tmp_path):
    cp.new_campaign("ab", tmp_path, grid="120", controllers=["C2"], cycles=4, seed=1)
    run = cp.run_campaign(tmp_path, "ab", run_one=partial(cp.run_job, listener=StopInCycle(2)))
    assert run.ran[0]["status"] == "aborted" and run.stopped_for.startswith("stopped by the operator")
    assert run.status.trials[0].state == "aborted" and run.status.trials[0].cycles_completed == 2
    run = cp.run_campaign(tmp_path, "ab")
    assert run.ran[0]["cycles"] == 4 and run.status.finished
    assert len(run.status.trials[0].sessions) == 2  # the first piece and the resumed one


def test_a_real_rig_trial_is_a_run_service_session_that_asks_the_interlock_under_its_bundle_lock(tmp_path):
    """Each trial asks the interlock again in its own session (the real rig heats only a checked bundle, else
    with who and why), records the override in the session and its outcome in the bundle's history."""
    import pytest

    from smatui.core.clock import VirtualClock
    from smatui.procedures.interlocks import Override
    from smatui.rig.sim import SimulatedRig
    from smatui.store.bundles import BundleRegistry
    from smatui.store.session import read_session

    cp.new_campaign("real", tmp_path, grid="120", controllers=["C2"], cycles=2, seed=1)
    clock = VirtualClock()
    rig = SimulatedRig(clock)  # stands in for the board: the trial's rig kind is serial

    def on_the_stand_in(job):
        return cp.run_job(job, rig=rig, clock=clock)

    with pytest.raises(cp.CampaignError, match="trial 1: a campaign trial on the real rig is refused"):
        cp.run_campaign(tmp_path, "real", rig="serial", run_one=on_the_stand_in)
    assert not list(tmp_path.rglob("*.h5"))  # refused before heating
    run = cp.run_campaign(
        tmp_path, "real", rig="serial", run_one=on_the_stand_in, override=Override("J. Smith", "checks by hand")
    )
    rig.close()
    (out,) = run.ran
    assert out["status"] == "completed" and out["cycles"] == 2 and "warning" not in out
    session = read_session(out["session"])
    assert session.meta("override")["who"] == "J. Smith" and session.meta("campaign") == "real"
    record = BundleRegistry(tmp_path).get(run.status.trials[0].trial.bundle)
    assert out["session"] in record.sessions and record.cycles_done == 2
