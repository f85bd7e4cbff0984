"""Running a campaign: one trial as a job (``run_job``), and ``run_campaign``, which runs the next trials.

On the simulated rig the campaign runs every trial it can (independent grid trials in parallel worker
processes); on a real rig it runs one trial and stops for the hot swap: "fit bundle X next". Each trial holds
its bundle's run lock and the campaign its own, so no trial runs twice at once.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

from ...analysis.stopping import StopRule, extension_rule
from ...control.listener import RunListener
from ...store.locks import campaign_in_use
from ...store.session import SessionError
from ..fatigue import TrialOptions, TrialSpec, run_trial
from ..resume import resume_point, run_resumed_trial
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
    """Run (or resume) one campaign trial; returns what the parent records. Heaters are off when it returns.

    The TUI passes the rig it holds open (``rig`` and ``clock``: used as they are and left open, the bundle
    already fitted), a ``listener`` that can stop the trial's loop, and ``extra_metadata`` (an interlock's
    override). Without them the job opens its own rig, as the CLI and the worker processes do.
    """
    from ...store.bundles import BundleRegistry

    registry = BundleRegistry(job.sessions_dir)
    with ExitStack() as held:
        try:
            held.enter_context(registry.bundle_in_use(job.trial.bundle))  # one run per bundle, as `smatui run`
        except SessionError as exc:
            raise CampaignError(f"trial {job.trial.index}: {exc}") from None
        return _run_job(job, registry, rig=rig, clock=clock, listener=listener, extra_metadata=extra_metadata)


def _run_job(job: TrialJob, registry, *, rig, clock, listener, extra_metadata) -> dict:
    from .. import bench

    own_rig = rig is None
    if own_rig:
        clock = bench.make_clock(job.rig, job.speed)
        rig = bench.open_rig(
            job.rig, clock, seed=job.seed, port=job.port, bundle=sim_bundle_key(job.trial.bundle, job.seed)
        )
    try:
        # The bundle's accepted calibration (a real rig's technician calibrates each fresh bundle after the hot
        # swap), else the rig's nominal model, else the paper's.
        choice = bench.choose_model(rig, registry.get(job.trial.bundle))
        options = TrialOptions(
            model_source=choice.source,
            stop_rule=job.stop_rule,
            extra_metadata={**(extra_metadata or {}), "campaign": job.plan_name, "campaign_trial": job.trial.index},
        )
        path = Path(job.session_path)
        if job.resume_from:
            point = resume_point(job.resume_from, extend_to=job.cycles)
            result, path = run_resumed_trial(point, rig, clock, choice.model, path, options=options, listener=listener)
            cycles = point.cycles_done + result.cycles_completed
        else:
            spec = TrialSpec(job.trial.controller, job.trial.t_set_c, job.cycles, job.trial.bundle, seed=job.seed)
            result, path = run_trial(spec, rig, clock, choice.model, path, options=options, listener=listener)
            cycles = result.cycles_completed
        return {
            "index": job.trial.index,
            "session": str(path),
            "status": str(result.status),
            "reason": result.reason,
            "cycles_new": result.cycles_completed,
            "cycles": cycles,
            "sim_state": bench.bundle_state(rig),
        }
    finally:
        if own_rig:
            rig.close()


@dataclass
class CampaignRun:
    status: CampaignStatus
    ran: list[dict]
    stopped_for: str  # '' when finished; else why it stopped (hot swap, a failed trial)


def _job(sessions_dir, plan: CampaignPlan, st: TrialStatus, rig: str, speed, port) -> TrialJob:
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
    )


def _record(sessions_dir, plan: CampaignPlan, out: dict) -> None:
    from ...store.bundles import BundleRegistry

    trial = plan.trials[out["index"] - 1]
    try:
        BundleRegistry(sessions_dir).record_session(
            trial.bundle, Path(out["session"]), out["cycles_new"], trial.t_set_c, "fatigue", sim_state=out["sim_state"]
        )
    except (SessionError, OSError) as exc:
        out["warning"] = f"bundle registry not updated: {exc}"  # the session file is safe; the history is not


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
) -> CampaignRun:
    """Run the campaign's next trials: all of them on the simulated rig, one (then the hot swap) on a real rig.

    ``run_one`` runs each trial instead of ``run_job`` (the TUI: in its own thread, on its rig, with a listener
    that can stop the loop); trials then run one at a time. ``should_stop`` is asked before each trial: when it
    says yes the campaign stops there, as after an operator's abort, and the next run goes on from it.
    A second run of the same campaign while this one runs is refused (CampaignError): it would run the same
    trial twice.
    """
    with ExitStack() as held:
        try:
            held.enter_context(campaign_in_use(sessions_dir, name))
        except SessionError as exc:
            raise CampaignError(str(exc)) from None
        return _run_campaign(sessions_dir, name, rig, speed, port, workers, on_trial, run_one, should_stop)


def _run_campaign(sessions_dir, name, rig, speed, port, workers, on_trial, run_one, should_stop) -> CampaignRun:
    plan = load_plan(sessions_dir, name)
    ran: list[dict] = []

    def finished(out: dict) -> None:
        _record(sessions_dir, plan, out)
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
            finished(run_one(_job(sessions_dir, plan, pending[0], rig, speed, port)))
        elif rig == "sim" and not plan.adaptive and workers > 1 and len(pending) > 1:
            jobs = [_job(sessions_dir, plan, s, rig, speed, port) for s in pending]
            with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
                for out in pool.map(run_job, jobs):
                    finished(out)
        else:
            finished(run_job(_job(sessions_dir, plan, pending[0], rig, speed, port)))
        if ran and ran[-1]["status"] == "aborted":
            return CampaignRun(
                campaign_status(sessions_dir, plan), ran, "stopped by the operator: run the campaign again to resume"
            )
