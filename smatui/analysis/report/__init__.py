"""Fatigue report over trials: decay fit per trial, F_inf against T_SET, maximum-life temperature.

``analyse`` does the numbers (here); ``render_text``, ``to_json`` and ``write_report`` present them
(``render.py``, with the figures in ``figures.py``); the trial record and the report are ``model.py``'s.
Inputs are plain ``TrialRecord``s, so sessions, per-cycle CSVs and tests all feed the same code.
"""

from __future__ import annotations

from .. import maxlife, maxlife_curve
from ..fits import MIN_CYCLES, fit_decay
from .figures import FIG_FINF, FIG_FORCE, finf_figure
from .model import (
    CI_TEXT_BOOTSTRAP,
    CI_TEXT_COVARIANCE,
    CURVE_RULE_TEXT,
    CYCLE_OUTLIER_TEXT,
    GENERATORS,
    OUTLIER_TEXT,
    RULE_TEXT,
    RULES,
    SELECTION_TEXT,
    STATUS_TEXT,
    Report,
    TrialAnalysis,
    TrialRecord,
    _half_width,
    fit_settled,
    record_from_samples,
)
from .render import render_markdown, render_text, to_json, write_report

__all__ = [
    "CI_TEXT_BOOTSTRAP",
    "CI_TEXT_COVARIANCE",
    "CURVE_RULE_TEXT",
    "CYCLE_OUTLIER_TEXT",
    "FIG_FINF",
    "FIG_FORCE",
    "GENERATORS",
    "MIN_CYCLES",
    "OUTLIER_TEXT",
    "RULES",
    "RULE_TEXT",
    "SELECTION_TEXT",
    "STATUS_TEXT",
    "Report",
    "TrialAnalysis",
    "TrialRecord",
    "analyse",
    "finf_figure",
    "fit_decay",
    "fit_settled",
    "record_from_samples",
    "render_markdown",
    "render_text",
    "to_json",
    "write_report",
]


def analyse(
    trials: list[TrialRecord],
    selection: str = "rmse",
    *,
    ci: str = "covariance",
    min_cycles: int = MIN_CYCLES,
    tol_abs_n: float = maxlife.TOL_ABS_N,
    tol_rel: float = maxlife.TOL_REL,
    rule: str = "curve",
    n_boot: int = maxlife_curve.N_BOOT,
) -> Report:
    """Fit every trial, then find the maximum-life temperature by ``rule`` ('curve' or 'paper')."""
    if rule not in RULES:
        raise ValueError(f"rule must be one of {RULES}, not {rule!r}")
    ordered = sorted(trials, key=lambda r: (r.controller, r.t_set_c, r.bundle or "", r.session))
    analysed = [
        TrialAnalysis(r, fit_decay(r.cycles, r.f_max_n, selection=selection, ci=ci, min_cycles=min_cycles))
        for r in ordered
    ]
    by_gen: dict[str, list[TrialAnalysis]] = {}
    for ta in analysed:
        by_gen.setdefault(ta.record.controller, []).append(ta)
    points = {}
    for gen, tas in by_gen.items():
        good = [ta for ta in tas if fit_settled(ta.fit)]
        points[gen] = maxlife.long_life_points(
            [ta.record.t_set_c for ta in good], [ta.fit.f_inf_n for ta in good], [ta.fit.f_inf_ci_n for ta in good]
        )
    paper = maxlife.max_life_temperature(points, tol_abs_n=tol_abs_n, tol_rel=tol_rel)
    unsettled = tuple(
        ta.record.session for ta in analysed if getattr(ta.fit, "f_inf_n", None) is not None and not fit_settled(ta.fit)
    )
    if rule == "paper":
        return Report(
            analysed,
            paper,
            selection,
            ci,
            [RULE_TEXT.format(abs=tol_abs_n, rel=tol_rel * 100)],
            rule,
            None,
            paper,
            unsettled,
        )
    settled = [ta for ta in analysed if fit_settled(ta.fit)]
    joint = maxlife_curve.fit_curve(_curve_trials(settled), tol_abs_n=tol_abs_n, tol_rel=tol_rel, n_boot=n_boot)
    gens = {}
    for gen, pts in sorted(points.items()):
        mine = _curve_trials([ta for ta in settled if ta.record.controller == gen])
        own = maxlife_curve.fit_curve(mine, tol_abs_n=tol_abs_n, tol_rel=tol_rel, n_boot=0)
        status = own.status  # ok, still_rising, too_few_trials or no_fit
        msg = (
            f"{gen}: its own curve's plateau starts at {own.recommended_c:g} degC"
            if own.recommended_c is not None
            else f"{gen}: {own.message}"
        )
        gens[gen] = maxlife.GeneratorLimit(gen, status, own.recommended_c, msg, pts, own.tol_n)
    used = "+".join(sorted({tr.controller for tr in joint.trials})) or None
    message = joint.message if joint.recommended_c is not None else "no maximum-life temperature: " + joint.message
    if unsettled:
        message += f"; left out as unsettled: {', '.join(unsettled)}"
    result = maxlife.MaxLifeResult(gens, joint.recommended_c, f"{used} curve" if used else None, message)
    notes = [
        CURVE_RULE_TEXT.format(
            d=maxlife_curve.KNEE_SMOOTH_C,
            tau=maxlife_curve.TAU_N,
            abs=tol_abs_n,
            loss=maxlife_curve.LOSS,
            rel=tol_rel * 100,
            nboot=n_boot,
            z=maxlife_curve.SUSPECT_Z,
        )
    ]
    return Report(analysed, result, selection, ci, notes, rule, joint, paper, unsettled)


def _curve_trials(tas: list[TrialAnalysis]) -> list[maxlife_curve.CurveTrial]:
    return [
        maxlife_curve.CurveTrial(
            ta.record.session, ta.record.controller, ta.record.t_set_c, ta.fit.f_inf_n, _half_width(ta.fit)
        )
        for ta in tas
    ]
