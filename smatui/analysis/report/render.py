"""The fatigue report as text: the terminal table, the JSON document and the Markdown file (with its figures)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .. import maxlife_curve
from ..fits import DecayFit
from .figures import FIG_FINF, FIG_FORCE, figure_finf, figure_force
from .model import (
    CI_TEXT_BOOTSTRAP,
    CI_TEXT_COVARIANCE,
    CYCLE_OUTLIER_TEXT,
    GENERATORS,
    OUTLIER_TEXT,
    SELECTION_TEXT,
    STATUS_TEXT,
    Report,
    TrialAnalysis,
)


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
    trials = [_trial_json(ta) for ta in report.trials]
    temps, detail = _max_life_json(report)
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


def _trial_json(ta: TrialAnalysis) -> dict:
    r, f = ta.record, ta.fit
    return {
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
                {"sd_n": f.noise.sd_n, "rho": f.noise.rho, "n_eff": f.noise.n_eff} if f.noise is not None else None
            ),
            "checks": f.checks,
        },
        "outliers_removed": r.n_removed,
        # sample indices (rows of the session's samples) the outlier rule removed, per cycle
        "outlier_samples": {str(c): list(idx) for c, idx in sorted((r.removed or {}).items()) if idx},
    }


def _max_life_json(report: Report) -> tuple[dict, dict]:
    """The temperatures (``max_life_temperature_c``) and how they were found (``max_life``)."""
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
    return temps, detail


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


# ---------------------------------------------------------------- Markdown


def render_markdown(report: Report) -> str:
    """report.md: the recommendation, the table of trials, the method, the outliers and the figures."""
    lines = ["# SMA fatigue report", ""]
    lines += _markdown_recommendation(report)
    lines += _markdown_trials(report)
    lines += _markdown_method(report)
    lines += _markdown_outliers(report)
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


def _markdown_recommendation(report: Report) -> list[str]:
    ml = report.max_life
    lines: list[str] = []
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
    return lines


def _markdown_trials(report: Report) -> list[str]:
    lines = [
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
    lines += [f"- {g.message}" for g in report.max_life.generators.values()]
    return lines


def _markdown_method(report: Report) -> list[str]:
    return [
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
    ]


def _markdown_outliers(report: Report) -> list[str]:
    lines = [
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
    return lines


def write_report(report: Report, out_dir) -> list[Path]:
    """Write report.md and the two PNG figures into ``out_dir`` (created); returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md, f1, f2 = out / "report.md", out / FIG_FORCE, out / FIG_FINF
    figure_force(report, f1)
    figure_finf(report, f2)
    md.write_text(render_markdown(report), encoding="utf-8")
    return [md, f1, f2]
