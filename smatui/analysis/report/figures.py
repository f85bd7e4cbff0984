"""The fatigue report's figures (matplotlib, loaded only when one is drawn): force per cycle with the fitted
decays, and F_inf against T_SET."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .model import GENERATORS, Report

FIG_FORCE = "force_per_cycle.png"
FIG_FINF = "f_inf_vs_t_set.png"


def _generators(report: Report) -> list[str]:
    found = sorted({ta.record.controller for ta in report.trials})
    return [g for g in GENERATORS if g in found] + [g for g in found if g not in GENERATORS] or list(GENERATORS)


def figure_force(report: Report, path: Path) -> None:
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


def figure_finf(report: Report, path: Path) -> None:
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
