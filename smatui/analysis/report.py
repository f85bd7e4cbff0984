"""Fatigue report over trials: decay fit per trial, F_inf against T_SET, maximum-life temperature.

``analyse`` does the numbers; ``render_text``, ``to_json`` and ``write_report`` present them.
Inputs are plain ``TrialRecord``s, so sessions, per-cycle CSVs and tests all feed the same code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from smatui.analysis import maxlife
from smatui.analysis.cycles import OutlierRule, cycle_maxima, maxima_arrays, removed_by_cycle
from smatui.analysis.fits import MIN_CYCLES, DecayFit, fit_decay

GENERATORS = ("C1", "C2")  # always present in the JSON; other names found in the data are added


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


def record_from_samples(session: str, bundle: str | None, controller: str, t_set_c: float, t_s, temp_c, force_n,
                        cycle, phase, *, outliers: OutlierRule = OutlierRule()) -> TrialRecord:
    """Glue for a session's samples: per-cycle maxima by the paper's windows, as a TrialRecord."""
    results = cycle_maxima(t_s, temp_c, force_n, cycle, phase, controller=controller, t_set_c=t_set_c,
                           outliers=outliers)
    cycles, f_max = maxima_arrays(results)
    return TrialRecord(session, bundle, controller.strip().upper(), float(t_set_c), cycles, f_max,
                       removed_by_cycle(results))


@dataclass(frozen=True, eq=False)
class TrialAnalysis:
    record: TrialRecord
    fit: DecayFit


@dataclass(frozen=True, eq=False)
class Report:
    trials: list[TrialAnalysis]
    max_life: maxlife.MaxLifeResult
    selection: str
    ci: str
    notes: list[str] = field(default_factory=list)


OUTLIER_TEXT = ("within each cycle's window, a sample is removed when it lies more than 5 robust standard deviations "
                "(1.4826 x MAD, at least 0.01 N) from the rolling median of 7 samples; the worst is removed first and the "
                "rule repeated (smatui.analysis.cycles.OutlierRule).")

SELECTION_TEXT = {
    "rmse": "lower RMSE (the paper's rule)",
    "aicc": "lower AICc (penalises the double model's two extra parameters)",
}
RULE_TEXT = ("Maximum-life temperature: for each generator, the lowest T_SET that no higher T_SET improves on by "
             "more than max(tolerance, 95 % uncertainty of the difference), tolerance = max({abs:g} N, {rel:g} % of "
             "the largest F_inf); a generator still rising at its highest T_SET has none. Recommended: the lower of "
             "the generators' points.")


def analyse(trials: list[TrialRecord], selection: str = "rmse", *, ci: str = "covariance",
            min_cycles: int = MIN_CYCLES, tol_abs_n: float = maxlife.TOL_ABS_N,
            tol_rel: float = maxlife.TOL_REL) -> Report:
    """Fit every trial, then find the maximum-life temperature per generator and overall."""
    ordered = sorted(trials, key=lambda r: (r.controller, r.t_set_c, r.bundle or "", r.session))
    analysed = [TrialAnalysis(r, fit_decay(r.cycles, r.f_max_n, selection=selection, ci=ci, min_cycles=min_cycles))
                for r in ordered]
    by_gen: dict[str, list[TrialAnalysis]] = {}
    for ta in analysed:
        by_gen.setdefault(ta.record.controller, []).append(ta)
    points = {}
    for gen, tas in by_gen.items():
        good = [ta for ta in tas if ta.fit.ok]
        points[gen] = maxlife.long_life_points([ta.record.t_set_c for ta in good], [ta.fit.f_inf_n for ta in good],
                                               [ta.fit.f_inf_ci_n for ta in good])
    result = maxlife.max_life_temperature(points, tol_abs_n=tol_abs_n, tol_rel=tol_rel)
    notes = [RULE_TEXT.format(abs=tol_abs_n, rel=tol_rel * 100)]
    return Report(analysed, result, selection, ci, notes)


# ---------------------------------------------------------------- text and JSON

def _fit_cell(fit: DecayFit) -> tuple[str, str, str]:
    if not fit.ok:
        return ("none", "-", "-")
    lo, hi = fit.f_inf_ci_n
    return (fit.model, f"{fit.f_inf_n:.3f} [{lo:.3f}, {hi:.3f}]", f"{fit.rmse_n:.4f}")


def render_text(report: Report) -> str:
    """Terminal table (one row per trial), per-generator inflection points and the recommendation."""
    head = ("Session", "Bundle", "Gen", "T_SET C", "Cycles", "Fit", "F_inf N [95% CI]", "RMSE N", "Outl.", "Note")
    rows = []
    for ta in report.trials:
        r, f = ta.record, ta.fit
        model, finf, rmse = _fit_cell(f)
        note = f.message if not f.ok else ("rate at bound" if "lower bound (time" in f.message else "")
        rows.append((r.session, r.bundle or "-", r.controller, f"{r.t_set_c:g}", str(f.n_cycles), model, finf, rmse,
                     str(r.n_removed), note))
    widths = [max(len(h), *(len(row[i]) for row in rows)) if rows else len(h) for i, h in enumerate(head)]
    right = {3, 4, 7, 8}

    def line(cells):
        return "  ".join(c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths))).rstrip()

    out = [line(head), line(["-" * w for w in widths])] + [line(row) for row in rows]
    if not rows:
        out.append("(no trials)")
    out.append("")
    out.append(f"Fit selection: {SELECTION_TEXT[report.selection]}; F_inf = c, 95 % interval from the "
               f"{'fit covariance' if report.ci == 'covariance' else 'residual bootstrap'}.")
    for g in report.max_life.generators.values():
        out.append("  " + g.message)
    ml = report.max_life
    out.append(("RECOMMENDED maximum-life temperature: " + f"{ml.recommended_c:g} degC") if ml.recommended_c is not None
               else "No maximum-life temperature can be recommended.")
    out.append("  " + ml.message)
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
        trials.append({
            "session": r.session, "bundle": r.bundle, "controller": r.controller, "t_set_c": r.t_set_c,
            "cycles": f.n_cycles,
            "fit": {"model": f.model, "params": f.params, "rmse_n": f.rmse_n, "f_inf_n": f.f_inf_n,
                    "f_inf_ci_n": list(f.f_inf_ci_n) if f.f_inf_ci_n else None,
                    "status": f.status, "message": f.message, "selection": f.selection, "ci_method": f.ci_method},
            "outliers_removed": r.n_removed,
            # sample indices (rows of the session's samples) the outlier rule removed, per cycle
            "outlier_samples": {str(c): list(idx) for c, idx in sorted((r.removed or {}).items()) if idx},
        })
    ml = report.max_life
    temps = {g: None for g in GENERATORS}
    temps.update({name: g.t_c for name, g in ml.generators.items()})
    temps["recommended"] = ml.recommended_c
    detail = {"recommended_from": ml.recommended_from, "message": ml.message, "rule": report.notes[0],
              "generators": {name: {"status": g.status, "t_c": g.t_c, "message": g.message, "tol_n": g.tol_n,
                                    "points": [{"t_set_c": p.t_set_c, "f_inf_n": p.f_inf_n,
                                                "half_width_n": p.half_width_n, "n_trials": p.n_trials}
                                               for p in g.points]}
                             for name, g in ml.generators.items()}}
    return _clean({"trials": trials, "max_life_temperature_c": temps, "max_life": detail,
                   "selection": report.selection, "ci_method": report.ci})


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
            label = f"{r.t_set_c:g} °C" + ("" if f.ok else " (no fit)")
            ax.plot(v, y, "o", ms=2.5, color=col, alpha=0.55, label=label)
            if f.ok and v.size:
                vv = np.linspace(max(1.0, np.nanmin(v)), np.nanmax(v), 200)
                ax.plot(vv, f.predict(vv), "-", lw=1.6, color=col)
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
        ax.errorbar(t, f, yerr=np.vstack((f - lo, hi - f)), fmt=marker + "-", color=col, capsize=3, ms=5, lw=1,
                    label=gen)
        g = report.max_life.generators.get(gen)
        if g is not None and g.t_c is not None:
            fy = next(p.f_inf_n for p in g.points if p.t_set_c == g.t_c)
            ax.plot([g.t_c], [fy], marker, ms=13, mfc="none", mec=col, mew=1.5, label=f"{gen} inflection {g.t_c:g} °C")
    rec = report.max_life.recommended_c
    if rec is not None:
        ax.axvline(rec, color="tab:green", ls="--", lw=1.5, label=f"recommended {rec:g} °C")
    ax.set_xlabel("T_SET (°C)")
    ax.set_ylabel(r"$F_{max}^{\infty} = c$ (N)")
    ax.set_title("Predicted long-life force against limit temperature")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no trial with a fit", ha="center", va="center", transform=ax.transAxes)
    fig.savefig(path, dpi=110)


def render_markdown(report: Report) -> str:
    ml = report.max_life
    lines = ["# SMA fatigue report", ""]
    if ml.recommended_c is not None:
        lines += [f"**Recommended maximum-life temperature: {ml.recommended_c:g} °C** (from {ml.recommended_from}).", ""]
    else:
        lines += ["**No maximum-life temperature can be recommended.**", ""]
    lines += [ml.message + ".", ""]
    lines += ["| Session | Bundle | Generator | T_SET (°C) | Cycles | Fit | F_inf (N) [95 % CI] | RMSE (N) | Outliers removed | Note |",
              "|---|---|---|---:|---:|---|---|---:|---:|---|"]
    for ta in report.trials:
        r, f = ta.record, ta.fit
        model, finf, rmse = _fit_cell(f)
        note = f.message.replace("|", "/")
        lines.append(f"| {r.session} | {r.bundle or '-'} | {r.controller} | {r.t_set_c:g} | {f.n_cycles} | {model} | "
                     f"{finf} | {rmse} | {r.n_removed} | {note} |")
    lines += ["", "## Per generator", ""]
    lines += [f"- {g.message}" for g in ml.generators.values()]
    lines += ["", "## Method", "",
              f"- Fit selection: {SELECTION_TEXT[report.selection]}. Models F(v) = a·exp(−b·v) + c and "
              "F(v) = a·exp(−b·v) + d·exp(−g·v) + c; F_inf = c.",
              "- The double model competes only when both of its terms are at least 2 standard errors from zero "
              "(otherwise it is the single decay with a spare term fitted to noise).",
              f"- 95 % interval of F_inf: {'t-quantile × standard error from the fit covariance' if report.ci == 'covariance' else 'residual bootstrap percentiles'}.",
              f"- {report.notes[0]}",
              "- Outliers: " + OUTLIER_TEXT,
              "", "## Outliers removed", "",
              "Rows of each session's `samples` dataset that the outlier rule removed from a cycle's window:", ""]
    for ta in report.trials:
        removed = {c: idx for c, idx in sorted((ta.record.removed or {}).items()) if idx}
        if removed:
            cells = "; ".join(f"cycle {c}: {', '.join(map(str, idx))}" for c, idx in removed.items())
            lines.append(f"- {ta.record.session}: {cells}")
    lines += ["", "## Figures", "",
              f"![Maximum force per cycle with fitted decays]({FIG_FORCE})", "",
              f"![Long-life force against T_SET]({FIG_FINF})", ""]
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
