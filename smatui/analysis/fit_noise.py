"""Parameter uncertainty of a least-squares fit when the per-cycle residuals are correlated.

A bundle's force wanders from cycle to cycle (slack, temperature, friction), so neighbouring residuals
of a decay fit are correlated. The textbook covariance s^2 (J'J)^-1 assumes independent residuals
and then covers the truth far less often than it claims (51 % for a nominal 95 % at AR(1) rho 0.8).

Here the residuals are modelled as AR(1) in the cycle number, corr(e_i, e_j) = rho^|v_i - v_j|
(missing cycles widen the gap), and the covariance is the sandwich

    cov = (J'J)^-1 J' S J (J'J)^-1,   S_ij = s^2 rho^|v_i - v_j|,   s^2 = RSS / (n - p).

rho is the lag-1 autocorrelation of the residuals over consecutive cycles, corrected for its known
downward bias (Marriott-Pope, (1 + 3 rho) / n, plus p / n for the fitted parameters), and floored at 0
(a negative estimate from a short trial is not trusted to narrow the interval). With rho = 0 this is the
ordinary covariance. The interval uses Student's t with the effective degrees of freedom
n_eff - p, n_eff = n (1 - rho) / (1 + rho): a trial of 100 cycles at rho 0.8 holds as much information
about a mean as 11 independent cycles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import stdtrit

RHO_MAX = 0.98  # beyond this the residuals are a random walk and no interval is meaningful


@dataclass(frozen=True)
class NoiseModel:
    """Residual noise of a fit: marginal SD, AR(1) coefficient, effective sample size."""

    sd_n: float
    rho: float
    n: int
    n_params: int

    @property
    def n_eff(self) -> float:
        return self.n * (1.0 - self.rho) / (1.0 + self.rho)

    @property
    def dof(self) -> float:
        return max(self.n_eff - self.n_params, 1.0)

    def t95(self) -> float:
        """Two-sided 95 % Student t quantile at the effective degrees of freedom."""
        return float(stdtrit(self.dof, 0.975))


def lag1_rho(v: np.ndarray, resid: np.ndarray, n_params: int) -> float:
    """Bias-corrected lag-1 autocorrelation of residuals ordered by cycle ``v`` (pairs one cycle apart)."""
    r = resid - resid.mean()
    adjacent = np.flatnonzero(np.diff(v) == 1)
    den = float(np.sum(r * r))
    if adjacent.size < 3 or den <= 0:
        return 0.0
    raw = float(np.sum(r[adjacent] * r[adjacent + 1])) / den * r.size / adjacent.size
    n = r.size
    corrected = raw + (1.0 + 3.0 * raw + n_params) / n
    return float(min(max(corrected, 0.0), RHO_MAX))


def noise_model(v, resid, n_params: int) -> NoiseModel:
    v = np.asarray(v, dtype=float)
    resid = np.asarray(resid, dtype=float)
    n = resid.size
    sd = math.sqrt(float(np.sum(resid**2)) / max(n - n_params, 1))
    return NoiseModel(sd, lag1_rho(v, resid, n_params), n, n_params)


def ar1_covariance(v, jac: np.ndarray, noise: NoiseModel) -> np.ndarray:
    """Sandwich covariance of the parameters under AR(1) residuals (see module docstring)."""
    v = np.asarray(v, dtype=float)
    corr = noise.rho ** np.abs(v[:, None] - v[None, :]) if noise.rho > 0 else np.eye(v.size)
    bread = np.linalg.pinv(jac.T @ jac, rcond=1e-12, hermitian=True)
    meat = jac.T @ (corr * noise.sd_n**2) @ jac
    return bread @ meat @ bread


@dataclass(frozen=True)
class Slope:
    """A straight line through (v, y): slope per cycle, its AR(1)-aware SE, and t = slope / SE."""

    slope_per_cycle: float
    se: float
    span: float

    @property
    def t(self) -> float:
        return self.slope_per_cycle / self.se if self.se > 0 else math.inf * np.sign(self.slope_per_cycle)


def tail_slope(v, y, noise: NoiseModel | None = None) -> Slope:
    """Least-squares slope of y against v, with the AR(1) covariance of its residuals.

    ``noise`` (e.g. the decay fit's residual SD and rho over the whole trial) replaces the estimate from
    the line's own residuals: over a curved stretch those hold the curvature, not only the noise, and a
    rho from a few points is biased low (an underestimated rho makes a wander look like a trend)."""
    v = np.asarray(v, dtype=float)
    y = np.asarray(y, dtype=float)
    jac = np.column_stack((np.ones_like(v), v - v.mean()))
    coef, *_ = np.linalg.lstsq(jac, y, rcond=None)
    resid = y - jac @ coef
    own = noise_model(v, resid, 2)
    noise = own if noise is None else NoiseModel(noise.sd_n, noise.rho, own.n, 2)
    cov = ar1_covariance(v, jac, noise)
    return Slope(float(coef[1]), float(math.sqrt(max(cov[1, 1], 0.0))), float(np.ptp(v)))
