"""The maximum-life temperature from one robust curve of F_inf against T_SET (rule ``curve``).

The paper's rule (``maxlife``, rule ``paper``) compares trials one by one, so a single strong or weak
bundle moves its answer. Here every settled trial of both generators feeds one curve, and the answer is
read off the curve:

Model (rise, plateau, fall; a smooth knee):

    F(T) = P * expit((T - m) / w)  -  s * d * softplus((T - k) / d),      d = KNEE_SMOOTH_C

P is the plateau, m and w the centre and width of the rise (the transformation completing), k the knee
above which the long-life force falls by s newtons per degC.

Fit: ``scipy.optimize.least_squares`` with a robust loss (``LOSS = 'cauchy'``) on residuals scaled by each
trial's uncertainty sigma_i = sqrt(se_i^2 + TAU_N^2 + (F'(T_i) * T_SPREAD_C)^2), se_i = half-width of its
95 % interval / 1.96, from several starting points (the loss is not convex). TAU_N is the bundle-to-bundle
scatter a trial's own interval does not contain: without it a trial with a narrow interval would carry
any weight it likes. The last term (effective variance, F' from a first fit, then refitted) is the
bundles' spread of transformation temperatures: on the steep rise a bundle a few degC off moves F_inf a
lot, so one such bundle must not set the curve's shape. Cauchy rather than soft_l1: its influence falls
for residuals far off, and with soft_l1 two strong bundles at 190 and 200 degC still raised the answer
by 7-11 degC on planted data (Cauchy: 0-8). The rise width w has a weak log-normal prior (median
RISE_WIDTH_PRIOR_C, factor 2): the campaign's temperatures are 18-20 degC apart on the rise, so the data
alone allow a step anywhere in that gap; without the prior a step fitted at the width's bound put the
simulated plant's 122 degC at 105 degC for one bundle draw.

Rule: with tol = max(TOL_ABS_N, TOL_REL * the curve's highest F_inf) (the paper rule's tolerance), the
recommended temperature is the lowest T in the tested range from which no hotter T on the curve gains
more than tol: where the curve's long-life force has stopped rising (the paper's "lowest inflection",
read off the curve instead of off single trials). Rounded to whole degC.

Interval: 95 % percentile interval over N_BOOT parametric-bootstrap resamples (seeded): every trial keeps
its T_SET (the design is chosen, not drawn) and gets the fitted value plus normal noise of its own sigma_i
(times the residual scatter when that exceeds 1); each resample is refitted and read by the same rule. The
sigmas hold the bundle-to-bundle spread, so the interval says where another set of bundles could put the
answer; resampling the residuals instead gave intervals that missed the simulated plant's own answer (the
fitted curve absorbs a draw's tilt, so its residuals are smaller than the spread).
The band in the figure is the pointwise 95 % range of those curves.

Suspects: trials whose scaled residual exceeds SUSPECT_Z times max(1, robust residual scale): worth
repeating with a fresh bundle.

No answer (``recommended_c`` None, with the reason) when: fewer than MIN_TRIALS settled trials or
MIN_TEMPS temperatures; the fit fails; the curve still rises over the last RISE_SPAN_C tested; the
trials scatter about the curve more than MAX_SCATTER times their sigmas (robust SD: a robust loss would
otherwise ignore most of them and report a narrow interval); or the interval is wider than
MAX_CI_WIDTH_C (the data do not place the temperature).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.special import expit

from smatui.analysis.maxlife import BUNDLE_SCATTER_N, TOL_ABS_N, TOL_REL

KNEE_SMOOTH_C = 4.0  # width of the knee's rounding
TAU_N = BUNDLE_SCATTER_N  # bundle-to-bundle scatter of F_inf not inside a trial's interval
T_SPREAD_C = 3.0  # bundle-to-bundle spread of the transformation temperatures (simulated bundles: 2.5 degC)
# Weak prior on the rise width: the loaded limb's force rises from As (88 degC) to ~140 degC, w ~ 8 degC.
RISE_WIDTH_PRIOR_C = 8.0
RISE_WIDTH_PRIOR_LOG_SD = math.log(2.0)  # a factor 2 either way costs one sigma
LOSS = "cauchy"
SUSPECT_Z = 3.0  # robust sigmas off the curve that make a trial a suspect
MIN_TRIALS = 5  # the curve has 5 parameters; fewer trials cannot constrain it
MIN_TEMPS = 4
RISE_SPAN_C = 20.0  # a curve gaining more than tol over the last this-many degC is still rising
MAX_CI_WIDTH_C = 40.0  # a wider interval is no recommendation (about two campaign steps either way)
MAX_SCATTER = 2.0  # residuals this many times their sigmas (robust SD): the curve does not describe the trials
N_BOOT = 100
GRID_STEP_C = 0.5
PARAM_NAMES = ("plateau_n", "rise_centre_c", "rise_width_c", "knee_c", "fall_n_per_c")


@dataclass(frozen=True)
class CurveTrial:
    """One settled trial as the curve sees it."""

    session: str
    controller: str
    t_set_c: float
    f_inf_n: float
    half_width_n: float = 0.0  # half of the 95 % interval; 0 when unknown


@dataclass(frozen=True)
class Suspect:
    session: str
    controller: str
    t_set_c: float
    f_inf_n: float
    predicted_n: float
    z: float  # residual in units of the trial's sigma


@dataclass(frozen=True)
class CurveResult:
    status: str  # 'ok', 'still_rising', 'too_few_trials', 'no_fit', 'uncertain'
    recommended_c: float | None
    ci_c: tuple[float, float] | None
    message: str
    tol_n: float | None = None
    params: dict[str, float] | None = None
    t_grid_c: np.ndarray | None = None
    f_grid_n: np.ndarray | None = None
    band_n: tuple[np.ndarray, np.ndarray] | None = None
    suspects: tuple[Suspect, ...] = ()
    trials: tuple[CurveTrial, ...] = ()
    curve_t_c: float | None = None  # what the curve's rule gave, even when not recommended
    n_boot_used: int = 0
    scatter: float | None = None  # robust SD of the residuals in units of their sigmas (about 1 when the curve fits)
    notes: tuple[str, ...] = field(default_factory=tuple)

    def predict(self, t_c) -> np.ndarray:
        if self.params is None:
            raise ValueError(f"no curve to evaluate: {self.message}")
        return curve(np.asarray(t_c, dtype=float), *(self.params[k] for k in PARAM_NAMES))


def curve(t_c, plateau_n, rise_centre_c, rise_width_c, knee_c, fall_n_per_c):
    """The rise-plateau-fall model (see module docstring)."""
    t = np.asarray(t_c, dtype=float)
    d = KNEE_SMOOTH_C
    return plateau_n * expit((t - rise_centre_c) / rise_width_c) - fall_n_per_c * d * np.logaddexp(
        0.0, (t - knee_c) / d
    )


def plateau_onset(t_grid_c, f_grid_n, *, tol_abs_n: float = TOL_ABS_N, tol_rel: float = TOL_REL):
    """The rule on any sampled curve: lowest T from which no hotter T gains more than tol.

    Returns (T, tol, still_rising): still_rising when the last RISE_SPAN_C of the grid gain more than tol.
    Used for the fitted curve and for the simulated plant's own noise-free curve alike.
    """
    t = np.asarray(t_grid_c, dtype=float)
    f = np.asarray(f_grid_n, dtype=float)
    tol = max(tol_abs_n, tol_rel * float(np.max(f)))
    best_ahead = np.maximum.accumulate(f[::-1])[::-1]  # highest F at this T or hotter
    onset = float(t[np.argmax(best_ahead - f <= tol)])  # the last point always qualifies
    back = t >= t[-1] - RISE_SPAN_C
    still_rising = t[-1] - t[0] >= RISE_SPAN_C and float(f[-1] - f[back][0]) > tol
    return onset, tol, still_rising


def _slope(t, p) -> np.ndarray:
    """dF/dT of the curve (N per degC)."""
    u = expit((t - p[1]) / p[2])
    return p[0] * u * (1.0 - u) / p[2] - p[4] * expit((t - p[3]) / KNEE_SMOOTH_C)


def _sigma(trials) -> np.ndarray:
    se = np.array([tr.half_width_n for tr in trials], dtype=float) / 1.96
    return np.sqrt(se**2 + TAU_N**2)


def _bounds(t: np.ndarray, f: np.ndarray):
    lo_t, hi_t = float(t.min()), float(t.max())
    span = max(hi_t - lo_t, 1.0)
    f_top = max(float(np.max(f)), 1e-3)
    lower = np.array([0.0, lo_t - span, 2.0, lo_t, 0.0])
    upper = np.array([2.0 * f_top, hi_t + span, span, hi_t + span, 10.0 * f_top / span])
    return lower, upper


def _starts(t: np.ndarray, f: np.ndarray) -> list[np.ndarray]:
    lo_t, hi_t = float(t.min()), float(t.max())
    top = float(np.percentile(f, 75))
    starts = []
    for m in np.linspace(lo_t - 10.0, lo_t + 0.4 * (hi_t - lo_t), 3):
        for k in np.linspace(lo_t + 0.4 * (hi_t - lo_t), hi_t, 3):
            starts.append(np.array([top, m, 8.0, k, 0.01]))
    return starts


def _jac(t, plateau_n, rise_centre_c, rise_width_c, knee_c, fall_n_per_c):
    """dF/dparams, columns in PARAM_NAMES order."""
    u = expit((t - rise_centre_c) / rise_width_c)
    du = plateau_n * u * (1.0 - u) / rise_width_c
    v = (t - knee_c) / KNEE_SMOOTH_C
    return np.column_stack(
        (
            u,
            -du,
            -du * (t - rise_centre_c) / rise_width_c,
            fall_n_per_c * expit(v),
            -KNEE_SMOOTH_C * np.logaddexp(0.0, v),
        )
    )


def _fit(t, f, sigma, starts, lower, upper, max_nfev: int = 200):
    """Best robust fit over the starts; (params, cost) or None."""

    def resid(p):
        r = (f - curve(t, *p)) / sigma
        return np.append(r, math.log(p[2] / RISE_WIDTH_PRIOR_C) / RISE_WIDTH_PRIOR_LOG_SD) if RISE_WIDTH_PRIOR_C else r

    def jac(p):
        j = -_jac(t, *p) / sigma[:, None]
        if RISE_WIDTH_PRIOR_C:
            j = np.vstack((j, [0.0, 0.0, 1.0 / (p[2] * RISE_WIDTH_PRIOR_LOG_SD), 0.0, 0.0]))
        return j

    best = None
    for p0 in starts:
        p0 = np.clip(p0, lower + 1e-9 * (upper - lower), upper - 1e-9 * (upper - lower))
        try:
            sol = least_squares(
                resid, p0, jac=jac, bounds=(lower, upper), loss=LOSS, f_scale=1.0, x_scale="jac", max_nfev=max_nfev
            )
        except ValueError:
            continue
        if np.all(np.isfinite(sol.x)) and (best is None or sol.cost < best[1]):
            best = (sol.x, float(sol.cost))
    return best


def fit_curve(
    trials, *, tol_abs_n: float = TOL_ABS_N, tol_rel: float = TOL_REL, n_boot: int = N_BOOT, seed: int = 0
) -> CurveResult:
    """Fit the curve to settled trials (both generators), apply the rule, bootstrap its interval."""
    trials = tuple(
        tr
        for tr in trials
        if math.isfinite(tr.t_set_c) and math.isfinite(tr.f_inf_n) and math.isfinite(tr.half_width_n)
    )
    temps = sorted({round(tr.t_set_c, 1) for tr in trials})
    if len(trials) < MIN_TRIALS or len(temps) < MIN_TEMPS:
        return CurveResult(
            "too_few_trials",
            None,
            None,
            f"{len(trials)} settled trials at {len(temps)} temperatures; the curve needs at least "
            f"{MIN_TRIALS} trials at {MIN_TEMPS} temperatures: run more trials",
            trials=trials,
        )
    t = np.array([tr.t_set_c for tr in trials])
    f = np.array([tr.f_inf_n for tr in trials])
    sigma = _sigma(trials)
    lower, upper = _bounds(t, f)
    best = _fit(t, f, sigma, _starts(t, f), lower, upper)
    if best is None:
        return CurveResult("no_fit", None, None, "the F_inf curve could not be fitted", trials=trials)
    p = best[0]
    if T_SPREAD_C > 0:
        # Effective variance: a bundle whose transformation sits a few degC off moves F_inf by the curve's
        # slope times that shift, so trials on the steep rise carry less weight; refit once with it.
        sigma = np.sqrt(sigma**2 + (_slope(t, p) * T_SPREAD_C) ** 2)
        again = _fit(t, f, sigma, [p], lower, upper)
        p = again[0] if again is not None else p
    grid = np.arange(temps[0], temps[-1] + GRID_STEP_C / 2, GRID_STEP_C)
    f_grid = curve(grid, *p)
    onset, tol, rising = plateau_onset(grid, f_grid, tol_abs_n=tol_abs_n, tol_rel=tol_rel)
    suspects, spread = _suspects(trials, t, f, sigma, p)
    onsets, curves = _bootstrap(
        t, sigma * max(1.0, spread), sigma, p, grid, (lower, upper), n_boot, seed, tol_abs_n, tol_rel
    )
    params = dict(zip(PARAM_NAMES, map(float, p)))
    common = dict(
        tol_n=tol,
        params=params,
        t_grid_c=grid,
        f_grid_n=f_grid,
        suspects=suspects,
        trials=trials,
        n_boot_used=len(onsets),
        scatter=spread,
    )
    names = ", ".join(s.session for s in suspects)
    notes = (f"suspect trials (worth repeating with a fresh bundle): {names}",) if suspects else ()
    return _verdict(onset, rising, onsets, curves, spread, temps, trials, tol, n_boot, notes, common)


def _suspects(trials, t: np.ndarray, f: np.ndarray, sigma: np.ndarray, p) -> tuple[tuple[Suspect, ...], float]:
    """Trials whose residual lies beyond SUSPECT_Z robust sigmas, and that robust scale of the scaled residuals."""
    z = (f - curve(t, *p)) / sigma
    spread = 1.4826 * float(np.median(np.abs(z - np.median(z))))  # robust scale of the scaled residuals
    scale = max(1.0, spread)
    suspects = tuple(
        Suspect(tr.session, tr.controller, tr.t_set_c, tr.f_inf_n, float(curve(tr.t_set_c, *p)), float(zi))
        for tr, zi in zip(trials, z)
        if abs(zi) > SUSPECT_Z * scale
    )
    return suspects, spread


def _bootstrap(
    t: np.ndarray,
    noise_sd: np.ndarray,
    sigma: np.ndarray,
    p,
    grid: np.ndarray,
    bounds,
    n_boot: int,
    seed: int,
    tol_abs_n: float,
    tol_rel: float,
) -> tuple[list[float], list[np.ndarray]]:
    """Parametric bootstrap: each trial keeps its T_SET and gets noise of ``noise_sd``; refitted, same rule.
    The plateau onset and the curve on ``grid`` of every resample that could be refitted."""
    fitted = curve(t, *p)
    lower, upper = bounds
    rng = np.random.default_rng(seed)
    onsets, curves = [], []
    for _ in range(n_boot):
        fb_data = fitted + noise_sd * rng.standard_normal(len(t))
        b = _fit(t, fb_data, sigma, [p], lower, upper, max_nfev=60)
        if b is None:
            continue
        fb = curve(grid, *b[0])
        ob, _tol, rb = plateau_onset(grid, fb, tol_abs_n=tol_abs_n, tol_rel=tol_rel)
        onsets.append(grid[-1] if rb else ob)  # still rising in this resample: at or above the top
        curves.append(fb)
    return onsets, curves


def _verdict(onset, rising, onsets, curves, spread, temps, trials, tol, n_boot, notes, common) -> CurveResult:
    """The rule's result: the recommended temperature with its bootstrap interval, or why there is none."""
    if n_boot <= 0:  # no interval asked for (per-generator curves): the rule's reading only
        status = "still_rising" if rising else "ok"
        return CurveResult(
            status,
            None if rising else float(round(onset)),
            None,
            f"curve: {'still rising at the highest T_SET' if rising else f'plateau from {onset:.0f} degC'}",
            curve_t_c=float(round(onset)),
            notes=notes,
            **common,
        )
    if len(onsets) < max(10, n_boot // 2):
        return CurveResult(
            "no_fit",
            None,
            None,
            "the curve could not be refitted to most bootstrap resamples, so "
            "its temperature has no interval: run more trials",
            curve_t_c=round(onset),
            notes=notes,
            **common,
        )
    band = (np.percentile(curves, 2.5, axis=0), np.percentile(curves, 97.5, axis=0))
    ci = (float(np.round(np.percentile(onsets, 2.5))), float(np.round(np.percentile(onsets, 97.5))))
    common.update(band_n=band, curve_t_c=float(round(onset)))
    if rising:
        return CurveResult(
            "still_rising",
            None,
            ci,
            f"the long-life force still rises over the highest {RISE_SPAN_C:g} degC tested "
            f"(up to {temps[-1]:g} degC): no plateau yet, test hotter",
            notes=notes,
            **common,
        )
    if spread > MAX_SCATTER:
        return CurveResult(
            "uncertain",
            None,
            ci,
            f"the trials scatter {spread:.1f} times more about the curve than their intervals and the "
            f"bundle spread allow (at most {MAX_SCATTER:g}): the curve does not describe them, so its "
            f"{onset:.0f} degC is not a recommendation; check the trials and repeat the suspects",
            notes=notes,
            **common,
        )
    if ci[1] - ci[0] > MAX_CI_WIDTH_C:
        return CurveResult(
            "uncertain",
            None,
            ci,
            f"the data do not place the temperature: the curve gives {onset:.0f} degC but its 95 % "
            f"interval [{ci[0]:g}, {ci[1]:g}] degC is wider than {MAX_CI_WIDTH_C:g} degC; repeat the "
            "suspect trials or add trials near the rise",
            notes=notes,
            **common,
        )
    rec = float(round(onset))
    msg = (
        f"recommended maximum-life temperature {rec:g} degC [{ci[0]:g}, {ci[1]:g}] from the F_inf curve of "
        f"{len(trials)} trials: hotter gains less than {tol:.3f} N"
    )
    if onset <= temps[0]:
        msg += f"; the plateau is reached at the lowest T_SET tested ({temps[0]:g} degC), it may start lower"
    return CurveResult("ok", rec, ci, msg, notes=notes, **common)
