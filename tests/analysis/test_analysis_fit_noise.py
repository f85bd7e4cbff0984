"""AR(1)-aware interval of F_inf: unit checks and a seeded Monte Carlo of its coverage."""

import numpy as np
import pytest
from planted import V, ar1, decay, family

from smatui.analysis.fit_noise import NoiseModel, ar1_covariance, lag1_rho, noise_model, tail_slope
from smatui.analysis.fits import fit_decay


def test_white_noise_covariance_is_the_ordinary_one():
    rng = np.random.default_rng(0)
    jac = np.column_stack((np.ones(50), np.linspace(0, 1, 50)))
    noise = NoiseModel(0.1, 0.0, 50, 2)
    expected = 0.01 * np.linalg.inv(jac.T @ jac)
    assert np.allclose(ar1_covariance(np.arange(50), jac, noise), expected)
    assert noise.dof == 48 and noise.t95() == pytest.approx(2.0106, abs=1e-3)
    assert rng is not None


def test_correlated_noise_widens_the_mean_by_the_long_run_factor():
    v = np.arange(1000.0)
    jac = np.ones((1000, 1))
    var_white = ar1_covariance(v, jac, NoiseModel(1.0, 0.0, 1000, 1))[0, 0]
    var_ar = ar1_covariance(v, jac, NoiseModel(1.0, 0.8, 1000, 1))[0, 0]
    assert var_ar / var_white == pytest.approx((1 + 0.8) / (1 - 0.8), rel=0.02)  # the AR(1) long-run variance
    assert NoiseModel(1.0, 0.8, 100, 3).n_eff == pytest.approx(100 * 0.2 / 1.8)


def test_rho_estimate_is_close_and_bias_corrected():
    rng = np.random.default_rng(1)
    est = [lag1_rho(V, ar1(V.size, 0.8, 1.0, rng), 3) for _ in range(200)]
    assert np.mean(est) == pytest.approx(0.8, abs=0.05)
    white = [lag1_rho(V, rng.normal(size=V.size), 3) for _ in range(200)]
    assert np.mean(white) < 0.1 and min(white) >= 0.0  # floored: a negative rho does not narrow an interval


def test_rho_uses_only_neighbouring_cycles():
    v = np.array([1, 2, 3, 10, 11, 12, 20, 21, 22], dtype=float)
    r = np.array([1, 1, 1, -1, -1, -1, 1, 1, 1], dtype=float)
    assert lag1_rho(v, r, 1) > 0.8  # the sign changes fall between gaps
    assert noise_model(v, r, 1).sd_n == pytest.approx(np.sqrt(9 / 8))


def test_tail_slope_t_is_honest_under_correlated_noise():
    rng = np.random.default_rng(2)
    ts = [tail_slope(V, ar1(V.size, 0.8, 0.03, rng)).t for _ in range(300)]
    assert np.mean(np.abs(ts) > 3) < 0.05  # a flat wander is rarely a "distinguishable slope"


def coverage(name, repeats, seed):
    rng = np.random.default_rng(seed)
    hits = ok = 0
    for _ in range(repeats):
        v, y, truth = family(name, rng)
        f = fit_decay(v, y)
        if f.ok:
            ok += 1
            hits += f.f_inf_ci_n[0] <= truth <= f.f_inf_ci_n[1]
    return hits / ok, ok / repeats


# Repeats: enough that the bound still tells a broken interval from this one. The ordinary covariance covered the
# truth 51 % of the time at AR(1) rho 0.8: with p = 0.51, reaching 85 % by chance has binomial probability 7e-6 over
# 40 ok trials (white) and 2e-11 over the ~88 ok of 100 (ar1). The interval itself covers 96.5 % (white) and 91.5 %
# (ar1, 88 % ok) over 600 draws of this seed, so it falls below the 85 % (or 80 % ok) bound by chance with
# probability 0.04 % (white) and 1.6 % (ar1): ar1 needs its 100, white does not.
@pytest.mark.parametrize("name,repeats", [("white", 40), ("ar1", 100)])
def test_monte_carlo_coverage_of_the_95_percent_interval(name, repeats):
    cover, ok_rate = coverage(name, repeats, seed=2026)
    assert cover >= 0.85, f"{name}: coverage {cover:.2f}"
    assert ok_rate >= 0.8  # not bought by refusing the hard trials


def test_bootstrap_interval_also_covers_correlated_noise():
    rng = np.random.default_rng(5)
    hits = n = 0
    for _ in range(25):
        y = decay(V) + ar1(V.size, 0.8, 0.03, rng)
        f = fit_decay(V, y, ci="bootstrap", n_boot=40, seed=1)
        if f.ok:
            n += 1
            hits += f.f_inf_ci_n[0] <= 1.55 <= f.f_inf_ci_n[1]
    assert n >= 15 and hits / n >= 0.75  # few repeats: a loose bound (the block bootstrap had 13 of 22)
