"""Decay fits that know when they do not know: planted trials with known truth (issue 12, section 1)."""

import numpy as np
import pytest
from planted import V, decay, family

from smatui.analysis.fits import fit_decay, fit_model

NOT_OK = {"unfinished", "no_plateau", "imprecise", "not_a_decay", "too_few_cycles", "no_convergence"}


def truthful(fit, truth):
    """The invariant: either not ok, or the truth inside the interval and F_inf within 5 %."""
    if not fit.ok:
        return True
    lo, hi = fit.f_inf_ci_n
    return lo <= truth <= hi and abs(fit.f_inf_n / truth - 1) <= 0.05


def test_slow_decay_is_unfinished_and_says_how_many_cycles():
    # rate 0.005: half the decay is still ahead after 100 cycles; the old fit said ok, 1.31 [1.19, 1.44] vs 1.00
    for seed in range(5):
        v, y, truth = family("slow", np.random.default_rng(seed))
        f = fit_decay(v, y)
        assert f.status == "unfinished" and not f.settled, f.message
        assert f.cycles_needed is not None and f.cycles_needed >= 100
        assert f"at least {f.cycles_needed} more cycles" in f.message
        assert f.f_inf_n is not None  # the numbers stay for display


def test_ten_cycles_of_a_decay_are_not_ok():
    # the old fit: 1.72 [1.31, 2.12] against 1.55, status ok. Draw 46 of seed 1 looks curved by chance: the
    # first and last thirds overlapped in the flattening check and it came out ok, 27 % high
    # (and draw 200 the same way with thirds of 3 cycles)
    rng = np.random.default_rng(1)
    for _ in range(200):
        v, y, truth = family("short", rng)
        f = fit_decay(v, y)
        assert f.status in NOT_OK - {"not_a_decay"}, f.message
        assert f.cycles_needed and f.cycles_needed > 0
        assert "more cycle" in f.message


@pytest.mark.parametrize("shape", ["rise", "decline", "step", "slow_rise"])
def test_shapes_without_a_plateau_are_not_ok(shape):
    rng = np.random.default_rng(7)
    for _ in range(4):
        if shape == "rise":
            y = 1.0 + 0.005 * V + rng.normal(0, 0.03, V.size)
        elif shape == "decline":
            y = 1.8 - 0.005 * V + rng.normal(0, 0.03, V.size)
        elif shape == "step":
            y = np.where(V < 50, 1.7, 1.3) + rng.normal(0, 0.03, V.size)
        else:  # barely curved: the old checks called it settled with F_inf 7 % low
            y = decay(V[:72], -0.141, 0.0039, 1.496) + rng.normal(0, 0.014, 72)
        v = V[: y.size]
        f = fit_decay(v, y)
        assert not f.ok, (shape, f.f_inf_n, f.f_inf_ci_n)
        assert f.message and not f.settled


def test_step_truth_either_flagged_or_covered():
    for seed in range(4):
        y = np.where(V < 50, 1.7, 1.3) + np.random.default_rng(seed).normal(0, 0.03, V.size)
        assert truthful(fit_decay(V, y), 1.3)


def test_dropped_load_cell_glitch_and_spike_are_listed_and_left_out():
    # the old fit: 0.87 [-0.59, 2.34] with the dropout, and a = 30 N on a double term for the spike
    for seed in range(5):
        rng = np.random.default_rng(seed)
        v, y, truth = family("outliers", rng)
        glitch = int(np.flatnonzero(np.abs(y - decay(V)) > 0.3)[1])  # the cycle index made 0.5 N low
        f = fit_decay(v, y)
        assert f.ok, f.message
        assert set(f.outlier_cycles) == {1, glitch + 1, 96, 97, 98, 99, 100}
        assert f.outlier_f_max_n[0] == 6.0 and f.n_cycles == 93
        assert f.f_inf_n == pytest.approx(truth, rel=0.01)
        lo, hi = f.f_inf_ci_n
        assert lo < truth < hi
        assert "outlier cycle(s) left out: 1," in f.message


def test_clean_trials_keep_all_their_cycles():
    for seed in range(10):
        y = decay(V) + np.random.default_rng(seed).normal(0, 0.03, V.size)
        f = fit_decay(V, y)
        assert f.ok and f.outlier_cycles == () and f.settled and f.cycles_needed is None


def test_double_term_on_one_point_is_not_identifiable():
    y = decay(V) + np.random.default_rng(3).normal(0, 0.03, V.size)
    y[0] = 6.0
    m = fit_model("double", V, y)
    assert m.status == "not_identifiable"
    assert "fewer than 3 cycles" in m.message


def test_outlier_rule_can_be_switched_off_and_then_the_spike_counts():
    from smatui.analysis.fit_outliers import CycleOutlierRule

    y = decay(V) + np.random.default_rng(3).normal(0, 0.03, V.size)
    y[-5:] = 0.2
    f = fit_decay(V, y, outliers=CycleOutlierRule(enabled=False))
    assert f.outlier_cycles == ()
    assert truthful(f, 1.55)


def test_many_off_curve_cycles_make_not_a_decay():
    rng = np.random.default_rng(4)
    y = decay(V) + rng.normal(0, 0.03, V.size)
    y[rng.choice(V.size, 25, replace=False)] = 0.2  # an intermittent load cell: a quarter of the cycles
    f = fit_decay(V, y)
    assert f.status == "not_a_decay" and not f.settled
    assert "do" in f.message and "not follow an exponential decay" in f.message
    assert f.outlier_cycles == ()  # nothing removed: 25 % is not a few outliers


def test_too_few_cycles_after_outliers_says_so():
    y = decay(V[:8]) + np.random.default_rng(1).normal(0, 0.01, 8)
    y[4] = 5.0
    f = fit_decay(V[:8], y)
    assert f.status == "too_few_cycles" and "after leaving out 1 outliers" in f.message
    assert f.n_cycles == 7 and f.cycles_needed == 1 and f.outlier_cycles == (5,)
