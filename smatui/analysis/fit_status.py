"""The status of a converged decay fit (fits.py): has the decay visibly finished, and is F_inf pinned to 5 %?

The rules, in the order applied, are in fits.py's module docstring ("Status"); ``assess`` applies them to the
fitted curve and returns the status, its message, the cycles still needed and the numbers it decided on.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .fit_noise import NoiseModel, Slope, tail_slope

SETTLE_REL = 0.02  # settled: the fitted decay still to come after the last cycle is at most 2 % of c ...
SETTLE_HI_REL = 0.05  # ... and its 95 % upper bound at most 5 % of c (the precision F_inf is promised to)
PRECISION_REL = 0.05  # ok needs the 95 % half-width of c within 5 % of c
TAIL_FRACTION = 1 / 3  # the last third of the trial is tested for a remaining slope
TAIL_MIN_CYCLES = 6
TAIL_T = 3.0  # |slope / SE| beyond which the tail slope is distinguishable from zero


def _settle_cycle(model: str, params: dict[str, float], tol_n: float) -> float:
    """First cycle number at which the decay terms together are within ``tol_n`` of c (from the fit)."""
    terms = [("a", "b")] if model == "single" else [("a", "b"), ("d", "g")]
    needed = [
        math.log(len(terms) * abs(params[a]) / tol_n) / params[r]
        for a, r in terms
        if abs(params[a]) * len(terms) > tol_n
    ]
    return max(needed, default=-math.inf)


def _cycles(n: int) -> str:
    return f"{n} more cycle" + ("" if n == 1 else "s")


def _thirds(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Masks of the first and last third of the trial's cycle span (they never overlap)."""
    span = max(float(np.ptp(v)), 1.0)
    return v < v[0] + TAIL_FRACTION * span, v > v[-1] - TAIL_FRACTION * span


def _flattening_t(v, y, noise: NoiseModel) -> float:
    """How clearly the last third is flatter than the first: (head slope - tail slope) / SE, signed so that
    a curve levelling off is positive. 0 when a third has fewer than ``TAIL_MIN_CYCLES`` cycles: over 3 cycles
    noise alone gave t > 3 on a 10-cycle trial, which then passed as settled 26 % high."""
    head, tail = _thirds(v)
    if head.sum() < TAIL_MIN_CYCLES or tail.sum() < TAIL_MIN_CYCLES:
        return 0.0
    h, t = tail_slope(v[head], y[head], noise), tail_slope(v[tail], y[tail], noise)
    return float(
        (h.slope_per_cycle - t.slope_per_cycle) * np.sign(h.slope_per_cycle) / max(math.hypot(h.se, t.se), 1e-12)
    )


@dataclass(frozen=True)
class _Evidence:
    """The numbers ``assess`` judges a converged fit on (its ``checks``, and what the messages quote)."""

    c: float
    tol: float  # SETTLE_REL of c
    v_last: float
    span: float
    remaining: float  # the fitted decay still to come after the last cycle
    remaining_hi: float  # its 95 % upper bound (delta method)
    need_model: int | None  # cycles until the fitted decay is within tol of c, when it is not yet
    trend: Slope  # over the whole trial
    flatten_t: float
    tail_cycles: int
    drift: Slope  # the last third's residuals

    def checks(self, half_n: float) -> dict[str, float]:
        return {
            "remaining_n": self.remaining,
            "remaining_hi_n": self.remaining_hi,
            "trend_t": self.trend.t,
            "flatten_t": self.flatten_t,
            "tail_drift_n_per_cycle": self.drift.slope_per_cycle,
            "tail_drift_t": self.drift.t,
            "half_width_n": half_n,
        }


def _evidence(
    params: dict[str, float],
    v: np.ndarray,
    y: np.ndarray,
    cov: np.ndarray,
    noise: NoiseModel,
    curve: Callable[[object], np.ndarray],
    grad_last: np.ndarray,
    model: str,
) -> _Evidence:
    c = params["c"]
    tol = SETTLE_REL * max(abs(c), 1e-9)
    v_last, span = float(v[-1]), max(float(np.ptp(v)), 1.0)
    remaining = float(abs(curve([v_last])[0] - c))
    grad = grad_last.copy()
    grad[-1] = 0.0  # F(v_last) - c does not depend on c
    remaining_hi = remaining + noise.t95() * math.sqrt(max(float(grad @ cov @ grad), 0.0))
    settle_v = _settle_cycle(model, params, tol)
    need_model = max(1, math.ceil(settle_v - v_last)) if settle_v > v_last else None
    tail = v >= v_last - TAIL_FRACTION * span
    if tail.sum() < TAIL_MIN_CYCLES:
        tail = np.arange(v.size) >= v.size - TAIL_MIN_CYCLES
    # the slope the fitted decay does not explain: residuals, not data (a finishing decay still slopes a little)
    drift = tail_slope(v[tail], (y - curve(v))[tail], noise)
    return _Evidence(
        c,
        tol,
        v_last,
        span,
        remaining,
        remaining_hi,
        need_model,
        tail_slope(v, y, noise),
        _flattening_t(v, y, noise),
        int(tail.sum()),
        drift,
    )


def _decay_verdict(model: str, params: dict[str, float], rate_min: float, e: _Evidence) -> tuple[str, str, int | None]:
    """Has the fitted decay finished: its rate off the lower bound, and what is still to come within 2 % of c
    (its 95 % bound within 5 %)? ('ok', '', None) when it has."""
    rates = ("b",) if model == "single" else ("b", "g")
    if any(params[r] <= rate_min * 1.001 for r in rates):
        need = e.need_model or math.ceil(e.span)
        return (
            "unfinished",
            f"decay not finished: its rate is at the lower bound (time constant >= the {e.span:.0f}-cycle "
            f"trial), so F_inf is an extrapolation; at least {_cycles(need)} needed",
            need,
        )
    if e.remaining > e.tol:
        return (
            "unfinished",
            f"decay not finished: the fit still changes by {e.remaining:.3f} N after cycle {e.v_last:.0f} "
            f"(more than {SETTLE_REL:.0%} of F_inf); about {_cycles(e.need_model)} needed",
            e.need_model,
        )
    if e.remaining_hi > SETTLE_HI_REL * max(abs(e.c), 1e-9):
        need = e.need_model or max(1, math.ceil(e.span / 2))
        return (
            "unfinished",
            f"plateau not shown: up to {e.remaining_hi:.3f} N of decay may still follow cycle "
            f"{e.v_last:.0f} (95 % bound; more than {SETTLE_HI_REL:.0%} of F_inf), so F_inf is an "
            f"extrapolation; about {_cycles(need)} needed",
            need,
        )
    return "ok", "", None


def _data_verdict(e: _Evidence, half_n: float, n: int) -> tuple[str, str, int | None]:
    """Do the data show a plateau (a trend that flattens, a last third that does not drift off the fit), and is c
    pinned to 5 %? ('ok', '', None) when they do."""
    trend, drift, c = e.trend, e.drift, e.c
    if abs(trend.t) > TAIL_T and e.flatten_t < TAIL_T:
        need = math.ceil(e.span)
        return (
            "no_plateau",
            f"no plateau: the force changes by {trend.slope_per_cycle:+.4f} N per cycle and the last "
            f"third does not flatten out (t = {e.flatten_t:.1f}); a decay's end cannot be extrapolated "
            f"from a trend; record at least {_cycles(need)}",
            need,
        )
    if abs(drift.t) > TAIL_T and abs(drift.slope_per_cycle) * drift.span > e.tol:
        need = max(e.need_model or 0, math.ceil(e.span))
        return (
            "unfinished",
            f"not settled: the last {e.tail_cycles} cycles drift by "
            f"{drift.slope_per_cycle * drift.span:+.3f} N away from the fitted decay "
            f"(slope t = {drift.t:.1f}); record at least {_cycles(need)}",
            need,
        )
    if half_n > PRECISION_REL * abs(c):
        need = math.ceil(n * ((half_n / (PRECISION_REL * abs(c))) ** 2 - 1.0))
        return (
            "imprecise",
            f"F_inf too uncertain: 95 % half-width {half_n:.3f} N is more than {PRECISION_REL:.0%} of "
            f"F_inf; about {_cycles(need)} needed",
            need,
        )
    return "ok", "", None


def assess(
    model: str,
    params: dict[str, float],
    rate_min: float,
    v: np.ndarray,
    y: np.ndarray,
    half_n: float,
    cov: np.ndarray,
    noise: NoiseModel,
    curve: Callable[[object], np.ndarray],
    grad_last: np.ndarray,
) -> tuple[str, list[str], int | None, dict[str, float]]:
    """Status of a fit that converged: has the decay visibly finished, and is c pinned to 5 %?

    ``curve`` evaluates the fitted model at cycle numbers, ``grad_last`` is its Jacobian (by parameter, c last)
    at the last cycle.

    In order: the rate at its lower bound; the fitted decay still to come after the last cycle, and
    its 95 % upper bound (delta method); a plateau at all: when the trial has a trend, its slope over
    the last third must be clearly smaller than over the first (a straight line has no plateau to
    extrapolate to); the last third drifting away from the fit; the width of the interval."""
    e = _evidence(params, v, y, cov, noise, curve, grad_last, model)
    status, message, need = _decay_verdict(model, params, rate_min, e)
    if status == "ok":
        status, message, need = _data_verdict(e, half_n, v.size)
    return status, [message] if message else [], need, e.checks(half_n)
