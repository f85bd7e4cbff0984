"""Maximum-life temperature from long-life force F_inf against T_SET (paper, "Long-Life Force and
Temperature Prediction" and "Implications of Cycle Profiles versus Lifetime").

The rule, for each input generator (C1, C2) separately:

1. Trials at the same T_SET are averaged (F_inf and its 95 % half-width combined as for a mean).
   Trials without a fit are left out.
2. Point j at a higher T_SET *improves on* point i when F_j - F_i > max(tol, sqrt(h_i^2 + h_j^2)),
   where h are the 95 % half-widths (0 when unknown): the gain must beat both the tolerance and
   the 95 % uncertainty of the difference, so a noisy high-temperature fit does not count as a gain.
   tol = max(tol_abs_n, tol_rel * the generator's largest F_inf); defaults 0.05 N and 3 % (about
   0.05 N on a 1.55 N plateau, half the 0.1 N the paper calls diminishing returns).
3. The inflection point T* is the lowest T_SET that no higher T_SET improves on: there F_inf has
   stopped rising with temperature.
4. If T* is the highest T_SET tested, F_inf is still rising: status 'still_rising', no temperature
   (test hotter). With fewer than two temperatures: 'too_few_trials'. If T* is the lowest T_SET
   tested the point is reported with a note that the inflection may lie lower.

Recommendation: the lower of the generators' T* (the conservative choice: the application's
cycling profile is not known). A still-rising generator whose highest T_SET is at or above the
other's T* does not change the answer (its own T* lies above); otherwise nothing is recommended.
A generator with no usable trials is named in the message and the others decide.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TOL_ABS_N = 0.05
TOL_REL = 0.03
# Bundle-to-bundle scatter of F_inf that a trial's own interval does not hold (simulated bundles: about 0.045 N).
# The curve rule weighs trials with it (maxlife_curve.TAU_N); the adaptive campaign judges single trials by it.
BUNDLE_SCATTER_N = 0.04


@dataclass(frozen=True)
class LongLifePoint:
    t_set_c: float
    f_inf_n: float
    half_width_n: float = 0.0  # half of the 95 % interval; 0 when unknown
    n_trials: int = 1


@dataclass(frozen=True)
class GeneratorLimit:
    controller: str
    status: str  # 'ok', 'still_rising', 'too_few_trials', 'no_data'
    t_c: float | None
    message: str
    points: tuple[LongLifePoint, ...]
    tol_n: float | None = None

    @property
    def highest_tested_c(self) -> float | None:
        return self.points[-1].t_set_c if self.points else None


@dataclass(frozen=True)
class MaxLifeResult:
    generators: dict[str, GeneratorLimit]
    recommended_c: float | None
    recommended_from: str | None
    message: str


def long_life_points(t_set_c, f_inf_n, ci_n=None) -> tuple[LongLifePoint, ...]:
    """Sorted points, one per T_SET (rounded to 0.1 degC), averaging repeated trials.

    ``ci_n`` is a sequence of (low, high) or None per trial. Non-finite F_inf are dropped.
    """
    t = np.asarray(t_set_c, dtype=float)
    f = np.asarray(f_inf_n, dtype=float)
    if ci_n is None:
        h = np.zeros_like(f)
    else:
        h = np.array([0.0 if c is None else max(0.0, (c[1] - c[0]) / 2.0) for c in ci_n], dtype=float)
        h = np.where(np.isfinite(h), h, np.inf)  # an unknown-but-infinite interval stays infinite
    ok = np.isfinite(t) & np.isfinite(f)
    groups: dict[float, list[int]] = {}
    for i in np.flatnonzero(ok):
        groups.setdefault(round(float(t[i]), 1), []).append(int(i))
    points = []
    for temp in sorted(groups):
        idx = groups[temp]
        points.append(
            LongLifePoint(temp, float(np.mean(f[idx])), float(math.sqrt(np.sum(h[idx] ** 2)) / len(idx)), len(idx))
        )
    return tuple(points)


def tolerance_n(points, *, tol_abs_n: float = TOL_ABS_N, tol_rel: float = TOL_REL) -> float:
    """The rule's tolerance for these trials: ``tol_abs_n``, or ``tol_rel`` of their largest F_inf if more."""
    return max(tol_abs_n, tol_rel * max(p.f_inf_n for p in points))


def gains(lower: LongLifePoint, upper: LongLifePoint, tol: float, scatter_half_width_n: float = 0.0) -> bool:
    """True when ``upper`` gains on ``lower`` by more than ``tol`` and than the two trials' intervals combined,
    each widened by ``scatter_half_width_n`` (0: the trials' own intervals, the paper's comparison)."""
    bound = math.hypot(
        math.hypot(lower.half_width_n, scatter_half_width_n), math.hypot(upper.half_width_n, scatter_half_width_n)
    )
    return upper.f_inf_n - lower.f_inf_n > max(tol, bound)


def inflection_temperature(
    points, controller: str = "", *, tol_abs_n: float = TOL_ABS_N, tol_rel: float = TOL_REL
) -> GeneratorLimit:
    """T* for one generator by the module's rule; ``points`` as from ``long_life_points``."""
    pts = tuple(sorted(points, key=lambda p: p.t_set_c))
    if not pts:
        return GeneratorLimit(controller, "no_data", None, f"{controller or 'generator'}: no trial with a fit", pts)
    if len(pts) < 2:
        return GeneratorLimit(
            controller,
            "too_few_trials",
            None,
            f"{controller}: only T_SET {pts[0].t_set_c:g} degC has a fit; at least two temperatures are needed",
            pts,
        )
    tol = tolerance_n(pts, tol_abs_n=tol_abs_n, tol_rel=tol_rel)

    def improves(j: LongLifePoint, i: LongLifePoint) -> bool:
        return gains(i, j, tol)

    for k, p in enumerate(pts):
        if not any(improves(q, p) for q in pts[k + 1 :]):
            break
    if k == len(pts) - 1:
        return GeneratorLimit(
            controller,
            "still_rising",
            None,
            f"{controller}: F_inf still rises up to the highest T_SET tested "
            f"({p.t_set_c:g} degC); no inflection point, test hotter",
            pts,
            tol,
        )
    note = f"{controller}: F_inf stops rising at {p.t_set_c:g} degC (tolerance {tol:.3f} N)"
    if k == 0:
        note += "; it is the lowest T_SET tested, the inflection may lie lower"
    return GeneratorLimit(controller, "ok", p.t_set_c, note, pts, tol)


def max_life_temperature(
    by_generator: dict[str, tuple[LongLifePoint, ...]], *, tol_abs_n: float = TOL_ABS_N, tol_rel: float = TOL_REL
) -> MaxLifeResult:
    """Per-generator T* and the recommended maximum-life temperature (lower of the generators' T*)."""
    gens = {
        name: inflection_temperature(pts, name, tol_abs_n=tol_abs_n, tol_rel=tol_rel)
        for name, pts in sorted(by_generator.items())
    }
    found = {name: g for name, g in gens.items() if g.status == "ok"}
    notes = [g.message for g in gens.values()]
    if not found:
        why = "; ".join(notes) if notes else "no trial has a fit"
        return MaxLifeResult(gens, None, None, "no maximum-life temperature: " + why)
    name, best = min(found.items(), key=lambda kv: kv[1].t_c)
    blockers = [g for g in gens.values() if g.status == "still_rising" and g.highest_tested_c < best.t_c]
    if blockers:
        b = blockers[0]
        return MaxLifeResult(
            gens,
            None,
            None,
            f"no maximum-life temperature: {b.controller} still rises at {b.highest_tested_c:g} degC, "
            f"below {name}'s {best.t_c:g} degC, so its inflection could be the lower one",
        )
    missing = [g.controller for g in gens.values() if g.status in ("no_data", "too_few_trials")]
    msg = f"recommended maximum-life temperature {best.t_c:g} degC, the lower inflection point (from {name})"
    if missing:
        msg += f"; {', '.join(missing)} could not be judged, so this rests on {', '.join(found)} alone"
    return MaxLifeResult(gens, best.t_c, name, msg)
