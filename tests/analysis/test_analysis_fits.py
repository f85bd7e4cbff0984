"""Decay fits on synthetic data with known long-life force c."""

import math

import numpy as np
import pytest

from smatui.analysis import fits
from smatui.analysis.fits import decay_curve, fit_decay, fit_model

V = np.arange(1, 101)


def noisy(y, seed, sd=0.03):
    return y + np.random.default_rng(seed).normal(0, sd, y.size)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("selection", ["rmse", "aicc"])
def test_single_decay_recovers_c_within_3_percent(seed, selection):
    c = 1.55
    y = noisy(0.65 * np.exp(-0.06 * V) + c, seed)
    f = fit_decay(V, y, selection=selection)
    assert f.ok, f.message
    assert f.f_inf_n == pytest.approx(c, rel=0.03)
    lo, hi = f.f_inf_ci_n
    assert lo < f.f_inf_n < hi
    assert f.selection == selection
    assert f.rmse_n == pytest.approx(0.03, rel=0.3)  # residual ~ the noise


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("selection", ["rmse", "aicc"])
def test_double_decay_recovers_c_within_3_percent(seed, selection):
    c = 1.5
    y = noisy(0.35 * np.exp(-0.5 * V) + 0.45 * np.exp(-0.04 * V) + c, seed, sd=0.02)
    f = fit_decay(V, y, selection=selection)
    assert f.ok, f.message
    assert f.model == "double"
    assert f.f_inf_n == pytest.approx(c, rel=0.03)
    assert f.params["b"] >= f.params["g"]  # a/b is the fast term
    lo, hi = f.f_inf_ci_n
    assert lo < c < hi


def test_double_term_fitted_to_noise_is_not_eligible():
    # seed 9: the unguarded double fit puts its spare term on noise and its c is 11 % off
    y = noisy(0.65 * np.exp(-0.05 * V) + 1.55, seed=9)
    double = fit_model("double", V, y)
    assert double.status == "not_identifiable"
    assert "standard errors of zero" in double.message
    assert abs(double.params["c"] - 1.55) / 1.55 > 0.05
    f = fit_decay(V, y)
    assert f.model == "single"
    assert f.f_inf_n == pytest.approx(1.55, rel=0.03)


def test_selection_rules_differ_when_double_is_barely_better(monkeypatch):
    n = 100
    rss_single, rss_double = 0.0400, 0.0396  # double 1 % better in RSS: lower RMSE, but not worth 2 parameters
    cands = {
        "single": fits.ModelFit(
            "single",
            "ok",
            "",
            {"a": 0.6, "b": 0.05, "c": 1.5},
            {"a": 0.01, "b": 0.001, "c": 0.01},
            math.sqrt(rss_single / n),
            fits._aicc(rss_single, n, 3),
        ),
        "double": fits.ModelFit(
            "double",
            "ok",
            "",
            {"a": 0.3, "b": 0.3, "d": 0.3, "g": 0.04, "c": 1.45},
            {"a": 0.05, "b": 0.05, "d": 0.05, "g": 0.01, "c": 0.02},
            math.sqrt(rss_double / n),
            fits._aicc(rss_double, n, 5),
        ),
    }
    monkeypatch.setattr(fits, "fit_model", lambda model, v, y: cands[model])
    y = np.ones(n)
    by_rmse = fit_decay(V, y, selection="rmse")
    by_aicc = fit_decay(V, y, selection="aicc")
    assert (by_rmse.model, by_rmse.selection, by_rmse.f_inf_n) == ("double", "rmse", 1.45)
    assert (by_aicc.model, by_aicc.selection, by_aicc.f_inf_n) == ("single", "aicc", 1.5)
    # (the interval is recomputed from the data's residuals: see test_analysis_fit_noise.py)


def test_aicc_formula():
    # k counts the noise variance: single 3 + 1, double 5 + 1
    assert fits._aicc(2.0, 100, 3) == pytest.approx(100 * math.log(0.02) + 8 + 40 / 95)
    assert fits._aicc(2.0, 7, 5) == math.inf  # n - k - 1 <= 0


def test_aicc_picks_single_on_one_decay():
    for seed in range(5):
        y = noisy(0.6 * np.exp(-0.08 * V) + 1.6, seed, sd=0.01)
        f = fit_decay(V, y, selection="aicc")
        assert f.model == "single" and f.selection == "aicc"
        assert f.f_inf_n == pytest.approx(1.6, rel=0.01)


def test_rising_trial_fits_with_negative_amplitude():
    y = noisy(1.4 - 0.5 * np.exp(-0.1 * V), seed=2)
    f = fit_decay(V, y)
    assert f.ok and f.f_inf_n == pytest.approx(1.4, rel=0.03)
    assert f.params["a"] < 0


def test_too_few_cycles_gives_no_number():
    f = fit_decay(V[:7], 1.5 + 0.5 * np.exp(-0.1 * V[:7]))
    assert f.status == "too_few_cycles"
    assert f.f_inf_n is None and f.f_inf_ci_n is None and f.model is None and f.rmse_n is None
    assert "7 valid cycles" in f.message
    with pytest.raises(ValueError):
        f.predict([1, 2])


def test_nan_cycles_are_dropped_before_counting():
    y = 1.5 + 0.5 * np.exp(-0.1 * V[:10])
    y[[1, 3, 5]] = np.nan
    assert fit_decay(V[:10], y).status == "too_few_cycles"


def test_no_convergence_is_reported_not_a_number(monkeypatch):
    def fail(*a, **k):
        raise RuntimeError("Optimal parameters not found: The maximum number of function evaluations is exceeded.")

    monkeypatch.setattr(fits, "curve_fit", fail)
    f = fit_decay(V, noisy(0.5 * np.exp(-0.05 * V) + 1.5, 0))
    assert f.status == "no_convergence"
    assert f.f_inf_n is None and f.f_inf_ci_n is None
    assert "did not converge" in f.message


def test_slow_decay_at_rate_bound_is_flagged():
    y = noisy(1.0 * np.exp(-0.002 * V) + 0.8, 4, sd=0.01)  # time constant 500 cycles, trial 100
    m = fit_model("single", V, y)
    assert "lower bound" in m.message


def test_bootstrap_interval_is_close_to_covariance_interval():
    y = noisy(0.65 * np.exp(-0.06 * V) + 1.55, 5)
    cov = fit_decay(V, y)
    boot = fit_decay(V, y, ci="bootstrap", n_boot=60, seed=1)
    assert boot.ci_method == "bootstrap" and boot.f_inf_n == cov.f_inf_n
    w_cov = cov.f_inf_ci_n[1] - cov.f_inf_ci_n[0]
    w_boot = boot.f_inf_ci_n[1] - boot.f_inf_ci_n[0]
    assert 0.4 < w_boot / w_cov < 2.5
    assert boot.f_inf_ci_n[0] < boot.f_inf_n < boot.f_inf_ci_n[1]


def test_predict_matches_decay_curve_and_bad_options_are_refused():
    y = noisy(0.65 * np.exp(-0.06 * V) + 1.55, 0)
    f = fit_decay(V, y)
    assert np.allclose(f.predict(V), decay_curve(f.model, f.params, V))
    assert math.isclose(float(f.predict([1e6])[0]), f.f_inf_n, rel_tol=1e-9)
    with pytest.raises(ValueError):
        fit_decay(V, y, selection="bic")
    with pytest.raises(ValueError):
        fit_decay(V, y, ci="jackknife")
