"""The fit's promise, over many planted trials: either the truth inside its interval with F_inf within
5 %, or a status that says it is not ok (issue 12: "a trial ... says it is not ok").

A 95 % interval misses the truth 5 % of the time by design, so the truth part is checked as a rate over
seeded random trials: no ok trial may be more than 5 % off, and misses stay near the nominal 5 %. The
structural part (what an ok status guarantees about the fit's own numbers) holds for every input.
"""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from planted import ar1, decay, random_case

from smatui.analysis.fits import PRECISION_REL, SETTLE_HI_REL, SETTLE_REL, fit_decay

NEEDS_MORE = {"unfinished", "no_plateau", "imprecise", "too_few_cycles"}


def test_ok_trials_hold_the_truth_over_random_planted_trials():
    rng = np.random.default_rng(12)
    ok = misses = gross = tried = 0
    while tried < 120:
        case = random_case(rng)
        if case is None:
            continue  # the decay still to come is invisible inside the trial: no data-based method can know
        tried += 1
        v, y, truth = case
        f = fit_decay(v, y)
        if not f.ok:
            continue
        ok += 1
        lo, hi = f.f_inf_ci_n
        misses += not (lo <= truth <= hi)
        gross += abs(f.f_inf_n / truth - 1) > 0.05
    assert gross == 0
    assert ok >= 40
    assert misses / ok <= 0.10, f"{misses} of {ok} ok trials missed the truth"


shapes = st.sampled_from(["decay", "double", "line", "step", "flat"])


@settings(max_examples=60, deadline=None)
@given(
    shape=shapes,
    n=st.integers(8, 140),
    c=st.floats(0.5, 2.0),
    a=st.floats(-1.0, 1.0),
    b=st.floats(0.002, 1.0),
    sd=st.floats(0.002, 0.08),
    rho=st.sampled_from([0.0, 0.5, 0.8]),
    spikes=st.integers(0, 3),
    seed=st.integers(0, 2**31 - 1),
)
def test_an_ok_status_keeps_its_promises(shape, n, c, a, b, sd, rho, spikes, seed):
    rng = np.random.default_rng(seed)
    v = np.arange(1, n + 1, dtype=float)
    if shape == "decay":
        y = decay(v, a, b, c)
    elif shape == "double":
        y = decay(v, a, b, c) + 0.3 * np.exp(-0.5 * v)
    elif shape == "line":
        y = c + a * 0.01 * v
    elif shape == "step":
        y = np.where(v < n / 2, c + abs(a) * 0.5, c)
    else:
        y = np.full(n, c)
    y = y + (ar1(n, rho, sd, rng) if rho else rng.normal(0, sd, n))
    y[rng.integers(0, n, spikes)] += rng.choice([-1.0, 1.0, 4.0], spikes)
    f = fit_decay(v, y)
    assert f.settled == f.ok
    if f.has_fit:
        lo, hi = f.f_inf_ci_n
        assert lo <= f.f_inf_n <= hi
        assert f.n_cycles + len(f.outlier_cycles) == n
    if f.ok:
        tol = abs(f.f_inf_n)
        assert hi - f.f_inf_n <= PRECISION_REL * tol + 1e-12
        assert f.checks["remaining_n"] <= SETTLE_REL * tol + 1e-12
        assert f.checks["remaining_hi_n"] <= SETTLE_HI_REL * tol + 1e-12
        assert len(f.outlier_cycles) <= 0.15 * n
        assert f.cycles_needed is None
    else:
        assert f.message
    if f.status in NEEDS_MORE:
        assert f.cycles_needed is not None and f.cycles_needed >= 1
        assert "more cycle" in f.message or "needed" in f.message
    assert all(math.isfinite(x) for x in f.checks.values())
