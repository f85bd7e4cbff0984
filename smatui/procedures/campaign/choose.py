"""The campaign's analysis and its choice of what runs next; and the simulated plant's own answer.

``campaign_status`` reads every trial's status, fits the finished trials (``analysis.report``) for the
recommendation, and chooses the next trial: the next pending one in the plan, or for an adaptive campaign the
next T_SET from ``analysis.adaptive`` (or the last trial run on with the same bundle while its decay fit has not
settled). ``plant_recommended_c`` is what the simulated plant itself says, to hold the campaign's answer against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

from ...analysis import maxlife
from ...analysis.adaptive import Answer, extension_cycles, next_temperature
from ...control.generators import make_generator
from .plan import CampaignPlan, PlannedTrial
from .status import CampaignStatus, TrialStatus, expected_trial_s, trial_status

if TYPE_CHECKING:
    from ...analysis.report import Report

ROUGH_FIT_STATUSES = ("ok", "unfinished", "imprecise")  # a converged decay fit: good enough to choose where to look
EXTENDABLE_FIT_STATUSES = ("unfinished", "imprecise")  # more cycles of the same bundle can settle these


@dataclass(frozen=True)
class _Analysis:
    report: Report | None  # over the done trials
    points: dict  # controller -> [(T_SET, F_inf, half-width)] of the settled trials (the report's points)
    rough: dict  # the same for every trial whose decay fit converged, settled or not (adaptive choices)
    fits: dict = field(default_factory=dict)  # the trial's first session (str) -> its DecayFit


def _analysis(sessions_dir, plan: CampaignPlan, statuses: list[TrialStatus]) -> _Analysis:
    """The report over the campaign's finished trials, with its points per generator."""
    from ...analysis.report import analyse
    from ...analysis.sessions import load_trials

    paths = [p for t in statuses if t.state == "done" for p in t.sessions]
    if not paths:
        return _Analysis(None, {}, {})
    trials, _skipped, _others = load_trials(paths)
    report = analyse(trials)
    points: dict[str, list[tuple[float, float, float]]] = {}
    rough: dict[str, list[tuple[float, float, float]]] = {}
    fits = {str(ta.record.session): ta.fit for ta in report.trials}
    for ta in report.trials:
        fit = ta.fit
        if fit.status not in ROUGH_FIT_STATUSES or fit.f_inf_n is None or not fit.f_inf_ci_n:
            continue
        lo, hi = fit.f_inf_ci_n
        if not all(math.isfinite(x) for x in (fit.f_inf_n, lo, hi)):
            continue
        point = (ta.record.t_set_c, fit.f_inf_n, (hi - lo) / 2.0)
        rough.setdefault(ta.record.controller, []).append(point)
        if fit.ok:
            points.setdefault(ta.record.controller, []).append(point)
    return _Analysis(report, {g: sorted(v) for g, v in points.items()}, {g: sorted(v) for g, v in rough.items()}, fits)


def _long_life_points(points: list) -> tuple[maxlife.LongLifePoint, ...]:
    return maxlife.long_life_points(
        [p[0] for p in points], [p[1] for p in points], [(p[1] - p[2], p[1] + p[2]) for p in points]
    )


def adaptive_controller(plan: CampaignPlan, t_set_c: float) -> str:
    """The generator of an adaptive campaign's trials: the allowed one with the shorter expected cycle."""
    return min(plan.controllers, key=lambda c: make_generator(c, t_set_c, 1).expected_cycle_s())


def campaign_status(
    sessions_dir, plan: CampaignPlan, *, choose_next: bool = True, analyse: bool = True
) -> CampaignStatus:
    """Where the campaign stands; ``analyse=False`` skips the fits (no recommendation; adaptive choices need them)."""
    statuses = [trial_status(sessions_dir, plan, t) for t in plan.trials]
    an = _analysis(sessions_dir, plan, statuses) if analyse or plan.adaptive else _Analysis(None, {}, {})
    report = an.report
    if report is None:
        answer = Answer(None, None, "no finished trial yet" if analyse or plan.adaptive else "not analysed")
    else:
        ci = report.recommended_ci_c
        answer = Answer(
            report.max_life.recommended_c,
            (float(ci[0]), float(ci[1])) if ci else None,
            report.max_life.message,
            report.curve.status if report.curve is not None else "",
        )
    pending = [s for s in statuses if s.state != "done"]
    nxt, why = (pending[0].trial, _pending_why(pending[0])) if pending else (None, "every planned trial is done")
    if nxt is None and plan.adaptive and choose_next:
        gen = adaptive_controller(plan, plan.rule.seeds_c[0])
        tested = [t.t_set_c for t in plan.trials]
        choice = next_temperature(tested, _long_life_points(an.rough.get(gen, [])), plan.rule, answer)
        why = choice.why
        extended = None if choice.done else _extension(plan, statuses[-1] if statuses else None, an)
        if extended is not None:
            nxt, why = extended, extended.extended_why
        elif choice.t_set_c is not None:
            ctrl = adaptive_controller(plan, choice.t_set_c)
            nxt = PlannedTrial(
                len(plan.trials) + 1,
                ctrl,
                choice.t_set_c,
                plan.bundle_for(len(plan.trials) + 1, ctrl, choice.t_set_c),
                "adaptive",
                choice.why,
            )
    spent = sum(s.rig_s for s in statuses)
    left = sum(
        expected_trial_s(s.trial.controller, s.trial.t_set_c, s.cycles_planned - s.cycles_completed)
        for s in pending
        if s.cycles_completed < s.cycles_planned
    )
    if nxt is not None and not pending:
        done_before = statuses[nxt.index - 1].cycles_completed if nxt.index <= len(statuses) else 0
        left += expected_trial_s(nxt.controller, nxt.t_set_c, nxt.planned_cycles(plan.cycles) - done_before)
    return CampaignStatus(
        plan, statuses, nxt, why, spent, left, answer.recommended_c, answer.ci_c, answer.message, an.points
    )


def _pending_why(st: TrialStatus) -> str:
    if st.state == "damaged":
        return f"its session cannot be read: {st.reason}"
    if st.state == "extended":
        return st.trial.extended_why or "run on: its decay had not settled"
    return "resume where it stopped" if st.sessions else "next in the plan"


def _extension(plan: CampaignPlan, last: TrialStatus | None, an: _Analysis) -> PlannedTrial | None:
    """The campaign's last trial, run on for more cycles, when it just ended unsettled and can (adaptive rule)."""
    if last is None or last.state != "done" or last.stopped_early or not last.sessions:
        return None
    fit = an.fits.get(str(last.sessions[0]))
    if fit is None or fit.status not in EXTENDABLE_FIT_STATUSES:
        return None
    t = last.trial
    total = extension_cycles(last.cycles_completed, t.planned_cycles(plan.cycles), plan.cycles, plan.rule)
    if total is None:
        return None
    why = (
        f"run trial {t.index} on with the same bundle until its decay fit settles, at most to {total} cycles: "
        f"it had not settled after {last.cycles_completed} ({fit.status})"
    )
    return replace(t, cycles=total, extended_why=why)


def plant_recommended_c(status: CampaignStatus) -> float | None:
    """The simulated plant's own answer over the campaign's tested range (needs the analysis' plant curve)."""
    try:
        from ...rig.plant import PlantParams
        from ..demo import plant_recommended_c as plant_answer  # from the maximum-life analysis work
    except ImportError:
        return None
    temps = [t.trial.t_set_c for t in status.trials]
    if not temps:
        return None
    value, _tol = plant_answer(PlantParams(), min(temps), max(temps))
    return value if value is None or math.isfinite(value) else None
