"""Identify the linear thermal model from a random-PWM run, and say when the result must not be trusted.

Two fits of T[k+1] = a1*T[k] + a2*u[k] + a3:

* ``equation_error``: least squares of the one-step prediction (the paper's "linear data fit"), with bounds
  (``scipy.optimize.lsq_linear``) so it can never return an unstable (a1 >= 1) or non-heating (a2 <= 0) model.
  Fast and unique, but biased when the thermocouple lags or the plant is not linear.
* ``output_error``: minimise the free-run error (simulate from the first sample with the recorded duty),
  started from the least-squares answer. On real logs it predicts far better over many steps, which is
  what the supervisor's steady state depends on.

Both are scored on one held-out window (``holdout`` of the data) chosen so that it heats as much of the time as
the whole run does (a tail that is mostly idle flatters the error); the model is fitted on the rest, one or two
stretches, each simulated from its own first sample. ``check_plausible`` then decides whether the model may be
used: a failed check refuses it, with a line saying what to record instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import least_squares, lsq_linear
from scipy.signal import find_peaks, lfilter

from ..core.errors import CalibrationError
from ..core.model import ModelError, ThermalModel

FIT_METHODS = ("output_error", "equation_error")
#: A sample counts as heating when the duty that led to it was at least this (the rest is idle or cooling).
HEATING_DUTY = 0.05
# Bounds of both fits: strictly inside what ThermalModel accepts, so a bound-hit is still a model the checks can judge.
_A1_BOUNDS = (1e-3, 1.0 - 1e-6)
_A2_MIN = 1e-6
#: How much of the run the held-out window may heat more or less often than the whole run and still count as
#: representative; among the windows that qualify the latest wins (the tail, as before, when it is fine).
_HOLDOUT_SHARE_SLACK = 0.02


@dataclass(frozen=True)
class Limits:
    """What a fit must satisfy to be used (see ``check_plausible``). Defaults are for thin Nitinol wires in air."""

    # Fitted T_amb vs the room. Cooling grows faster than linearly with temperature (convection, radiation), so a
    # linear fit over a wide range sees a warmer ambient, the more so the hotter the run went: on the simulated rig
    # +7 degC with a 110 degC ceiling, +25 degC with a 180 degC ceiling, and both models hold T_SET within 0.5 degC.
    room_below_c: float = 10.0
    room_above_c: float = 10.0
    room_above_per_c: float = 0.15  # more allowed above the room per degC the run rose above it
    alpha1_range_per_s: tuple[float, float] = (-2.0, -0.005)  # cooling time constant 0.5 s .. 200 s
    alpha2_range_c_per_s: tuple[float, float] = (2.0, 400.0)  # heating rate at full duty
    min_duty_changes: int = 10  # random PWM changes level every few seconds; a few pulses do not identify the model
    min_time_constants: float = 5.0  # the run must last this many cooling time constants, or T_amb is extrapolated
    min_rise_c: float = 25.0  # hottest sample above the room
    min_heating_share: float = 0.10  # of the held-out window's samples, heater on
    max_free_run_rmse_heating_c: float = 5.0  # held-out free-run error while heating
    max_peak_underprediction_c: float = 10.0  # worst held-out peak the model predicts too cool


DEFAULT_LIMITS = Limits()


@dataclass(frozen=True)
class Check:
    name: str
    ok: bool
    detail: str
    todo: str = ""  # what to record or do instead, when it failed

    def to_json(self) -> dict:
        return {"name": self.name, "ok": self.ok, "detail": self.detail, "todo": self.todo}


@dataclass(frozen=True)
class DataSummary:
    """What the checks need to know about the data, beside the model."""

    room_temp_c: float  # from the samples before the heater first came on (or as given)
    t_max_seen_c: float
    duty_changes: int
    duty_span: float
    holdout_heating_share: float


@dataclass(frozen=True)
class CalibrationResult:
    model: ThermalModel
    method: str
    one_step_rmse_c: float
    free_run_rmse_c: float
    samples: int
    train_samples: int
    test_samples: int
    free_run_rmse_heating_c: float | None = None
    peak_error_c: float | None = None  # median over held-out peaks of predicted - measured (negative: too cool)
    peak_underprediction_c: float | None = None  # the worst held-out peak predicted too cool (>= 0)
    peaks_scored: int = 0
    test_start_sample: int = 0
    data: DataSummary | None = None
    checks: tuple[Check, ...] = field(default=())

    @property
    def accepted(self) -> bool:
        return bool(self.checks) and all(c.ok for c in self.checks)  # an unchecked fit is not accepted

    @property
    def t_max_seen_c(self) -> float | None:
        return self.data.t_max_seen_c if self.data else None

    def refusal(self) -> str:
        """One line saying why the model is refused and what to record instead ('' when accepted)."""
        if self.accepted:
            return ""
        failed = [c for c in self.checks if not c.ok]
        if not failed:
            return "calibration refused: the fit was not checked; fit it with calibrate()"
        more = f" (and {len(failed) - 1} more check{'s' if len(failed) > 2 else ''} failed)" if len(failed) > 1 else ""
        return f"calibration refused: {failed[0].detail}{more}; {failed[0].todo}"

    def to_json(self) -> dict:
        m = self.model
        d = self.data
        return {
            "t_amb_c": round(m.t_amb_c, 4),
            "alpha1": round(m.alpha1, 6),
            "alpha2": round(m.alpha2, 5),
            "dt_s": m.dt_s,
            # Full precision: the coefficients must load back into the same model (a rounded a2 could read as 0).
            "a1": m.a1,
            "a2": m.a2,
            "a3": m.a3,
            "one_step_rmse_c": round(self.one_step_rmse_c, 4),
            "free_run_rmse_c": round(self.free_run_rmse_c, 4),
            "samples": self.samples,
            "method": self.method,
            "train_samples": self.train_samples,
            "test_samples": self.test_samples,
            "test_start_sample": self.test_start_sample,
            "free_run_rmse_heating_c": _round(self.free_run_rmse_heating_c),
            "peak_error_c": _round(self.peak_error_c),
            "peak_underprediction_c": _round(self.peak_underprediction_c),
            "peaks_scored": self.peaks_scored,
            "room_temp_c": _round(d.room_temp_c) if d else None,
            "t_max_seen_c": _round(d.t_max_seen_c) if d else None,
            "checks": [c.to_json() for c in self.checks],
            "accepted": self.accepted,
        }


def _round(x: float | None, digits: int = 4) -> float | None:
    return None if x is None else round(float(x), digits)


# --- scores ---------------------------------------------------------------------------------------------
def one_step_rmse(model: ThermalModel, temp_c: np.ndarray, duty: np.ndarray) -> float:
    pred = model.a1 * temp_c[:-1] + model.a2 * duty[:-1] + model.a3
    return float(np.sqrt(np.mean((pred - temp_c[1:]) ** 2)))


def free_run_rmse(model: ThermalModel, temp_c: np.ndarray, duty: np.ndarray) -> float:
    sim = _simulate(model.a1, model.a2, model.a3, temp_c[0], duty[:-1])
    return float(np.sqrt(np.mean((sim[1:] - temp_c[1:]) ** 2)))


def free_run_rmse_heating(model: ThermalModel, temp_c: np.ndarray, duty: np.ndarray) -> float | None:
    """Free-run RMSE over the samples the heater was driving (None when there are none)."""
    sim = _simulate(model.a1, model.a2, model.a3, temp_c[0], duty[:-1])
    heating = duty[:-1] >= HEATING_DUTY
    if not heating.any():
        return None
    return float(np.sqrt(np.mean((sim[1:][heating] - temp_c[1:][heating]) ** 2)))


def peak_errors(
    model: ThermalModel,
    temp_c: np.ndarray,
    duty: np.ndarray,
    dt_s: float,
    prominence_c: float = 5.0,
    window_s: float = 2.0,
) -> np.ndarray:
    """Predicted minus measured temperature at each clear peak of the measurement (negative: predicted too cool).

    The prediction's maximum within ``window_s`` of the measured peak is used: the thermocouple lags the wire.
    """
    sim = _simulate(model.a1, model.a2, model.a3, temp_c[0], duty[:-1])
    peaks, _ = find_peaks(temp_c, prominence=prominence_c)
    w = max(1, int(round(window_s / dt_s)))
    return np.array([sim[max(0, p - w) : p + w + 1].max() - temp_c[p] for p in peaks])


def _simulate(a1: float, a2: float, a3: float, t0: float, duty: np.ndarray) -> np.ndarray:
    # T[k] = a1^k T0 + sum_j a1^(k-1-j) (a2 u_j + a3): a linear filter, done by scipy for speed.
    drive = a2 * duty + a3
    out = np.empty(len(duty) + 1)
    out[0] = t0
    zi = np.array([a1 * t0])
    out[1:] = lfilter([1.0], [1.0, -a1], drive, zi=zi)[0]
    return out


# --- fits -----------------------------------------------------------------------------------------------
Segments = list[tuple[np.ndarray, np.ndarray]]  # (temp_c, duty) stretches, each free of gaps


def fit_equation_error(segments: Segments) -> tuple[float, float, float]:
    """Bounded one-step least squares over the stretches: a1 in (0, 1), a2 > 0, so never unstable or non-heating."""
    x = np.vstack([np.column_stack([t[:-1], u[:-1], np.ones(len(t) - 1)]) for t, u in segments])
    y = np.concatenate([t[1:] for t, _ in segments])
    # Columns differ by ~100x (degC vs duty vs 1): scale them so the bounded solver is well conditioned.
    scale = np.maximum(np.abs(x).max(axis=0), 1e-9)
    lo = np.array([_A1_BOUNDS[0], _A2_MIN, -np.inf]) * scale
    hi = np.array([_A1_BOUNDS[1], np.inf, np.inf]) * scale
    coef = lsq_linear(x / scale, y, bounds=(lo, hi), method="bvls").x / scale
    return float(coef[0]), float(coef[1]), float(coef[2])


def fit_output_error(segments: Segments, start: tuple[float, float, float]) -> tuple[float, float, float]:
    """Free-run least squares over the stretches (each simulated from its own first sample), from ``start``."""
    a1_0, a2_0, a3_0 = start
    a1_0 = min(max(a1_0, 0.5), 0.9999)

    def residual(p: np.ndarray) -> np.ndarray:
        a1, a2, a3 = p
        return np.concatenate([_simulate(a1, a2, a3, t[0], u[:-1])[1:] - t[1:] for t, u in segments])

    sol = least_squares(
        residual,
        x0=np.array([a1_0, max(a2_0, 1e-3), a3_0]),
        bounds=([_A1_BOUNDS[0], _A2_MIN, -np.inf], [_A1_BOUNDS[1], np.inf, np.inf]),
        x_scale=np.array([1e-3, max(abs(a2_0), 0.1), max(abs(a3_0), 0.1)]),
        method="trf",
    )
    if not sol.success:
        raise CalibrationError(f"output-error fit did not converge ({sol.message}); record a longer run")
    a1, a2, a3 = (float(v) for v in sol.x)
    return a1, a2, a3


def choose_holdout(duty: np.ndarray, n_test: int) -> int:
    """Start of the held-out window: it heats about as often as the whole run (latest such window wins)."""
    heat = (np.asarray(duty) >= HEATING_DUTY).astype(float)
    n = len(heat)
    if n_test >= n:
        return 0
    cums = np.concatenate([[0.0], np.cumsum(heat)])
    starts = np.arange(0, n - n_test + 1)
    share = (cums[starts + n_test] - cums[starts]) / n_test
    gap = np.abs(share - heat.mean())
    ok = np.flatnonzero(gap <= gap.min() + _HOLDOUT_SHARE_SLACK)
    return int(starts[ok[-1]])


def room_reading(temp_c: np.ndarray, duty: np.ndarray, dt_s: float) -> float:
    """The room temperature as the run saw it: the samples before the heater first came on (at most 5 s)."""
    on = np.flatnonzero(duty >= HEATING_DUTY)
    first = int(on[0]) if len(on) else len(temp_c)
    idle = temp_c[: max(1, min(first + 1, int(round(5.0 / dt_s))))]  # sample `first` is read before its duty acts
    return float(np.median(idle))


def calibrate(
    temp_c: np.ndarray,
    duty: np.ndarray,
    dt_s: float = 0.2,
    method: str = "output_error",
    holdout: float = 0.3,
    room_temp_c: float | None = None,
    limits: Limits = DEFAULT_LIMITS,
) -> CalibrationResult:
    """Fit the model outside a held-out window, score it inside, and run the plausibility checks.

    A result whose checks fail is still returned (``accepted`` is False, ``refusal()`` says why) so that it can be
    shown; data that cannot be fitted at all raise CalibrationError.
    """
    temp_c = np.asarray(temp_c, dtype=float)
    duty = np.asarray(duty, dtype=float)
    if method not in FIT_METHODS:
        raise CalibrationError(f"unknown fit method '{method}': use {' or '.join(FIT_METHODS)}")
    if temp_c.shape != duty.shape or temp_c.ndim != 1:
        raise CalibrationError("temperature and duty must be 1-D series of equal length")
    ok = np.isfinite(temp_c) & np.isfinite(duty)
    if not ok.all():
        # Keep the longest gap-free stretch: a free run cannot jump across missing samples.
        temp_c, duty = _longest_finite_run(temp_c, duty, ok)
    n = len(temp_c)
    if n < 100:
        raise CalibrationError(
            f"only {n} usable samples: record at least 100 (20 s at 0.2 s), the paper used 10 minutes"
        )
    if np.ptp(duty) < 0.05 or np.ptp(temp_c) < 5.0:
        raise CalibrationError(
            "the duty or temperature barely changes: the run did not excite the wire; check the heater"
        )
    n_test = n - int(round(n * (1.0 - holdout)))
    if n_test < 10:
        start, train = 0, [(temp_c, duty)]
        test_t, test_u = temp_c, duty
    else:
        start = choose_holdout(duty[:-1], n_test)
        stop = start + n_test
        # The window shares its edge samples with the stretches beside it, as the old tail split did.
        train = [(temp_c[a:b], duty[a:b]) for a, b in ((0, start + 1), (stop - 1, n)) if b - a >= 2]
        test_t, test_u = temp_c[start:stop], duty[start:stop]
    coef = fit_equation_error(train)
    if method == "output_error":
        coef = fit_output_error(train, coef)
    try:
        model = ThermalModel(*coef, dt_s=dt_s)
    except ModelError as exc:  # the bounds keep the fits inside; this guards the guard
        raise CalibrationError(f"the fitted model is not usable: {exc}") from None
    peaks = peak_errors(model, test_t, test_u, dt_s)
    heat = test_u[:-1] >= HEATING_DUTY
    summary = DataSummary(
        room_temp_c=float(room_temp_c) if room_temp_c is not None else room_reading(temp_c, duty, dt_s),
        t_max_seen_c=float(temp_c.max()),
        duty_changes=int(np.count_nonzero(np.abs(np.diff(duty)) > 0.02)),
        duty_span=float(np.ptp(duty)),
        holdout_heating_share=float(heat.mean()) if len(heat) else 0.0,
    )
    fit = CalibrationResult(
        model=model,
        method=method,
        one_step_rmse_c=one_step_rmse(model, test_t, test_u),
        free_run_rmse_c=free_run_rmse(model, test_t, test_u),
        samples=n,
        train_samples=sum(len(t) for t, _ in train) if n_test >= 10 else n,
        test_samples=len(test_t),
        free_run_rmse_heating_c=free_run_rmse_heating(model, test_t, test_u),
        peak_error_c=float(np.median(peaks)) if len(peaks) else None,
        peak_underprediction_c=float(max(0.0, -peaks.min())) if len(peaks) else None,
        peaks_scored=len(peaks),
        test_start_sample=start,
        data=summary,
    )
    return replace(fit, checks=tuple(plausibility_checks(fit, limits=limits)))


# --- plausibility ---------------------------------------------------------------------------------------
_RECORD = "record a 10-minute random-PWM calibration starting with the wire at room temperature"


def plausibility_checks(
    fit: CalibrationResult, room_temp_c: float | None = None, limits: Limits = DEFAULT_LIMITS
) -> list[Check]:
    """Every check, passed or not, with its numbers; ``room_temp_c`` overrides the room reading taken from the data."""
    m, d, lim = fit.model, fit.data, limits
    if d is None:
        raise ValueError("this calibration result carries no data summary: fit it with calibrate()")
    room = d.room_temp_c if room_temp_c is None else float(room_temp_c)
    out = []

    def add(name: str, ok: bool, detail: str, todo: str) -> None:
        out.append(Check(name, bool(ok), detail, "" if ok else todo))

    lo1, hi1 = lim.alpha1_range_per_s
    add(
        "stable",
        lo1 <= m.alpha1 <= hi1,
        f"alpha1 {m.alpha1:.4g} /s (cooling time constant {_tau_text(m.alpha1)}); a wire in air has {lo1:g} to "
        f"{hi1:g} /s",
        "the data do not show the wire cooling on its own: " + _RECORD + " with pauses of several seconds",
    )
    lo2, hi2 = lim.alpha2_range_c_per_s
    add(
        "heats",
        lo2 <= m.alpha2 <= hi2,
        f"alpha2 {m.alpha2:.4g} degC/s at full duty; a heated wire has {lo2:g} to {hi2:g} degC/s",
        "check that this thermocouple sits on the driven wire, then " + _RECORD,
    )
    lo_amb = room - lim.room_below_c
    hi_amb = room + lim.room_above_c + lim.room_above_per_c * max(0.0, d.t_max_seen_c - room)
    add(
        "ambient",
        lo_amb <= m.t_amb_c <= hi_amb,
        f"fitted T_amb {m.t_amb_c:.1f} degC vs room {room:.1f} degC (allowed {lo_amb:.1f} to {hi_amb:.1f} degC)",
        "T_amb is only identified when the wire also cools toward the room: "
        + _RECORD
        + ", with a highest duty low enough that the wire is not held at the ceiling",
    )
    duration_s = (fit.samples - 1) * m.dt_s
    spans = duration_s * -m.alpha1  # run length in cooling time constants
    add(
        "excitation",
        d.duty_changes >= lim.min_duty_changes and d.duty_span >= 0.1 and spans >= lim.min_time_constants,
        f"{d.duty_changes} duty changes over a duty span of {d.duty_span:.2f} in {duration_s:.0f} s, "
        f"{spans:.1f} cooling time constants (need {lim.min_duty_changes}, 0.1 and {lim.min_time_constants:g})",
        "a few pulses do not identify the model: " + _RECORD,
    )
    rise = d.t_max_seen_c - room
    add(
        "heating",
        rise >= lim.min_rise_c and d.holdout_heating_share >= lim.min_heating_share,
        f"hottest sample {rise:.1f} degC above room (need {lim.min_rise_c:g}); heater on in "
        f"{100 * d.holdout_heating_share:.0f} % of the held-out window (need {100 * lim.min_heating_share:.0f} %)",
        "raise the highest duty or the ceiling and " + _RECORD,
    )
    err = fit.free_run_rmse_heating_c
    add(
        "held_out_error",
        err is not None and err <= lim.max_free_run_rmse_heating_c,
        f"held-out free-run error while heating {_c(err)} (bound {lim.max_free_run_rmse_heating_c:g} degC)",
        "the linear model does not follow this wire: " + _RECORD + ", with the default output_error method",
    )
    under = fit.peak_underprediction_c
    add(
        "peaks",
        under is None or under <= lim.max_peak_underprediction_c,
        f"worst held-out peak predicted {_c(under)} too cool over {fit.peaks_scored} peaks "
        f"(bound {lim.max_peak_underprediction_c:g} degC)",
        "a model that underpredicts heating lets the wire overshoot T_SET: " + _RECORD,
    )
    return out


def check_plausible(
    fit: CalibrationResult, room_temp_c: float | None = None, limits: Limits = DEFAULT_LIMITS
) -> list[str]:
    """Why the fit must be refused (empty when it may be used): one line per failed check, with what to do."""
    return [f"{c.detail}; {c.todo}" for c in plausibility_checks(fit, room_temp_c, limits) if not c.ok]


def _tau_text(alpha1: float) -> str:
    return f"{-1.0 / alpha1:.1f} s" if alpha1 < 0 else "none: it never cools"


def _c(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.2f} degC"


# --- extrapolation --------------------------------------------------------------------------------------
#: How far above the hottest calibration sample a T_SET may lie before the model counts as extrapolated.
EXTRAPOLATION_MARGIN_C = 15.0


def extrapolation_warning(model_doc: dict | None, t_set_c: float, margin_c: float = EXTRAPOLATION_MARGIN_C) -> str:
    """A warning when T_SET lies far above the hottest temperature the model's calibration saw ('' otherwise)."""
    seen = (model_doc or {}).get("t_max_seen_c")
    if seen is None or not math.isfinite(float(seen)) or t_set_c <= float(seen) + margin_c:
        return ""
    return (
        f"T_SET {t_set_c:g} degC is {t_set_c - float(seen):.0f} degC above the hottest temperature the calibration "
        f"saw ({float(seen):.0f} degC): the model is extrapolated there; recalibrate with a ceiling of {t_set_c:g} degC"
    )


def _longest_finite_run(temp_c: np.ndarray, duty: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    best, start, best_span = 0, None, (0, 0)
    for i, good in enumerate(np.append(ok, False)):
        if good and start is None:
            start = i
        elif not good and start is not None:
            if i - start > best:
                best, best_span = i - start, (start, i)
            start = None
    a, b = best_span
    return temp_c[a:b], duty[a:b]


def synthetic_run(
    model: ThermalModel, duty: np.ndarray, noise_c: float, seed: int = 0, t0_c: float | None = None
) -> np.ndarray:
    """The model's response to ``duty`` plus white measurement noise (for tests and benchmarks)."""
    rng = np.random.default_rng(seed)
    t0 = model.t_amb_c if t0_c is None else t0_c
    clean = _simulate(model.a1, model.a2, model.a3, t0, duty[:-1])
    return clean + rng.normal(0.0, noise_c, len(clean)) if noise_c > 0 else clean


def random_pwm_duties(
    n: int,
    dt_s: float = 0.2,
    duty_max: float = 0.6,
    switch_min_s: float = 1.0,
    switch_max_s: float = 8.0,
    seed: int = 0,
) -> np.ndarray:
    """An open-loop random-PWM sequence like the generator's (for synthetic data)."""
    rng = np.random.default_rng(seed)
    out = np.empty(n)
    i = 0
    while i < n:
        hold = max(1, int(rng.uniform(switch_min_s, switch_max_s) / dt_s))
        out[i : i + hold] = rng.uniform(0.0, duty_max)
        i += hold
    return out


def is_finite(x: float) -> bool:
    return math.isfinite(x)
