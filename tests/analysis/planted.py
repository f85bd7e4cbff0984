"""Planted per-cycle F_max series with known truth, shared by the fit tests and benchmarks/fit_coverage.py."""

from __future__ import annotations

import numpy as np

V = np.arange(1, 101, dtype=float)


def ar1(n: int, rho: float, sd: float, rng: np.random.Generator) -> np.ndarray:
    """Stationary AR(1) noise with marginal SD ``sd``."""
    e = np.empty(n)
    e[0] = rng.normal(0, sd)
    innov = rng.normal(0, sd * np.sqrt(1 - rho**2), n)
    for i in range(1, n):
        e[i] = rho * e[i - 1] + innov[i]
    return e


def decay(v, a=0.65, b=0.06, c=1.55):
    return a * np.exp(-b * np.asarray(v, dtype=float)) + c


def family(name: str, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float]:
    """(cycles, f_max_n, true F_inf) for one draw of a named family (see benchmarks/fit_coverage.py)."""
    if name == "white":
        return V, decay(V) + rng.normal(0, 0.03, V.size), 1.55
    if name == "ar1":
        return V, decay(V) + ar1(V.size, 0.8, 0.03, rng), 1.55
    if name == "slow":  # half of the decay still ahead after 100 cycles
        return V, decay(V, 0.6, 0.005, 1.0) + rng.normal(0, 0.03, V.size), 1.0
    if name == "short":  # 10 cycles of a rate-0.05 decay
        v = V[:10]
        return v, decay(v, 0.65, 0.05, 1.55) + rng.normal(0, 0.03, v.size), 1.55
    if name == "outliers":  # a dropped load cell at the end, a glitch cycle, a spike at cycle 1
        y = decay(V) + rng.normal(0, 0.03, V.size)
        y[-5:] = 0.2
        y[int(rng.integers(20, 90))] -= 0.5
        y[0] = 6.0
        return V, y, 1.55
    raise ValueError(f"unknown family {name!r}")


FAMILIES = ("white", "ar1", "slow", "short", "outliers")


def visible_t(v: np.ndarray, truth: np.ndarray, sd: float, rho: float) -> float:
    """t statistic a straight line would give the noise-free truth: how visible the decay is in the trial."""
    x = v - v.mean()
    slope = np.sum(x * (truth - truth.mean())) / np.sum(x * x)
    return float(abs(slope) * np.sqrt(np.sum(x * x)) / (sd * np.sqrt((1 + rho) / (1 - rho))))


def random_case(rng: np.random.Generator):
    """A random planted trial: (cycles, f_max_n, true F_inf), or None when the decay still to come after
    the trial is large but invisible inside it (no method can know F_inf from such data)."""
    n = int(rng.integers(8, 151))
    v = np.arange(1, n + 1, dtype=float)
    c, a = rng.uniform(0.8, 2.0), rng.uniform(-0.8, 1.0)
    b = float(np.exp(rng.uniform(np.log(0.003), np.log(0.8))))
    sd = float(np.exp(rng.uniform(np.log(0.005), np.log(0.06))))
    rho = float(rng.choice([0.0, 0.0, 0.5, 0.8]))
    truth = decay(v, a, b, c)
    if abs(a) * np.exp(-b * n) > 0.02 * c and visible_t(v, truth, sd, rho) < 4:
        return None
    noise = ar1(n, rho, sd, rng) if rho else rng.normal(0, sd, n)
    return v, truth + noise, c
