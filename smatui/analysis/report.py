"""Fatigue report over trials: decay fit per trial, F_inf against T_SET, maximum-life temperature.

``analyse`` does the numbers; ``render_text``, ``to_json`` and ``write_report`` present them.
Inputs are plain ``TrialRecord``s, so sessions, per-cycle CSVs and tests all feed the same code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from smatui.analysis import maxlife, maxlife_curve
from smatui.analysis.cycles import OutlierRule, cycle_maxima, maxima_arrays, removed_by_cycle

from .fits import MIN_CYCLES, DecayFit, fit_decay

GENERATORS = ("C1", "C2")  # always present in the JSON; other names found in the data are added
RULES = ("curve", "paper")  # maximum-life temperature: one robust curve (default) or the paper's per-trial rule


@dataclass(frozen=True, eq=False)
class TrialRecord:
    """One fatigue trial's per-cycle maximum force.

    ``removed`` optionally maps cycle -> sample indices the outlier rule removed (for the report).
    """

    session: str
    bundle: str | None
    controller: str
    t_set_c: float
    cycles: np.ndarray
    f_max_n: np.ndarray
    removed: dict[int, tuple[int, ...]] | None = None

    @property
    def n_removed(self) -> int:
        return sum(len(v) for v in (self.removed or {}).values())


CI_TEXT_COVARIANCE = (
    "t-quantile (effective degrees of freedom) × standard error from an AR(1)-aware sandwich covariance of the fit"
)
CI_TEXT_BOOTSTRAP = "t-quantile × SD of c over a parametric AR(1) bootstrap"


def record_from_samples(
    session: str,
    bundle: str | None,
    controller: str,
    t_set_c: float,
    t_s,
    temp_c,
    force_n,
    cycle,
    phase,
    *,
    outliers: OutlierRule = OutlierRule(),
) -> TrialRecord:
    """Glue for a session's samples: per-cycle maxima by the paper's windows, as a TrialRecord."""
    results = cycle_maxima(
        t_s, temp_c, force_n, cycle, phase, controller=controller, t_set_c=t_set_c, outliers=outliers
    )
    cycles, f_max = maxima_arrays(results)
    return TrialRecord(
        session, bundle, controller.strip().upper(), float(t_set_c), cycles, f_max, removed_by_cycle(results)
    )


@dataclass(frozen=True, eq=False)
class TrialAnalysis:
    record: TrialRecord
    fit: DecayFit


@dataclass(frozen=True, eq=False)
class Report:
    trials: list[TrialAnalysis]
    max_life: maxlife.MaxLifeResult  # the chosen rule's answer, in the paper rule's shape
    selection: str
    ci: str
    notes: list[str] = field(default_factory=list)
    rule: str = "paper"
    curve: maxlife_curve.CurveResult | None = None  # rule 'curve': the fitted F_inf curve
    paper: maxlife.MaxLifeResult | None = None  # the paper rule's answer, always, for comparison
    unsettled: tuple[str, ...] = ()  # sessions whose decay has not settled: kept out of the temperature rule

    @property
    def suspect_sessions(self) -> list[str]:
        return [s.session for s in self.curve.suspects] if self.curve is not None else []

    @property
    def recommended_ci_c(self) -> tuple[float, float] | None:
        if self.curve is None or self.max_life.recommended_c is None:
            return None
        return self.curve.ci_c


def fit_settled(fit) -> bool:
    """A fit that may feed the temperature rule: a finite F_inf and, when the fit says so, a settled decay.

    Uses the fit's ``settled`` flag when it has one, else its ``status`` ('ok' is settled); a fit with
    neither counts as settled.
    """
    f_inf = getattr(fit, "f_inf_n", None)
    if f_inf is None or not math.isfinite(f_inf):
        return False
    flag = getattr(fit, "settled", None)
    if flag is not None:
        return bool(flag)
    return getattr(fit, "status", "ok") == "ok"


def _half_width(fit) -> float:
    ci = getattr(fit, "f_inf_ci_n", None)
    if not ci:
        return 0.0
    return max(0.0, (ci[1] - ci[0]) / 2.0)


OUTLIER_TEXT = (
    "within each cycle's window, a sample is removed when it lies more than 5 robust standard deviations "
    "(1.4826 x MAD, at least 0.01 N) from the rolling median of 7 samples; the worst is removed first and the "
    "rule repeated; two or more consecutive samples on one side within 50 % of the median force are a short "
    "peak and kept (smatui.analysis.cycles.OutlierRule)."
)
CYCLE_OUTLIER_TEXT = (
    "a cycle is left out of the decay fit when its F_max lies more than 5 robust standard deviations "
    "(1.4826 x MAD of the residuals, at least the cycle-to-cycle noise and 0.005 N) from a Cauchy-loss "
    "robust decay fit; if more than 15 % of the cycles would be left out, none is and the trial is "
    "'not_a_decay' (smatui.analysis.fit_outliers)."
)
STATUS_TEXT = (
    "Fit status: 'ok' (settled: the fitted decay still to come is within 2 % of F_inf and its 95 % bound "
    "within 5 %, no drift of the last third away from the fit, 95 % half-width within 5 % of F_inf); "
    "'unfinished' (rate at its bound, decay still running, or the tail drifting: more cycles needed); "
    "'no_plateau' (a trend that does not flatten); 'imprecise' (interval wider than 5 %); 'not_a_decay'; "
    "'too_few_cycles'; 'no_convergence'. Only 'ok' trials feed the temperature rule."
)

SELECTION_TEXT = {
    "rmse": "lower RMSE (the paper's rule)",
    "aicc": "lower AICc (penalises the double model's two extra parameters)",
}
CURVE_RULE_TEXT = (
    "Maximum-life temperature (rule 'curve'): one curve F_inf = P*expit((T-m)/w) - s*d*softplus((T-k)/d) "
    "(rise, plateau, fall; d = {d:g} degC) fitted to every settled trial of both generators with a robust "
    "loss ({loss}), each trial weighted by 1/sqrt(se^2 + {tau:g}^2 N^2) from its 95 % interval; "
    "recommended: the lowest T_SET from which no hotter T_SET on the curve gains more than "
    "max({abs:g} N, {rel:g} % of the curve's highest F_inf); 95 % interval from {nboot} parametric-bootstrap "
    "refits; trials more than {z:g} robust sigmas off the curve are suspects worth repeating."
)
RULE_TEXT = (
    "Maximum-life temperature: for each generator, the lowest T_SET that no higher T_SET improves on by "
    "more than max(tolerance, 95 % uncertainty of the difference), tolerance = max({abs:g} N, {rel:g} % of "
    "the largest F_inf); a generator still rising at its highest T_SET has none. Recommended: the lower of "
    "the generators' points."
)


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


# ---------------------------------------------------------------- text and JSON


def _fit_cell(fit: DecayFit) -> tuple[str, str, str]:
    if not fit.has_fit:
        return ("none", "-", "-")
    lo, hi = fit.f_inf_ci_n
    return (fit.model, f"{fit.f_inf_n:.3f} [{lo:.3f}, {hi:.3f}]", f"{fit.rmse_n:.4f}")


def _outlier_cell(ta: TrialAnalysis) -> str:
    """Samples removed inside windows, then cycles left out of the fit."""
    cycles = ta.fit.outlier_cycles
    return f"{ta.record.n_removed}/{len(cycles)}" if cycles else str(ta.record.n_removed)


def render_text(report: Report) -> str:
    """Terminal table (one row per trial), per-generator inflection points and the recommendation."""
    head = (
        "Session",
        "Bundle",
        "Gen",
        "T_SET C",
        "Cycles",
        "Fit",
        "F_inf N [95% CI]",
        "RMSE N",
        "Outl.",
        "Status",
        "Note",
    )
    rows = []
    for ta in report.trials:
        r, f = ta.record, ta.fit
        model, finf, rmse = _fit_cell(f)
        note = f.message if not f.ok else ("; ".join(m for m in f.message.split("; ") if "outlier cycle" in m))
        rows.append(
            (
                r.session,
                r.bundle or "-",
                r.controller,
                f"{r.t_set_c:g}",
                str(f.n_cycles),
                model,
                finf,
                rmse,
                _outlier_cell(ta),
                f.status,
                note,
            )
        )
    widths = [max(len(h), *(len(row[i]) for row in rows)) if rows else len(h) for i, h in enumerate(head)]
    right = {3, 4, 7, 8}

    def line(cells):
        return "  ".join(
            c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths))
        ).rstrip()

    out = [line(head), line(["-" * w for w in widths])] + [line(row) for row in rows]
    if not rows:
        out.append("(no trials)")
    out.append("")
    out.append(
        f"Fit selection: {SELECTION_TEXT[report.selection]}; F_inf = c, 95 % interval from the "
        f"{'fit covariance (AR(1)-aware)' if report.ci == 'covariance' else 'parametric AR(1) bootstrap'}."
    )
    out.append(
        "Outl. = samples removed inside windows, then (after a slash) cycles left out of the fit. " + STATUS_TEXT
    )
    for g in report.max_life.generators.values():
        out.append("  " + g.message)
    ml = report.max_life
    ci = report.recommended_ci_c
    out.append(
        (
            "RECOMMENDED maximum-life temperature: "
            + f"{ml.recommended_c:g} degC"
            + (f" (95 % interval {ci[0]:g}-{ci[1]:g} degC)" if ci else "")
        )
        if ml.recommended_c is not None
        else "No maximum-life temperature can be recommended."
    )
    out.append("  " + ml.message)
    if report.curve is not None:
        out.extend("  " + n for n in report.curve.notes)
        if report.paper is not None:
            p = report.paper
            out.append(
                "  paper rule (lowest inflection, --rule paper) for comparison: "
                + (f"{p.recommended_c:g} degC" if p.recommended_c is not None else "none")
            )
    out.append(report.notes[0])
    return "\n".join(out) + "\n"


def _clean(x):
    """JSON-safe: numpy scalars to Python, non-finite floats to None."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def to_json(report: Report) -> dict:
    """The report as one JSON-ready dict (contract: trials[...].fit and max_life_temperature_c)."""
    trials = []
    for ta in report.trials:
        r, f = ta.record, ta.fit
        trials.append(
            {
                "session": r.session,
                "bundle": r.bundle,
                "controller": r.controller,
                "t_set_c": r.t_set_c,
                "cycles": f.n_cycles,
                "fit": {
                    "model": f.model,
                    "params": f.params,
                    "rmse_n": f.rmse_n,
                    "f_inf_n": f.f_inf_n,
                    "f_inf_ci_n": list(f.f_inf_ci_n) if f.f_inf_ci_n else None,
                    "status": f.status,
                    "message": f.message,
                    "selection": f.selection,
                    "ci_method": f.ci_method,
                    # settled: the only trials the maximum-life temperature rule should use (== status 'ok')
                    "settled": f.settled,
                    "cycles_needed": f.cycles_needed,
                    "outliers": [{"cycle": c, "f_max_n": y} for c, y in zip(f.outlier_cycles, f.outlier_f_max_n)],
                    "noise": (
                        {"sd_n": f.noise.sd_n, "rho": f.noise.rho, "n_eff": f.noise.n_eff}
                        if f.noise is not None
                        else None
                    ),
                    "checks": f.checks,
                },
                "outliers_removed": r.n_removed,
                # sample indices (rows of the session's samples) the outlier rule removed, per cycle
                "outlier_samples": {str(c): list(idx) for c, idx in sorted((r.removed or {}).items()) if idx},
            }
        )
    ml = report.max_life
    temps = {g: None for g in GENERATORS}
    temps.update({name: g.t_c for name, g in ml.generators.items()})
    temps["recommended"] = ml.recommended_c
    detail = {
        "recommended_from": ml.recommended_from,
        "message": ml.message,
        "rule": report.notes[0],
        "generators": {
            name: {
                "status": g.status,
                "t_c": g.t_c,
                "message": g.message,
                "tol_n": g.tol_n,
                "points": [
                    {"t_set_c": p.t_set_c, "f_inf_n": p.f_inf_n, "half_width_n": p.half_width_n, "n_trials": p.n_trials}
                    for p in g.points
                ],
            }
            for name, g in ml.generators.items()
        },
    }
    detail["rule_name"] = report.rule
    if ml.recommended_c is None:
        detail["reason"] = ml.message
    if report.curve is not None:
        detail["curve"] = _curve_json(report.curve)
    if report.paper is not None and report.rule != "paper":
        p = report.paper
        detail["paper"] = {
            "recommended": p.recommended_c,
            "message": p.message,
            **{name: g.t_c for name, g in p.generators.items()},
        }
    ci = report.recommended_ci_c
    return _clean(
        {
            "trials": trials,
            "max_life_temperature_c": temps,
            "max_life": detail,
            "rule": report.rule,
            "recommended_ci_c": list(ci) if ci else None,
            "suspect_trials": report.suspect_sessions,
            "unsettled_trials": list(report.unsettled),
            "selection": report.selection,
            "ci_method": report.ci,
        }
    )


def _curve_json(c: maxlife_curve.CurveResult) -> dict:
    doc = {
        "status": c.status,
        "message": c.message,
        "recommended_c": c.recommended_c,
        "curve_t_c": c.curve_t_c,
        "ci_c": list(c.ci_c) if c.ci_c else None,
        "tol_n": c.tol_n,
        "params": c.params,
        "n_trials": len(c.trials),
        "n_boot": c.n_boot_used,
        "suspects": [
            {
                "session": x.session,
                "controller": x.controller,
                "t_set_c": x.t_set_c,
                "f_inf_n": x.f_inf_n,
                "predicted_n": x.predicted_n,
                "z": x.z,
            }
            for x in c.suspects
        ],
    }
    if c.t_grid_c is not None:
        keep = slice(None, None, max(1, int(round(2.0 / maxlife_curve.GRID_STEP_C))))  # every 2 degC is plenty
        doc["grid"] = {"t_set_c": c.t_grid_c[keep].round(2).tolist(), "f_inf_n": c.f_grid_n[keep].round(4).tolist()}
        if c.band_n is not None:
            doc["grid"]["band_lo_n"] = c.band_n[0][keep].round(4).tolist()
            doc["grid"]["band_hi_n"] = c.band_n[1][keep].round(4).tolist()
    return doc


# ---------------------------------------------------------------- Markdown and figures

FIG_FORCE = "force_per_cycle.png"
FIG_FINF = "f_inf_vs_t_set.png"


def _generators(report: Report) -> list[str]:
    found = sorted({ta.record.controller for ta in report.trials})
    return [g for g in GENERATORS if g in found] + [g for g in found if g not in GENERATORS] or list(GENERATORS)


def _figure_force(report: Report, path: Path) -> None:
    from matplotlib import colormaps
    from matplotlib.figure import Figure  # no pyplot: no global backend, no GUI, safe in threads

    gens = _generators(report)
    turbo = colormaps["turbo"]  # cold blue to hot red, by rank in the panel so neighbours stay distinguishable
    fig = Figure(figsize=(6.0 * len(gens), 4.6))  # fixed margins: constrained layout costs 0.1 s per report
    fig.subplots_adjust(left=0.065 / len(gens) * 2, right=0.99, bottom=0.11, top=0.93, wspace=0.04)
    axes = fig.subplots(1, len(gens), sharey=True, squeeze=False)[0]
    for ax, gen in zip(axes, gens):
        mine = sorted((t for t in report.trials if t.record.controller == gen), key=lambda t: t.record.t_set_c)
        for rank, ta in enumerate(mine):
            r, f = ta.record, ta.fit
            col = turbo(0.08 + 0.84 * rank / max(1, len(mine) - 1))
            v, y = np.asarray(r.cycles, float), np.asarray(r.f_max_n, float)
            label = f"{r.t_set_c:g} °C" + ("" if f.ok else f" ({f.status})")
            ax.plot(v, y, "o", ms=2.5, color=col, alpha=0.55, label=label)
            if f.outlier_cycles:
                ax.plot(f.outlier_cycles, f.outlier_f_max_n, "x", ms=5, color=col)
            if f.has_fit and v.size:
                vv = np.linspace(max(1.0, np.nanmin(v)), np.nanmax(v), 200)
                ax.plot(vv, f.predict(vv), "-" if f.ok else ":", lw=1.6, color=col)
        ax.set_title(f"{gen}: maximum force per cycle")
        ax.set_xlabel("cycle v")
        ax.grid(alpha=0.3)
        if mine:
            ax.legend(title="T_SET", fontsize=7, title_fontsize=8, ncol=2, loc="upper right")
        else:
            ax.text(0.5, 0.5, "no trials", ha="center", va="center", transform=ax.transAxes)
    axes[0].set_ylabel(r"$F_{max}^{v}$ (N)")
    fig.savefig(path, dpi=110)


def _figure_finf(report: Report, path: Path) -> None:
    finf_figure(report).savefig(path, dpi=110)


def finf_figure(report: Report):
    """F_inf against T_SET: the trials, and with rule 'curve' the fitted curve, its band and the suspects."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.4))
    fig.subplots_adjust(left=0.12, right=0.98, bottom=0.12, top=0.92)
    ax = fig.subplots()
    styles = {"C1": ("o", "tab:blue"), "C2": ("s", "tab:orange")}
    for i, gen in enumerate(_generators(report)):
        marker, col = styles.get(gen, ("^", f"C{i + 2}"))
        good = [ta for ta in report.trials if ta.record.controller == gen and ta.fit.ok]
        if not good:
            continue
        t = np.array([ta.record.t_set_c for ta in good])
        f = np.array([ta.fit.f_inf_n for ta in good])
        lo = np.array([ta.fit.f_inf_ci_n[0] for ta in good])
        hi = np.array([ta.fit.f_inf_ci_n[1] for ta in good])
        on_curve = report.curve is not None  # the curve is the line; points stand alone
        ax.errorbar(
            t,
            f,
            yerr=np.vstack((f - lo, hi - f)),
            fmt=marker if on_curve else marker + "-",
            color=col,
            capsize=3,
            ms=5,
            lw=1,
            label=gen,
        )
        g = report.max_life.generators.get(gen)
        if not on_curve and g is not None and g.t_c is not None:
            fy = next(p.f_inf_n for p in g.points if p.t_set_c == g.t_c)
            ax.plot([g.t_c], [fy], marker, ms=13, mfc="none", mec=col, mew=1.5, label=f"{gen} inflection {g.t_c:g} °C")
    c = report.curve
    if c is not None and c.t_grid_c is not None:
        if c.band_n is not None:
            ax.fill_between(
                c.t_grid_c, c.band_n[0], c.band_n[1], color="0.5", alpha=0.22, lw=0, label="curve, 95 % band"
            )
        ax.plot(c.t_grid_c, c.f_grid_n, "-", color="k", lw=1.8, label="fitted F_inf curve (both generators)")
        for k, sus in enumerate(c.suspects):
            ax.plot(
                [sus.t_set_c],
                [sus.f_inf_n],
                "o",
                ms=15,
                mfc="none",
                mec="tab:red",
                mew=2,
                label="suspect trial (repeat it)" if k == 0 else None,
            )
            right = sus.t_set_c > float(np.mean(c.t_grid_c[[0, -1]]))  # label inwards, so it stays on the axes
            ax.annotate(
                Path(sus.session).name.removesuffix(".h5"),
                (sus.t_set_c, sus.f_inf_n),
                xytext=(-6 if right else 6, 6),
                textcoords="offset points",
                fontsize=7,
                color="tab:red",
                ha="right" if right else "left",
            )
    rec = report.max_life.recommended_c
    if rec is not None:
        ax.axvline(rec, color="tab:green", ls="--", lw=1.5, label=f"recommended {rec:g} °C")
        ci = report.recommended_ci_c
        if ci is not None:
            ax.axvspan(ci[0], ci[1], color="tab:green", alpha=0.12, lw=0, label=f"95 % interval {ci[0]:g}-{ci[1]:g} °C")
    ax.set_xlabel("T_SET (°C)")
    ax.set_ylabel(r"$F_{max}^{\infty} = c$ (N)")
    ax.set_title("Predicted long-life force against limit temperature")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no trial with a fit", ha="center", va="center", transform=ax.transAxes)
    return fig


def render_markdown(report: Report) -> str:
    ml = report.max_life
    lines = ["# SMA fatigue report", ""]
    ci = report.recommended_ci_c
    if ml.recommended_c is not None:
        lines += [
            f"**Recommended maximum-life temperature: {ml.recommended_c:g} °C** (from {ml.recommended_from})"
            + (f", 95 % interval {ci[0]:g}-{ci[1]:g} °C." if ci else "."),
            "",
        ]
    else:
        lines += ["**No maximum-life temperature can be recommended.**", ""]
    lines += [ml.message + ".", ""]
    if report.suspect_sessions:
        lines += [
            "Suspect trials (far off the curve; repeat them with a fresh bundle): "
            + ", ".join(report.suspect_sessions)
            + ".",
            "",
        ]
    if report.curve is not None and report.paper is not None:
        p = report.paper
        lines += [
            "The paper's rule (lowest inflection, `--rule paper`) for comparison: "
            + (f"{p.recommended_c:g} °C." if p.recommended_c is not None else "none."),
            "",
        ]
    lines += [
        "| Session | Bundle | Generator | T_SET (°C) | Cycles | Fit | F_inf (N) [95 % CI] | RMSE (N) | Outliers "
        "removed | Status | Note |",
        "|---|---|---|---:|---:|---|---|---:|---:|---|---|",
    ]
    for ta in report.trials:
        r, f = ta.record, ta.fit
        model, finf, rmse = _fit_cell(f)
        note = f.message.replace("|", "/")
        status = f"**{f.status}**" if not f.ok else f.status
        lines.append(
            f"| {r.session} | {r.bundle or '-'} | {r.controller} | {r.t_set_c:g} | {f.n_cycles} | {model} | "
            f"{finf} | {rmse} | {_outlier_cell(ta)} | {status} | {note} |"
        )
    lines += ["", "## Per generator", ""]
    lines += [f"- {g.message}" for g in ml.generators.values()]
    lines += [
        "",
        "## Method",
        "",
        f"- Fit selection: {SELECTION_TEXT[report.selection]}. Models F(v) = a·exp(−b·v) + c and "
        "F(v) = a·exp(−b·v) + d·exp(−g·v) + c; F_inf = c.",
        "- The double model competes only when both of its terms are at least 2 standard errors from zero "
        "(otherwise it is the single decay with a spare term fitted to noise).",
        "- 95 % interval of F_inf: " + (CI_TEXT_COVARIANCE if report.ci == "covariance" else CI_TEXT_BOOTSTRAP) + ".",
        f"- {STATUS_TEXT}",
        "- Outlier cycles: " + CYCLE_OUTLIER_TEXT,
        f"- {report.notes[0]}",
        "- Outlier samples: " + OUTLIER_TEXT,
        "",
        "## Outliers removed",
        "",
        "Rows of each session's `samples` dataset that the outlier rule removed from a cycle's window:",
        "",
    ]
    for ta in report.trials:
        removed = {c: idx for c, idx in sorted((ta.record.removed or {}).items()) if idx}
        if removed:
            cells = "; ".join(f"cycle {c}: {', '.join(map(str, idx))}" for c, idx in removed.items())
            lines.append(f"- {ta.record.session}: {cells}")
    lines += ["", "Cycles left out of the decay fit (F_max of the cycle):", ""]
    for ta in report.trials:
        f = ta.fit
        if f.outlier_cycles:
            cells = ", ".join(f"{c} ({y:.3f} N)" for c, y in zip(f.outlier_cycles, f.outlier_f_max_n))
            lines.append(f"- {ta.record.session}: {cells}")
    lines += [
        "",
        "## Figures",
        "",
        f"![Maximum force per cycle with fitted decays]({FIG_FORCE})",
        "",
        f"![Long-life force against T_SET]({FIG_FINF})",
        "",
    ]
    return "\n".join(lines)


def write_report(report: Report, out_dir) -> list[Path]:
    """Write report.md and the two PNG figures into ``out_dir`` (created); returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md, f1, f2 = out / "report.md", out / FIG_FORCE, out / FIG_FINF
    _figure_force(report, f1)
    _figure_finf(report, f2)
    md.write_text(render_markdown(report), encoding="utf-8")
    return [md, f1, f2]
