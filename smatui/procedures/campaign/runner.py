"""Running a campaign: one trial as a job (``run_job``), and ``run_campaign``, which runs the next trials.

On the simulated rig the campaign runs every trial it can (independent grid trials in parallel worker
processes); on a real rig it runs one trial and stops for the hot swap: "fit bundle X next". Each trial is a
``run_service.RunSession`` (in the worker process that runs it): it holds its bundle's run lock, asks the
interlock, chooses the model and records its outcome with the bundle's simulated aging, as ``smatui run``; the
campaign holds its own lock, so no trial runs twice at once.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from contextlib import ExitStack
from dataclasses import dataclass
from functools import partial
from pathlib import Path

from ...analysis.stopping import StopRule, extension_rule
from ...control.listener import RunListener
from ...store.locks import campaign_in_use
from ...store.session import SessionError
from .. import bench
from ..fatigue import TrialSpec
from ..interlocks import Override
from ..resume import resume_point
from ..run_service import RunExtras, RunOutcome, RunPlan, RunSession, prepare_run
from .choose import campaign_status
from .plan import CampaignError, CampaignPlan, PlannedTrial, load_plan, save_plan, trial_dir
from .status import CampaignStatus, TrialStatus, next_piece_path


@dataclass(frozen=True)
class TrialJob:
    """Everything one trial needs, picklable for a worker process."""

    sessions_dir: str
    plan_name: str
    trial: PlannedTrial
    cycles: int
    seed: int
    rig: str
    speed: object  # None / 'max' / float
    port: str | None
    stop_rule: StopRule | None
    session_path: str
    resume_from: str | None
    override: Override | None = None  # a real rig's interlock answered by the technician (who and why)


#: The interlock's name for what a campaign trial heats.
TRIAL_HEATS = "a campaign trial"


def sim_bundle_key(bundle: str, seed: int) -> str:
    """The simulated bundle a trial gets: its own draw, set by the campaign's seed."""
    return f"{bundle}@seed{seed}"


def run_job(
    job: TrialJob,
    *,
    rig=None,
    clock=None,
    listener: RunListener | None = None,
    extra_metadata: dict | None = None,
) -> dict:
    """Run (or resume) one campaign trial through the run service; returns what the parent shows. Heaters are
    off when it returns.

    The trial holds its bundle's run lock, asks the interlock (``job.override`` answers a refusal on a real rig),
    chooses the model (the bundle's accepted calibration, else the rig's nominal model, else the paper's), runs a
    ``RunSession`` and records the outcome in the bundle's history with the rig's simulated aging, all under the
    lock. The TUI passes the rig it holds open (``rig`` and ``clock``: used as they are and left open, the bundle
    already fitted) and a ``listener`` that can stop the trial's loop; ``extra_metadata`` goes into the session.
    Without a rig the job opens its own, as the CLI and the worker processes do.
    """
    from ...store.bundles import BundleRegistry

    registry = BundleRegistry(job.sessions_dir)
    try:
        hold = bench.hold_bundle(registry, job.trial.bundle)  # one run per bundle, as `smatui run`
    except bench.BenchError as exc:
        raise CampaignError(f"trial {job.trial.index}: {exc}") from None
    with hold:
        plan = _plan(job, registry)  # a refusal is said before any port is opened
        own_rig = rig is None
        if own_rig:
            clock = bench.make_clock(job.rig, job.speed)
            rig = bench.open_rig(
                job.rig, clock, seed=job.seed, port=job.port, bundle=sim_bundle_key(job.trial.bundle, job.seed)
            )
        try:
            extras = RunExtras(
                stop_rule=job.stop_rule,
                metadata={**(extra_metadata or {}), "campaign": job.plan_name, "campaign_trial": job.trial.index},
            )
            session = RunSession(
                plan.on_rig(rig),
                registry,
                rig,
                clock,
                Path(job.session_path),
                hold=hold,
                shared_rig=not own_rig,
                extras=extras,
            )
            dead = session.record_dead_run()  # a killed piece's cycles count once, as `smatui run --resume`
            outcome = session.run(listener)
        finally:
            if own_rig:
                rig.close()
    return _outcome(job, plan, outcome, dead)


def _plan(job: TrialJob, registry) -> RunPlan:
    """The run service's plan of the trial (a resumed one goes on from its last piece); CampaignError when the
    interlock refuses it."""
    point = resume_point(job.resume_from, extend_to=job.cycles) if job.resume_from else None
    if point is not None:
        spec = point.resumed_spec()
    else:
        spec = TrialSpec(job.trial.controller, job.trial.t_set_c, job.cycles, job.trial.bundle, seed=job.seed)
    plan = prepare_run(spec, registry, rig_kind=job.rig, override=job.override, resume=point, what=TRIAL_HEATS)
    if plan.refusal is not None:
        raise CampaignError(f"trial {job.trial.index}: {plan.refusal}")
    return plan


def _outcome(job: TrialJob, plan: RunPlan, outcome: RunOutcome, dead_problem: str = "") -> dict:
    result = outcome.result
    before = plan.resume.cycles_done if plan.resume is not None else 0
    out = {
        "index": job.trial.index,
        "session": str(outcome.path),
        "status": str(result.status),
        "reason": result.reason,
        "cycles_new": result.cycles_completed,
        "cycles": before + result.cycles_completed,
    }
    problem = outcome.registry_problem or dead_problem
    if problem:
        out["warning"] = problem  # the session file is safe; the history is not
    return out


@dataclass
class CampaignRun:
    status: CampaignStatus
    ran: list[dict]
    stopped_for: str  # '' when finished; else why it stopped (hot swap, a failed trial)


def _job(sessions_dir, plan: CampaignPlan, st: TrialStatus, rig: str, speed, port, override=None) -> TrialJob:
    resume_from = str(st.sessions[-1]) if st.sessions else None
    # A trial run on past its plan ends as soon as its decay fit settles (stopping.extension_rule).
    rule = extension_rule(plan.cycles) if st.trial.cycles is not None else plan.stop_rule()
    return TrialJob(
        str(sessions_dir),
        plan.name,
        st.trial,
        st.trial.planned_cycles(plan.cycles),
        plan.seed,
        rig,
        speed,
        port,
        rule,
        str(next_piece_path(sessions_dir, plan, st.trial)),
        resume_from,
        override,
    )


def run_campaign(
    sessions_dir,
    name: str,
    *,
    rig: str = "sim",
    speed=None,
    port: str | None = None,
    workers: int = 1,
    on_trial: Callable[[dict], None] | None = None,
    run_one: Callable[[TrialJob], dict] | None = None,
    should_stop: Callable[[], bool] | None = None,
    override: Override | None = None,
) -> CampaignRun:
    """Run the campaign's next trials: all of them on the simulated rig, one (then the hot swap) on a real rig.

    ``run_one`` runs each trial instead of ``run_job`` (the TUI: in its own thread, on its rig, with a listener
    that can stop the loop); trials then run one at a time. ``should_stop`` is asked before each trial: when it
    says yes the campaign stops there, as after an operator's abort, and the next run goes on from it.
    ``override`` (who and why) answers the interlock of a real rig's trial on a bundle whose checks have not
    passed: each trial asks it again, under its bundle's lock. A second run of the same campaign while this one
    runs is refused (CampaignError): it would run the same trial twice.
    """
    with ExitStack() as held:
        try:
            held.enter_context(campaign_in_use(sessions_dir, name))
        except SessionError as exc:
            raise CampaignError(str(exc)) from None
        where = partial(_job, rig=rig, speed=speed, port=port, override=override)
        return _run_campaign(sessions_dir, name, rig, where, workers, on_trial, run_one, should_stop)


def _run_campaign(sessions_dir, name, rig, where, workers, on_trial, run_one, should_stop) -> CampaignRun:
    plan = load_plan(sessions_dir, name)
    ran: list[dict] = []

    def finished(out: dict) -> None:
        ran.append(out)
        if on_trial is not None:
            on_trial(out)

    while True:
        status = campaign_status(sessions_dir, plan, analyse=False)  # grid campaigns are analysed once, at the end
        pending = [s for s in status.trials if s.state != "done"]
        if not pending and status.next_trial is not None:  # adaptive: the rule chose the next trial
            t = status.next_trial
            if t.index <= len(plan.trials):  # the last trial, run on (extended)
                plan.trials[t.index - 1] = t
            else:
                plan.add_trial(t.controller, t.t_set_c, t.chosen_by, t.why)
            save_plan(plan, sessions_dir)
            continue
        if not pending:
            return CampaignRun(campaign_status(sessions_dir, plan), ran, "")
        if rig != "sim" and ran and pending[0].trial.index != ran[-1]["index"]:  # an extension keeps the bundle
            t = pending[0].trial
            return CampaignRun(
                campaign_status(sessions_dir, plan),
                ran,
                f"fit bundle {t.bundle} next ({t.controller} at {t.t_set_c:g} degC), "
                f"then run 'smatui campaign run {plan.name}' again",
            )
        if pending[0].state == "damaged":  # neither resumed from nor run over: that would lose its cycles
            st = pending[0]
            return CampaignRun(
                campaign_status(sessions_dir, plan),
                ran,
                f"trial {st.trial.index}'s session cannot be read ({st.reason}): copy it again from a backup, "
                f"or move its files out of {trial_dir(sessions_dir, plan.name)} to run the trial again "
                "with a fresh bundle",
            )
        failed = [o for o in ran if o["status"] == "fault"]
        if failed:
            o = failed[-1]
            return CampaignRun(
                campaign_status(sessions_dir, plan),
                ran,
                f"trial {o['index']} ended in a fault ({o['reason']}): fix it, then run "
                "the campaign again (the trial resumes at its next cycle)",
            )
        if should_stop is not None and should_stop():
            return CampaignRun(
                campaign_status(sessions_dir, plan), ran, "stopped by the operator: run the campaign again to resume"
            )
        if run_one is not None:
            finished(run_one(where(sessions_dir, plan, pending[0])))
        elif rig == "sim" and not plan.adaptive and workers > 1 and len(pending) > 1:
            jobs = [where(sessions_dir, plan, s) for s in pending]
            with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
                for out in pool.map(run_job, jobs):
                    finished(out)
        else:
            finished(run_job(where(sessions_dir, plan, pending[0])))
        if ran and ran[-1]["status"] == "aborted":
            return CampaignRun(
                campaign_status(sessions_dir, plan), ran, "stopped by the operator: run the campaign again to resume"
            )
