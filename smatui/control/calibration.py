"""Identify the linear thermal model from a random-PWM run.

Two fits of T[k+1] = a1*T[k] + a2*u[k] + a3:

* ``equation_error``: ordinary least squares of the one-step prediction (the paper's "linear data fit").
  Fast and unique, but biased when the thermocouple lags or the plant is not linear.
* ``output_error``: minimise the free-run error (simulate from the first sample with the recorded duty),
  started from the least-squares answer. On real logs it predicts far better over many steps, which is
  what the supervisor's steady state depends on.

Both are scored on a held-out tail of the data: one-step RMSE and free-run RMSE.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from ..core.errors import CalibrationError
from ..core.model import ModelError, ThermalModel

FIT_METHODS = ("output_error", "equation_error")


@dataclass(frozen=True)
class CalibrationResult:
    model: ThermalModel
    method: str
    one_step_rmse_c: float
    free_run_rmse_c: float
    samples: int
    train_samples: int
    test_samples: int

    def to_json(self) -> dict:
        m = self.model
        return {
            "t_amb_c": round(m.t_amb_c, 4),
            "alpha1": round(m.alpha1, 6),
            "alpha2": round(m.alpha2, 5),
            "dt_s": m.dt_s,
            "a1": round(m.a1, 7),
            "a2": round(m.a2, 6),
            "a3": round(m.a3, 6),
            "one_step_rmse_c": round(self.one_step_rmse_c, 4),
            "free_run_rmse_c": round(self.free_run_rmse_c, 4),
            "samples": self.samples,
            "method": self.method,
            "train_samples": self.train_samples,
            "test_samples": self.test_samples,
        }


def one_step_rmse(model: ThermalModel, temp_c: np.ndarray, duty: np.ndarray) -> float:
    pred = model.a1 * temp_c[:-1] + model.a2 * duty[:-1] + model.a3
    return float(np.sqrt(np.mean((pred - temp_c[1:]) ** 2)))


def free_run_rmse(model: ThermalModel, temp_c: np.ndarray, duty: np.ndarray) -> float:
    sim = _simulate(model.a1, model.a2, model.a3, temp_c[0], duty[:-1])
    return float(np.sqrt(np.mean((sim[1:] - temp_c[1:]) ** 2)))


def _simulate(a1: float, a2: float, a3: float, t0: float, duty: np.ndarray) -> np.ndarray:
    # T[k] = a1^k T0 + sum_j a1^(k-1-j) (a2 u_j + a3): a linear filter, done by scipy for speed.
    from scipy.signal import lfilter

    drive = a2 * duty + a3
    out = np.empty(len(duty) + 1)
    out[0] = t0
    zi = np.array([a1 * t0])
    out[1:] = lfilter([1.0], [1.0, -a1], drive, zi=zi)[0]
    return out


def fit_equation_error(temp_c: np.ndarray, duty: np.ndarray, dt_s: float) -> tuple[float, float, float]:
    x = np.column_stack([temp_c[:-1], duty[:-1], np.ones(len(temp_c) - 1)])
    coef, *_ = np.linalg.lstsq(x, temp_c[1:], rcond=None)
    return float(coef[0]), float(coef[1]), float(coef[2])


def fit_output_error(temp_c: np.ndarray, duty: np.ndarray, start: tuple[float, float, float]) -> tuple[float, float, float]:
    # Fit (a1, a2, T_amb-like offset) rather than a3 directly: a3 is tiny next to a1*T and badly scaled.
    a1_0, a2_0, a3_0 = start
    a1_0 = min(max(a1_0, 0.5), 0.9999)

    def residual(p: np.ndarray) -> np.ndarray:
        a1, a2, a3 = p
        return _simulate(a1, a2, a3, temp_c[0], duty[:-1])[1:] - temp_c[1:]

    sol = least_squares(
        residual,
        x0=np.array([a1_0, max(a2_0, 1e-3), a3_0]),
        bounds=([0.0, 0.0, -np.inf], [0.99999, np.inf, np.inf]),
        x_scale=np.array([1e-3, max(abs(a2_0), 0.1), max(abs(a3_0), 0.1)]),
        method="trf",
    )
    if not sol.success:
        raise CalibrationError(f"output-error fit did not converge ({sol.message}); record a longer run")
    return tuple(float(v) for v in sol.x)


def calibrate(
    temp_c: np.ndarray,
    duty: np.ndarray,
    dt_s: float = 0.2,
    method: str = "output_error",
    holdout: float = 0.3,
) -> CalibrationResult:
    """Fit the model on the first (1 - holdout) of the data, score it on the held-out rest."""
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
        raise CalibrationError(f"only {n} usable samples: record at least 100 (20 s at 0.2 s), the paper used 10 minutes")
    if np.ptp(duty) < 0.05 or np.ptp(temp_c) < 5.0:
        raise CalibrationError("the duty or temperature barely changes: the run did not excite the wire; check the heater")
    n_train = int(round(n * (1.0 - holdout)))
    train_t, train_u = temp_c[:n_train], duty[:n_train]
    test_t, test_u = temp_c[n_train - 1 :], duty[n_train - 1 :]
    coef = fit_equation_error(train_t, train_u, dt_s)
    if method == "output_error":
        coef = fit_output_error(train_t, train_u, coef)
    try:
        model = ThermalModel(*coef, dt_s=dt_s)
    except ModelError as exc:
        raise CalibrationError(f"the fitted model is not usable: {exc}") from None
    if len(test_t) < 10:
        test_t, test_u = temp_c, duty
    return CalibrationResult(
        model=model,
        method=method,
        one_step_rmse_c=one_step_rmse(model, test_t, test_u),
        free_run_rmse_c=free_run_rmse(model, test_t, test_u),
        samples=n,
        train_samples=n_train,
        test_samples=len(test_t),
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


def synthetic_run(model: ThermalModel, duty: np.ndarray, noise_c: float, seed: int = 0, t0_c: float | None = None) -> np.ndarray:
    """The model's response to ``duty`` plus white measurement noise (for tests and benchmarks)."""
    rng = np.random.default_rng(seed)
    t0 = model.t_amb_c if t0_c is None else t0_c
    clean = _simulate(model.a1, model.a2, model.a3, t0, duty[:-1])
    return clean + rng.normal(0.0, noise_c, len(clean)) if noise_c > 0 else clean


def random_pwm_duties(n: int, dt_s: float = 0.2, duty_max: float = 0.6, switch_min_s: float = 1.0,
                      switch_max_s: float = 8.0, seed: int = 0) -> np.ndarray:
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


def implausible(fit: CalibrationResult) -> str:
    """Why a fit should not be accepted for a bundle ('' when it looks like a real wire)."""
    m = fit.model
    if not 0.0 <= m.t_amb_c <= 60.0:
        return f"its ambient temperature {m.t_amb_c:.0f} degC is not a room temperature"
    if fit.free_run_rmse_c > 5.0:
        return f"its free-run error {fit.free_run_rmse_c:.1f} degC is above 5 degC"
    return ""
