"""The validation lift's analysis: per-cycle peak tip displacement and the comparison across bundles.

Peak displacement of a cycle is the largest tracked |d| (mm, from that cycle's rest pose) among its
frames; frames where the tag was not seen are NaN and are left out; a cycle with no detection at all
has a missing peak (NaN), never 0. The comparison reports per bundle the mean and standard deviation
of its peaks, the ratio of every bundle's mean to the largest, and each bundle's fatigue history (the
fatigue trial that aged it, with its predicted long-life force).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

FIG_LIFT = "fig_lift_displacement.png"


def peaks_from_session(session) -> list[tuple[int, float]]:
    rows = session.series.get("lift")
    if rows is None or len(rows) == 0:
        return []
    out = []
    for c in np.unique(rows["cycle"]):
        if c < 1:
            continue
        d = rows["d_mm"][rows["cycle"] == c].astype(float)
        out.append((int(c), float(np.nanmax(d)) if np.isfinite(d).any() else math.nan))
    return out


@dataclass
class BundleLift:
    bundle: str
    session: str
    peaks: list[tuple[int, float]]
    t_rel_s: list[np.ndarray] = field(default_factory=list)  # per cycle: time since the cycle's start
    d_mm: list[np.ndarray] = field(default_factory=list)
    fatigue: dict | None = None

    @property
    def finite_peaks(self) -> np.ndarray:
        return np.array([p for _, p in self.peaks if math.isfinite(p)])

    @property
    def mean_mm(self) -> float:
        f = self.finite_peaks
        return float(f.mean()) if f.size else math.nan

    @property
    def std_mm(self) -> float:
        f = self.finite_peaks
        return float(f.std(ddof=1)) if f.size > 1 else math.nan


@dataclass
class LiftComparison:
    bundles: list[BundleLift]

    def ratios(self) -> dict[str, float]:
        best = max((b.mean_mm for b in self.bundles if math.isfinite(b.mean_mm)), default=math.nan)
        return {b.bundle: b.mean_mm / best if math.isfinite(best) and best > 0 else math.nan for b in self.bundles}

    def to_json(self) -> dict:
        ratios = self.ratios()

        def num(x, nd=3):
            return None if x is None or not math.isfinite(x) else round(float(x), nd)

        return {
            "bundles": [
                {
                    "bundle": b.bundle,
                    "session": b.session,
                    "cycles": len(b.peaks),
                    "peak_mm_mean": num(b.mean_mm),
                    "peak_mm_std": num(b.std_mm),
                    "ratio_to_best": num(ratios[b.bundle]),
                    "missing_cycles": [c for c, p in b.peaks if not math.isfinite(p)],
                    "peaks_mm": [{"cycle": c, "peak_mm": num(p)} for c, p in b.peaks],
                    "fatigue": b.fatigue,
                }
                for b in self.bundles
            ],
            "rule": (
                "peak = largest tracked displacement of the cycle from its rest pose; "
                "ratio = bundle mean / largest mean"
            ),
        }

    def render_text(self) -> str:
        ratios = self.ratios()
        lines = [
            "Validation lift (50 g, C1 at 140 degC): peak tip displacement per cycle",
            f"{'Bundle':<12} {'Fatigued at':<14} {'F_inf N':>8} {'Cycles':>6} {'Peak mm mean':>12} {'sd':>6} "
            f"{'Ratio':>6}",
        ]
        for b in self.bundles:
            fat = b.fatigue or {}
            at = f"{fat.get('controller', '?')} {fat['t_set_c']:g} C" if fat.get("t_set_c") is not None else "-"
            finf = f"{fat['f_inf_n']:.3f}" if fat.get("f_inf_n") is not None else "-"
            sd = f"{b.std_mm:.2f}" if math.isfinite(b.std_mm) else "-"
            mean = f"{b.mean_mm:.2f}" if math.isfinite(b.mean_mm) else "-"
            ratio = f"{ratios[b.bundle]:.2f}" if math.isfinite(ratios[b.bundle]) else "-"
            lines.append(f"{b.bundle:<12} {at:<14} {finf:>8} {len(b.peaks):>6} {mean:>12} {sd:>6} {ratio:>6}")
        return "\n".join(lines)

    def write(self, out_dir: Path, report=None) -> list[Path]:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        out_dir.mkdir(parents=True, exist_ok=True)
        path = out_dir / FIG_LIFT
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
        colours = ["tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange"]
        order = sorted(self.bundles, key=lambda b: -(b.mean_mm if math.isfinite(b.mean_mm) else -1))
        for b, colour in zip(order, colours):
            fat = b.fatigue or {}
            label = f"{b.bundle} (fatigued at {fat['t_set_c']:g} C)" if fat.get("t_set_c") is not None else b.bundle
            picks = _representative(len(b.t_rel_s))
            grid = np.linspace(0, max((t[-1] for t in b.t_rel_s if t.size), default=1.0), 200)
            curves = []
            for i in picks:
                t, d = b.t_rel_s[i], b.d_mm[i]
                ok = np.isfinite(d)
                if ok.sum() < 2:
                    continue
                ax1.plot(t[ok], d[ok], color=colour, alpha=0.35, lw=1)
                curves.append(np.interp(grid, t[ok], d[ok], left=np.nan, right=np.nan))
            if curves:
                stack = np.array(curves)
                seen = np.isfinite(stack).sum(axis=0)
                mean = np.where(seen > 0, np.nansum(stack, axis=0) / np.maximum(seen, 1), np.nan)
                ax1.plot(grid, mean, color=colour, lw=2.4, label=label)
            cyc = [c for c, _ in b.peaks]
            pk = [p for _, p in b.peaks]
            ax2.plot(cyc, pk, "o", ms=3.5, color=colour, label=f"{b.bundle}: mean {b.mean_mm:.1f} mm")
            if math.isfinite(b.mean_mm):
                ax2.axhline(b.mean_mm, color=colour, lw=1.2, ls="--")
        ax1.set(
            xlabel="time in cycle (s)",
            ylabel="tip displacement (mm)",
            title="Three representative cycles per bundle (solid: mean)",
        )
        ax2.set(xlabel="lift cycle", ylabel="peak displacement (mm)", title="Peak displacement per cycle, 50 g load")
        for ax in (ax1, ax2):
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)
        md = out_dir / "report.md"
        if md.exists():
            with md.open("a") as fh:
                fh.write("\n## Validation lift\n\n```\n" + self.render_text() + "\n```\n\n")
                fh.write(f"![Validation lift]({FIG_LIFT})\n")
        return [path]


def _representative(n: int) -> list[int]:
    """Three cycles spread over the run (first, middle, last), as the paper shows three."""
    if n <= 3:
        return list(range(n))
    return [0, n // 2, n - 1]


def compare_lifts(sessions, report=None) -> LiftComparison:
    fits = {}
    if report is not None:
        for ta in report.trials:
            if ta.record.bundle:
                fits[ta.record.bundle] = ta
    bundles = []
    for s in sessions:
        bid = s.meta("bundle_id") or s.path.stem
        rows = s.series.get("lift")
        t_rel, d = [], []
        if rows is not None and len(rows):
            for c in np.unique(rows["cycle"]):
                if c < 1:
                    continue
                sel = rows["cycle"] == c
                t = rows["t_s"][sel].astype(float)
                t_rel.append(t - t[0])
                d.append(rows["d_mm"][sel].astype(float))
        fatigue = None
        if bid in fits:
            ta = fits[bid]
            fatigue = {
                "session": ta.record.session,
                "controller": ta.record.controller,
                "t_set_c": ta.record.t_set_c,
                "f_inf_n": ta.fit.f_inf_n if ta.fit.ok else None,
            }
        bundles.append(BundleLift(bid, str(s.path), peaks_from_session(s), t_rel, d, fatigue))
    return LiftComparison(bundles)
