"""Per-cycle outliers of a trial's F_max^v series, found by a robust decay fit.

The rule (documented so a reviewer can repeat it):

1. Fit F(v) = a exp(-b v) + c and F(v) = a exp(-b v) + d exp(-g v) + c with a Cauchy loss
   (``scipy.optimize.least_squares(loss='cauchy')``), whose influence falls off for residuals far
   beyond its scale, so a dropped load cell or a spike barely moves the curve. The loss scale is the
   cycle-to-cycle noise, 1.4826 x MAD of the first differences / sqrt(2). Rates are capped at
   ``RATE_MAX_ROBUST`` per cycle (time constant at least one cycle): a faster term could swallow a single
   spike at cycle 1. The model with the lower robust cost is used.
2. Residuals are scaled by their robust SD, 1.4826 x MAD, floored by the cycle-to-cycle noise (a short
   series' fit can pass through most of its points) and by ``min_scale_n`` (a noise-free or quantised
   series must not flag rounding).
3. A cycle whose residual exceeds ``k`` robust SDs is an outlier.
4. If more than ``max_fraction`` of the cycles would be outliers, the series does not follow a decay
   (a step, a drift): nothing is removed and the caller is told (``too_many``).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import median_filter
from scipy.optimize import OptimizeWarning, least_squares

RATE_MAX_ROBUST = 1.0


@dataclass(frozen=True)
class CycleOutlierRule:
    k: float = 5.0
    min_scale_n: float = 0.005
    max_fraction: float = 0.15
    enabled: bool = True


@dataclass(frozen=True)
class CycleOutliers:
    mask: np.ndarray  # True = outlier, aligned with the input
    scale_n: float  # robust SD of the residuals
    residual_n: np.ndarray  # residuals from the robust curve
    too_many: bool = False

    @property
    def count(self) -> int:
        return int(self.mask.sum())


def _mad_sd(x: np.ndarray) -> float:
    return 1.4826 * float(np.median(np.abs(x - np.median(x))))


def _single(p, v):
    return p[0] * np.exp(-p[1] * v) + p[2]


def _single_jac(p, v):
    e = np.exp(-p[1] * v)
    return np.column_stack((e, -p[0] * v * e, np.ones_like(v)))


def _double(p, v):
    return p[0] * np.exp(-p[1] * v) + p[2] * np.exp(-p[3] * v) + p[4]


def _double_jac(p, v):
    e1, e2 = np.exp(-p[1] * v), np.exp(-p[3] * v)
    return np.column_stack((e1, -p[0] * v * e1, e2, -p[2] * v * e2, np.ones_like(v)))


def _best_rate(v0: np.ndarray, y: np.ndarray, rates: np.ndarray) -> tuple[float, float, float]:
    """(a, b, c) of the best single decay over a rate grid, each solved by linear least squares."""
    best = None
    for b in rates:
        x = np.column_stack((np.exp(-b * v0), np.ones_like(v0)))
        coef, *_ = np.linalg.lstsq(x, y, rcond=None)
        rss = float(np.sum((x @ coef - y) ** 2))
        if best is None or rss < best[0]:
            best = (rss, float(coef[0]), float(b), float(coef[1]))
    return best[1:]


def _robust_curve(v: np.ndarray, y: np.ndarray, scale: float) -> np.ndarray:
    """Fitted values of the lower-cost robust model (single or double decay)."""
    v0 = v - v[0]  # rates act from the first cycle: amplitudes stay of the order of the force
    span = max(float(np.ptp(v)), 1.0)
    amp = 10.0 * max(float(np.ptp(y)), 1e-3)
    c_hi = 10.0 * max(float(np.max(np.abs(y))), 1e-3)
    rate_min = 1.0 / span
    # start from a 5-cycle running median: an isolated spike or dropout cannot pull the start onto itself
    a, b, c = _best_rate(v0, median_filter(y, size=5, mode="mirror"), np.geomspace(rate_min, RATE_MAX_ROBUST, 12))
    fast, slow = min(RATE_MAX_ROBUST, 5 * b), max(rate_min, b / 5)
    tries = [(_single, _single_jac, [a, b, c], [-amp, rate_min, 0.0], [amp, RATE_MAX_ROBUST, c_hi])]
    tries += [
        (
            _double,
            _double_jac,
            p0,
            [-amp, rate_min, -amp, rate_min, 0.0],
            [amp, RATE_MAX_ROBUST, amp, RATE_MAX_ROBUST, c_hi],
        )
        for p0 in ([0.3 * a, fast, 0.7 * a, b, c], [0.7 * a, b, 0.3 * a, slow, c])
    ]
    best = None
    for func, jac, p0, lo, hi in tries:
        lo, hi = np.array(lo), np.array(hi)
        p0 = np.clip(np.array(p0, dtype=float), lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OptimizeWarning)
            res = least_squares(
                lambda p, f=func: f(p, v0) - y,
                p0,
                jac=lambda p, j=jac: j(p, v0),
                bounds=(lo, hi),
                loss="cauchy",
                f_scale=scale,
                method="trf",
                max_nfev=100,
                ftol=1e-6,
                xtol=1e-6,
            )
        if np.all(np.isfinite(res.x)) and (best is None or res.cost < best[0]):
            best = (res.cost, func(res.x, v0))
    return best[1]


def find_cycle_outliers(v, y, rule: CycleOutlierRule = CycleOutlierRule()) -> CycleOutliers:
    """Outlier cycles of (v, y) (finite, sorted by v) by ``rule``; see module docstring."""
    v = np.asarray(v, dtype=float)
    y = np.asarray(y, dtype=float)
    none = np.zeros(y.size, dtype=bool)
    if not rule.enabled or y.size < 6:
        return CycleOutliers(none, math.nan, np.zeros(y.size))
    step_sd = _mad_sd(np.diff(y)) / math.sqrt(2.0)
    resid = y - _robust_curve(v, y, max(step_sd, rule.min_scale_n))
    # the cycle-to-cycle noise also floors the scale: a short series' robust fit can pass through most points
    scale = max(_mad_sd(resid), step_sd, rule.min_scale_n)
    mask = np.abs(resid) > rule.k * scale
    if mask.sum() > rule.max_fraction * y.size:
        return CycleOutliers(mask, scale, resid, too_many=True)  # the caller removes nothing
    return CycleOutliers(mask, scale, resid)
