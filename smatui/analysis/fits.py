"""Exponential decay fits of per-cycle maximum force, and the long-life force F_inf = c.

Models (paper, "Long-Life Force and Temperature Prediction"), v = cycle number:

    single:  F(v) = a*exp(-b*v) + c
    double:  F(v) = a*exp(-b*v) + d*exp(-g*v) + c        (b >= g: a is the fast term)

How a fit is found: the model is linear in a, d, c once the rates are fixed, so every rate (pair) on a
log-spaced grid is solved by linear least squares (variable projection); the best few grid points then
start ``scipy.optimize.curve_fit`` (trust-region, bounded, analytic Jacobian). This is deterministic
and does not depend on lucky starting values.

Bounds: rates in [1/span, 2] per cycle, with span the range of observed cycle numbers: a slower decay
(time constant longer than the trial) cannot be told apart from a drift of the plateau, so c would be
a guess; a rate at its lower bound is flagged in the message. c in [0, 10*max F] (force is not
negative); amplitudes within +-10x the observed force range.

Selection: ``'rmse'`` (default, the paper's rule) takes the model with the lower RMSE; ``'aicc'`` takes
the lower corrected Akaike criterion, AICc = n*ln(RSS/n) + 2k + 2k(k+1)/(n-k-1) with k = model
parameters + 1 (the noise variance), which charges the double model for its two extra parameters
(it nests the single one, so its RMSE is never worse). Only converged, identifiable candidates
compete: finite covariance, and for the double model both amplitudes a and d at least 2 standard
errors from zero. Without that test the RMSE rule always picks the double model, which on one-decay
data spends its extra term on noise: SE(c) grows 10-200x and c moved by up to 11 % in synthetic tests.

Uncertainty of F_inf: 95 % interval c +- t(0.975, n-p) * SE(c), with SE from curve_fit's covariance
scaled by the residual variance (``ci='covariance'``, default), or a seeded residual-bootstrap
percentile interval (``ci='bootstrap'``, about 100x slower).

A trial with fewer than ``min_cycles`` valid cycles, or where no model converges, gets a status and
a message and no numbers.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import OptimizeWarning, curve_fit
from scipy.special import stdtrit  # Student t quantile; scipy.stats would cost 0.5 s of import

MIN_CYCLES = 8
MIN_AMPLITUDE_SE = 2.0  # a double fit's two amplitudes must each be at least this many SEs from zero
RATE_MAX_PER_CYCLE = 2.0
SELECTIONS = ("rmse", "aicc")
PARAM_NAMES = {"single": ("a", "b", "c"), "double": ("a", "b", "d", "g", "c")}


def _single(v, a, b, c):
    return a * np.exp(-b * v) + c


def _single_jac(v, a, b, c):
    e = np.exp(-b * v)
    return np.column_stack((e, -a * v * e, np.ones_like(v)))


def _double(v, a, b, d, g, c):
    return a * np.exp(-b * v) + d * np.exp(-g * v) + c


def _double_jac(v, a, b, d, g, c):
    e1, e2 = np.exp(-b * v), np.exp(-g * v)
    return np.column_stack((e1, -a * v * e1, e2, -d * v * e2, np.ones_like(v)))


_FUNCS = {"single": (_single, _single_jac), "double": (_double, _double_jac)}


def decay_curve(model: str, params: dict[str, float], v) -> np.ndarray:
    """Evaluate a fitted model at cycle numbers ``v``."""
    func, _ = _FUNCS[model]
    return func(np.asarray(v, dtype=float), *(params[k] for k in PARAM_NAMES[model]))


@dataclass(frozen=True)
class ModelFit:
    """One candidate model's fit. Numbers are meaningful only when ``status == 'ok'``."""

    model: str
    status: str  # 'ok', 'no_convergence', 'not_identifiable'
    message: str = ""
    params: dict[str, float] = field(default_factory=dict)
    se: dict[str, float] = field(default_factory=dict)
    rmse_n: float = math.nan
    aicc: float = math.nan


@dataclass(frozen=True)
class DecayFit:
    """The chosen fit of one trial. ``f_inf_n`` and friends are None unless ``status == 'ok'``."""

    status: str  # 'ok', 'too_few_cycles', 'no_convergence'
    message: str
    selection: str
    n_cycles: int
    model: str | None = None
    params: dict[str, float] | None = None
    rmse_n: float | None = None
    f_inf_n: float | None = None
    f_inf_ci_n: tuple[float, float] | None = None
    ci_method: str = "covariance"
    candidates: dict[str, ModelFit] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def predict(self, v) -> np.ndarray:
        if not self.ok:
            raise ValueError(f"no fit to evaluate: {self.message}")
        return decay_curve(self.model, self.params, v)


def _aicc(rss: float, n: int, k_model: int) -> float:
    k = k_model + 1
    if n - k - 1 <= 0:
        return math.inf
    return n * math.log(max(rss, 1e-300) / n) + 2 * k + 2 * k * (k + 1) / (n - k - 1)


def _grid_starts(model: str, v: np.ndarray, y: np.ndarray, rates: np.ndarray, n_starts: int):
    """Best rate (pairs) by linear least squares on the grid, as full parameter vectors."""
    if model == "single":
        combos = rates[:, None]
    else:
        bi, gi = np.meshgrid(np.arange(rates.size), np.arange(rates.size), indexing="ij")
        keep = rates[bi] >= 1.5 * rates[gi]  # fast term clearly faster: avoids two copies of one decay
        combos = np.column_stack((rates[bi[keep]], rates[gi[keep]]))
    # design matrices (P, n, m): exponentials for each rate, then the constant
    x = np.concatenate((np.exp(-combos[:, None, :] * v[None, :, None]), np.ones((combos.shape[0], v.size, 1))),
                       axis=2)
    xtx = np.einsum("pni,pnj->pij", x, x)
    xty = np.einsum("pni,n->pi", x, y)
    xtx += np.eye(xtx.shape[1]) * 1e-12  # keeps near-collinear grid points solvable
    coef = np.linalg.solve(xtx, xty[..., None])[..., 0]
    rss = np.sum((np.einsum("pni,pi->pn", x, coef) - y) ** 2, axis=1)
    starts = []
    for p in np.argsort(rss)[: n_starts * 4]:
        if model == "single":
            start = np.array([coef[p, 0], combos[p, 0], coef[p, 1]])
        else:
            start = np.array([coef[p, 0], combos[p, 0], coef[p, 1], combos[p, 1], coef[p, 2]])
        # skip starts whose rates are within 25 % of one already taken (same basin)
        rate_idx = [1] if model == "single" else [1, 3]
        if any(np.allclose(start[rate_idx], s[rate_idx], rtol=0.25) for s in starts):
            continue
        starts.append(start)
        if len(starts) == n_starts:
            break
    return starts


def _bounds(model: str, y: np.ndarray, rate_min: float):
    amp = 10.0 * max(float(np.ptp(y)), 1e-3)
    c_hi = 10.0 * max(float(np.max(np.abs(y))), 1e-3)
    if model == "single":
        return np.array([-amp, rate_min, 0.0]), np.array([amp, RATE_MAX_PER_CYCLE, c_hi])
    return (np.array([-amp, rate_min, -amp, rate_min, 0.0]),
            np.array([amp, RATE_MAX_PER_CYCLE, amp, RATE_MAX_PER_CYCLE, c_hi]))


def _polish(model, v, y, start, lo, hi):
    func, jac = _FUNCS[model]
    start = np.clip(start, lo + 1e-12 * (hi - lo), hi - 1e-12 * (hi - lo))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OptimizeWarning)
        p, cov = curve_fit(func, v, y, p0=start, bounds=(lo, hi), jac=jac, method="trf", maxfev=2000,
                           ftol=1e-7, xtol=1e-7, gtol=1e-7)  # 1e-7 relative is far below the force noise
    if model == "double" and p[3] > p[1]:  # keep a/b as the fast term
        p = p[[2, 3, 0, 1, 4]]
        cov = cov[np.ix_([2, 3, 0, 1, 4], [2, 3, 0, 1, 4])]
    return p, cov


def fit_model(model: str, cycles, f_max_n, *, n_starts: int = 2, rate_min: float | None = None) -> ModelFit:
    """Fit one model ('single' or 'double') to finite (cycle, force) pairs; see module docstring."""
    v = np.asarray(cycles, dtype=float)
    y = np.asarray(f_max_n, dtype=float)
    n, k = v.size, len(PARAM_NAMES[model])
    if n <= k:
        return ModelFit(model, "no_convergence", f"{n} cycles cannot fix {k} parameters")
    span = max(float(np.ptp(v)), 1.0)
    rate_min = 1.0 / span if rate_min is None else rate_min
    rates = np.geomspace(rate_min, RATE_MAX_PER_CYCLE, 24 if model == "single" else 16)
    lo, hi = _bounds(model, y, rate_min)
    best = None
    errors = []
    for start in _grid_starts(model, v, y, rates, n_starts):
        try:
            p, cov = _polish(model, v, y, start, lo, hi)
        except (RuntimeError, ValueError) as exc:  # RuntimeError: no convergence within maxfev
            errors.append(str(exc).splitlines()[0])
            continue
        rss = float(np.sum((_FUNCS[model][0](v, *p) - y) ** 2))
        if np.all(np.isfinite(p)) and (best is None or rss < best[2]):
            best = (p, cov, rss)
    if best is None:
        return ModelFit(model, "no_convergence", "curve_fit did not converge: " + (errors[0] if errors else "no start"))
    p, cov, rss = best
    names = PARAM_NAMES[model]
    params = {name: float(val) for name, val in zip(names, p)}
    rmse = math.sqrt(rss / n)
    aicc = _aicc(rss, n, k)
    var = np.diag(cov) if cov is not None else np.full(k, np.inf)
    se = {name: float(math.sqrt(s)) if np.isfinite(s) and s >= 0 else math.inf for name, s in zip(names, var)}
    notes = []
    rate_names = ("b",) if model == "single" else ("b", "g")
    if any(params[r] <= rate_min * 1.001 for r in rate_names):
        notes.append("a decay rate is at its lower bound (time constant >= trial length): F_inf is an extrapolation")
    if params["c"] <= 1e-9:
        notes.append("c is at its lower bound 0")
    if not math.isfinite(se["c"]):
        return ModelFit(model, "not_identifiable", "parameters not identifiable (covariance not finite)",
                        params, se, rmse, aicc)
    if model == "double":
        weak = [a for a in ("a", "d") if abs(params[a]) < MIN_AMPLITUDE_SE * se[a]]
        if weak:
            return ModelFit(model, "not_identifiable",
                            f"term {'/'.join(weak)} is within {MIN_AMPLITUDE_SE:g} standard errors of zero "
                            "(the data show one decay)", params, se, rmse, aicc)
    return ModelFit(model, "ok", "; ".join(notes), params, se, rmse, aicc)


def _bootstrap_ci(model, v, y, params, n_boot: int, seed: int):
    """Residual bootstrap: refit the chosen model to fitted curve + resampled residuals; 2.5/97.5 percentiles."""
    rng = np.random.default_rng(seed)
    func, _ = _FUNCS[model]
    p0 = np.array([params[k] for k in PARAM_NAMES[model]])
    fitted = func(v, *p0)
    resid = y - fitted
    lo, hi = _bounds(model, y, 1.0 / max(float(np.ptp(v)), 1.0))
    cs = []
    for _ in range(n_boot):
        yb = fitted + rng.choice(resid, size=resid.size, replace=True)
        try:
            p, _cov = _polish(model, v, yb, p0, lo, hi)
        except (RuntimeError, ValueError):
            continue
        cs.append(p[-1])
    if len(cs) < n_boot // 2:
        return None
    return float(np.percentile(cs, 2.5)), float(np.percentile(cs, 97.5))


def fit_decay(cycles, f_max_n, *, selection: str = "rmse", min_cycles: int = MIN_CYCLES,
              ci: str = "covariance", n_boot: int = 200, seed: int = 0) -> DecayFit:
    """Fit both models to one trial's (cycle, F_max) and choose one by ``selection`` ('rmse' or 'aicc')."""
    if selection not in SELECTIONS:
        raise ValueError(f"selection must be one of {SELECTIONS}, not {selection!r}")
    if ci not in ("covariance", "bootstrap"):
        raise ValueError(f"ci must be 'covariance' or 'bootstrap', not {ci!r}")
    v = np.asarray(cycles, dtype=float).ravel()
    y = np.asarray(f_max_n, dtype=float).ravel()
    if v.size != y.size:
        raise ValueError("cycles and f_max_n must have the same length")
    ok = np.isfinite(v) & np.isfinite(y)
    v, y = v[ok], y[ok]
    n = int(v.size)
    if n < min_cycles:
        return DecayFit("too_few_cycles", f"{n} valid cycles, at least {min_cycles} needed for a decay fit",
                        selection, n, ci_method=ci)
    order = np.argsort(v)
    v, y = v[order], y[order]
    cands = {m: fit_model(m, v, y) for m in ("single", "double")}
    eligible = [c for c in cands.values() if c.status == "ok"]
    if not eligible:
        msg = "; ".join(f"{c.model}: {c.message}" for c in cands.values())
        return DecayFit("no_convergence", "no model converged (" + msg + ")", selection, n, candidates=cands,
                        ci_method=ci)
    key = (lambda c: c.rmse_n) if selection == "rmse" else (lambda c: c.aicc)
    chosen = min(eligible, key=key)  # ties go to 'single' (listed first)
    c = chosen.params["c"]
    k = len(PARAM_NAMES[chosen.model])
    if ci == "covariance":
        half = float(stdtrit(n - k, 0.975)) * chosen.se["c"]
        interval = (c - half, c + half)
    else:
        interval = _bootstrap_ci(chosen.model, v, y, chosen.params, n_boot, seed)
        if interval is None:
            return DecayFit("no_convergence", "bootstrap refits failed for most resamples", selection, n,
                            candidates=cands, ci_method=ci)
    others = [f"{m.model}: {m.message}" for m in cands.values() if m.status != "ok"]
    msg = "; ".join(filter(None, [chosen.message] + others))
    return DecayFit("ok", msg, selection, n, chosen.model, dict(chosen.params), chosen.rmse_n, c,
                    (float(interval[0]), float(interval[1])), ci, cands)
