"""Exponential decay fits of per-cycle maximum force, and the long-life force F_inf = c.

Models (paper, "Long-Life Force and Temperature Prediction"), v = cycle number:

    single:  F(v) = a*exp(-b*v) + c
    double:  F(v) = a*exp(-b*v) + d*exp(-g*v) + c        (b >= g: a is the fast term)

How a fit is found: the model is linear in a, d, c once the rates are fixed, so every rate (pair) on a
log-spaced grid is solved by linear least squares (variable projection); the best few grid points then
start ``scipy.optimize.curve_fit`` (trust-region, bounded, analytic Jacobian). This is deterministic
and does not depend on lucky starting values.

Outlier cycles first: a robust (Cauchy-loss) decay fit and a MAD rule leave out dropped load cells,
glitch cycles and spikes (``fit_outliers``); they are listed in ``outlier_cycles``.

Bounds: rates in [1/span, 2] per cycle, with span the range of observed cycle numbers: a slower decay
(time constant longer than the trial) cannot be told apart from a drift of the plateau, so c would be
a guess. c in [0, 10*max F] (force is not negative); amplitudes within +-10x the observed force range.

Selection: ``'rmse'`` (default, the paper's rule) takes the model with the lower RMSE; ``'aicc'`` takes
the lower corrected Akaike criterion, AICc = n*ln(RSS/n) + 2k + 2k(k+1)/(n-k-1) with k = model
parameters + 1 (the noise variance), which charges the double model for its two extra parameters
(it nests the single one, so its RMSE is never worse). Only converged, identifiable candidates
compete: finite covariance, and for the double model both amplitudes a and d at least 2 standard
errors from zero and each term above 10 % of its start on at least 3 cycles (a term that fits one or
two points, like a spike at cycle 1, is not identifiable). Without the SE test the RMSE rule always
picks the double model, which on one-decay data spends its extra term on noise: SE(c) grows 10-200x
and c moved by up to 11 % in synthetic tests.

Uncertainty of F_inf: 95 % interval c +- t * SE(c) with an AR(1)-aware sandwich covariance and t at the
effective degrees of freedom (``fit_noise``; ``ci='covariance'``, default), or a seeded
parametric AR(1) bootstrap (``ci='bootstrap'``, about 100x slower).

Status (``fit_status.assess``): 'ok' means settled, and only then should F_inf feed the temperature rule
(``DecayFit.settled``). Otherwise, with a message and ``cycles_needed``:

* 'unfinished': a rate at its lower bound; or the fitted decay still to come after the last cycle is
  more than 2 % of c, or its 95 % upper bound more than 5 % (the plateau is an extrapolation); or the
  last third drifts away from the fit (slope t > 3 and more than 2 % of c over the third);
* 'no_plateau': the trial has a trend (t > 3) but its last third is not clearly flatter than its
  first (a straight line, rising or falling, has no end to extrapolate to);
* 'imprecise': the 95 % half-width of c is more than 5 % of c;
* 'not_a_decay': more than 15 % of the cycles lie off the best robust decay curve (a step, a drift).

A trial with fewer than ``min_cycles`` valid cycles ('too_few_cycles'), or where no model converges
('no_convergence'), gets a status and a message and no numbers.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import OptimizeWarning, curve_fit

from .fit_noise import NoiseModel, ar1_covariance, noise_model
from .fit_outliers import CycleOutlierRule, find_cycle_outliers
from .fit_status import PRECISION_REL, SETTLE_HI_REL, SETTLE_REL, assess

__all__ = [  # the status rule's numbers live with it (fit_status.py) and are part of this module's interface
    "PRECISION_REL",
    "SETTLE_HI_REL",
    "SETTLE_REL",
    "DecayFit",
    "ModelFit",
    "decay_curve",
    "fit_decay",
    "fit_model",
]

MIN_CYCLES = 8
MIN_AMPLITUDE_SE = 2.0  # a double fit's two amplitudes must each be at least this many SEs from zero
MIN_TERM_CYCLES = 3  # a double fit's terms must each stay above 10 % of their start on this many cycles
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
    """The chosen fit of one trial.

    ``status`` is 'ok' only when the decay has visibly finished and c is pinned to 5 %; then
    ``settled`` is True, and only such trials should feed the maximum-life temperature rule.
    'unfinished', 'no_plateau', 'imprecise' and 'not_a_decay' trials keep their numbers (shown, flagged) with a
    ``message`` and, where it can be estimated, ``cycles_needed``. 'too_few_cycles' and 'no_convergence'
    have no numbers (``model`` and ``f_inf_n`` are None).
    """

    status: str  # 'ok', 'unfinished', 'no_plateau', 'imprecise', 'not_a_decay', 'too_few_cycles', 'no_convergence'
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
    cycles_needed: int | None = None  # more cycles estimated to settle (or to pin c), when not ok
    outlier_cycles: tuple[int, ...] = ()  # cycles left out of the fit by the per-cycle outlier rule
    outlier_f_max_n: tuple[float, ...] = ()
    noise: NoiseModel | None = None  # residual SD and AR(1) rho behind the interval
    checks: dict[str, float] = field(default_factory=dict)  # the numbers the status was decided on

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def settled(self) -> bool:
        """True when F_inf can be used as a long-life force (same as ``ok``; named for the temperature rule)."""
        return self.status == "ok"

    @property
    def has_fit(self) -> bool:
        """A curve and an F_inf exist (possibly flagged: see ``status``)."""
        return self.model is not None

    def predict(self, v) -> np.ndarray:
        if not self.has_fit:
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
    x = np.concatenate((np.exp(-combos[:, None, :] * v[None, :, None]), np.ones((combos.shape[0], v.size, 1))), axis=2)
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
    return (
        np.array([-amp, rate_min, -amp, rate_min, 0.0]),
        np.array([amp, RATE_MAX_PER_CYCLE, amp, RATE_MAX_PER_CYCLE, c_hi]),
    )


def _polish(model, v, y, start, lo, hi):
    func, jac = _FUNCS[model]
    start = np.clip(start, lo + 1e-12 * (hi - lo), hi - 1e-12 * (hi - lo))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OptimizeWarning)
        p, cov = curve_fit(
            func, v, y, p0=start, bounds=(lo, hi), jac=jac, method="trf", maxfev=2000, ftol=1e-7, xtol=1e-7, gtol=1e-7
        )  # 1e-7 relative is far below the force noise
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
        return ModelFit(
            model, "not_identifiable", "parameters not identifiable (covariance not finite)", params, se, rmse, aicc
        )
    if model == "double":
        short = [a for a, r in (("a", "b"), ("d", "g")) if _term_support(v, params[r]) < MIN_TERM_CYCLES]
        if short:
            return ModelFit(
                model,
                "not_identifiable",
                f"term {'/'.join(short)} decays within fewer than {MIN_TERM_CYCLES} cycles (it fits one or two points)",
                params,
                se,
                rmse,
                aicc,
            )
        weak = [a for a in ("a", "d") if abs(params[a]) < MIN_AMPLITUDE_SE * se[a]]
        if weak:
            return ModelFit(
                model,
                "not_identifiable",
                f"term {'/'.join(weak)} is within {MIN_AMPLITUDE_SE:g} standard errors of zero "
                "(the data show one decay)",
                params,
                se,
                rmse,
                aicc,
            )
    return ModelFit(model, "ok", "; ".join(notes), params, se, rmse, aicc)


def _term_support(v: np.ndarray, rate: float) -> int:
    """Observed cycles on which a term exp(-rate v) is still above 10 % of its value at the first cycle."""
    return int(np.sum(np.exp(-rate * (v - v[0])) >= 0.1))


def _bootstrap_ci(model, v, y, params, noise: NoiseModel, n_boot: int, seed: int):
    """Parametric AR(1) bootstrap: refit the chosen model to the fitted curve plus simulated AR(1) noise
    with the residuals' SD and rho; the interval is c +- t95(effective dof) * SD of the refitted c.

    (A moving-block bootstrap was tried first: at rho 0.8 over 100 cycles its blocks are too few and its
    interval covered the truth 59 % of the time.)"""
    rng = np.random.default_rng(seed)
    func, _ = _FUNCS[model]
    p0 = np.array([params[k] for k in PARAM_NAMES[model]])
    fitted = func(v, *p0)
    n = v.size
    lo, hi = _bounds(model, y, 1.0 / max(float(np.ptp(v)), 1.0))
    rho, sd = noise.rho, noise.sd_n
    gaps = np.diff(v, prepend=v[0] - 1.0)
    cs = []
    for _ in range(n_boot):
        shocks = rng.normal(0.0, 1.0, n)
        e = np.empty(n)
        e[0] = sd * shocks[0]
        for i in range(1, n):  # AR(1) across gaps: the correlation is rho^gap
            r = rho ** gaps[i]
            e[i] = r * e[i - 1] + sd * math.sqrt(1.0 - r * r) * shocks[i]
        try:
            p, _cov = _polish(model, v, fitted + e, p0, lo, hi)
        except (RuntimeError, ValueError):
            continue
        cs.append(p[-1])
    if len(cs) < n_boot // 2:
        return None
    half = noise.t95() * float(np.std(cs, ddof=1))
    return params["c"] - half, params["c"] + half


def fit_decay(
    cycles,
    f_max_n,
    *,
    selection: str = "rmse",
    min_cycles: int = MIN_CYCLES,
    ci: str = "covariance",
    n_boot: int = 200,
    seed: int = 0,
    outliers: CycleOutlierRule = CycleOutlierRule(),
) -> DecayFit:
    """Fit both models to one trial's (cycle, F_max) and choose one by ``selection`` ('rmse' or 'aicc').

    Outlier cycles (``fit_outliers``) are left out first; the status then says whether the decay has
    visibly finished (see module docstring)."""
    if selection not in SELECTIONS:
        raise ValueError(f"selection must be one of {SELECTIONS}, not {selection!r}")
    if ci not in ("covariance", "bootstrap"):
        raise ValueError(f"ci must be 'covariance' or 'bootstrap', not {ci!r}")
    v, y = _finite_sorted(cycles, f_max_n)
    n = int(v.size)
    if n < min_cycles:
        return DecayFit(
            "too_few_cycles",
            f"{n} valid cycles, at least {min_cycles} needed for a decay fit",
            selection,
            n,
            ci_method=ci,
            cycles_needed=min_cycles - n,
        )
    kept = _leave_out_outliers(v, y, outliers)
    v, y = kept.v, kept.y
    extra = dict(outlier_cycles=kept.cycles, outlier_f_max_n=kept.forces, ci_method=ci)
    if v.size < min_cycles:
        return DecayFit(
            "too_few_cycles",
            f"{v.size} valid cycles after leaving out {len(kept.cycles)} outliers, "
            f"at least {min_cycles} needed for a decay fit",
            selection,
            int(v.size),
            cycles_needed=min_cycles - int(v.size),
            **extra,
        )
    n = int(v.size)
    cands = {m: fit_model(m, v, y) for m in ("single", "double")}
    eligible = [c for c in cands.values() if c.status == "ok"]
    if not eligible:
        msg = "; ".join(f"{c.model}: {c.message}" for c in cands.values())
        return DecayFit("no_convergence", "no model converged (" + msg + ")", selection, n, candidates=cands, **extra)
    key = (lambda c: c.rmse_n) if selection == "rmse" else (lambda c: c.aicc)
    chosen = min(eligible, key=key)  # ties go to 'single' (listed first)
    return _chosen_fit(chosen, cands, v, y, kept, selection, ci, n_boot, seed)


def _chosen_fit(
    chosen: ModelFit,
    cands: dict[str, ModelFit],
    v: np.ndarray,
    y: np.ndarray,
    kept: _Kept,
    selection: str,
    ci: str,
    n_boot: int,
    seed: int,
) -> DecayFit:
    """The chosen model's fit with its interval for c and its status."""
    n = int(v.size)
    extra = dict(outlier_cycles=kept.cycles, outlier_f_max_n=kept.forces, ci_method=ci)
    model, params = chosen.model, dict(chosen.params)
    c = params["c"]
    func, jac = _FUNCS[model]
    pvec = [params[name] for name in PARAM_NAMES[model]]
    noise = noise_model(v, y - func(v, *pvec), len(pvec))
    cov = ar1_covariance(v, jac(v, *pvec), noise)
    interval = _interval(ci, model, v, y, params, cov, noise, n_boot, seed)
    if interval is None:
        return DecayFit(
            "no_convergence", "bootstrap refits failed for most resamples", selection, n, candidates=cands, **extra
        )
    half = interval[2]
    rate_min = 1.0 / max(float(np.ptp(v)), 1.0)
    grad_last = jac(np.array([v[-1]]), *pvec)[0]
    status, msgs, need, checks = assess(
        model, params, rate_min, v, y, half, cov, noise, lambda at: decay_curve(model, params, at), grad_last
    )
    if kept.off_decay is not None:
        status, msgs, need = "not_a_decay", [kept.off_decay] + msgs, None
    checks["outlier_scale_n"] = kept.scale_n
    return DecayFit(
        status,
        _fit_message(msgs, kept, chosen, cands),
        selection,
        n,
        model,
        params,
        chosen.rmse_n,
        c,
        (float(interval[0]), float(interval[1])),
        candidates=cands,
        cycles_needed=need,
        noise=noise,
        checks=checks,
        **extra,
    )


def _interval(
    ci: str, model: str, v, y, params: dict[str, float], cov, noise: NoiseModel, n_boot: int, seed: int
) -> tuple[float, float, float] | None:
    """The 95 % interval of c (low, high, half-width), or None when the bootstrap's refits failed."""
    c = params["c"]
    if ci == "covariance":
        half = noise.t95() * math.sqrt(max(float(cov[-1, -1]), 0.0))
        return c - half, c + half, half
    boot = _bootstrap_ci(model, v, y, params, noise, n_boot, seed)
    return None if boot is None else (boot[0], boot[1], 0.5 * (boot[1] - boot[0]))


def _finite_sorted(cycles, f_max_n) -> tuple[np.ndarray, np.ndarray]:
    """The finite (cycle, force) pairs, in cycle order."""
    v = np.asarray(cycles, dtype=float).ravel()
    y = np.asarray(f_max_n, dtype=float).ravel()
    if v.size != y.size:
        raise ValueError("cycles and f_max_n must have the same length")
    ok = np.isfinite(v) & np.isfinite(y)
    v, y = v[ok], y[ok]
    order = np.argsort(v)
    return v[order], y[order]


@dataclass(frozen=True)
class _Kept:
    """The cycles a decay fit uses, after the outlier rule; those left out and why."""

    v: np.ndarray
    y: np.ndarray
    cycles: tuple[int, ...]  # left out
    forces: tuple[float, ...]
    scale_n: float  # the outlier rule's robust scale
    off_decay: str | None  # too many outliers: the series is not a decay (none is then left out)


def _leave_out_outliers(v: np.ndarray, y: np.ndarray, outliers: CycleOutlierRule) -> _Kept:
    n = int(v.size)
    found = find_cycle_outliers(v, y, outliers)
    off_decay = None
    if found.too_many:
        off_decay = (
            f"{found.count} of {n} cycles lie more than {outliers.k:g} robust SDs off the best decay "
            "curve: the series does not follow an exponential decay (a step or a drift?)"
        )
        keep = np.ones(n, dtype=bool)
    else:
        keep = ~found.mask
    out_cycles = tuple(int(c) for c in v[~keep])
    out_forces = tuple(float(f) for f in y[~keep])
    return _Kept(v[keep], y[keep], out_cycles, out_forces, found.scale_n, off_decay)


def _fit_message(msgs: list[str], kept: _Kept, chosen: ModelFit, cands: dict[str, ModelFit]) -> str:
    """The status' messages, the outliers left out, the chosen model's notes, the other candidates' failures."""
    out_note = (
        [f"{len(kept.cycles)} outlier cycle(s) left out: {', '.join(map(str, kept.cycles))}"] if kept.cycles else []
    )
    others = [f"{m.model}: {m.message}" for m in cands.values() if m.status != "ok"]
    notes = [m for m in [chosen.message] if m and "lower bound (time" not in m]  # the rate bound is in msgs
    return "; ".join(filter(None, msgs + out_note + notes + others))
