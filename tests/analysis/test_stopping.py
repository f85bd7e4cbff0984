"""The end-of-test rule: stops when F_inf is known, agrees with the full trial, never stops a falling force."""

import numpy as np
import pytest

from smatui.analysis.fits import fit_decay
from smatui.analysis.stopping import SettleTracker, StopRule, extension_rule, settle_cycle, still_falling


def planted(n=100, c=1.2, a=0.25, b=0.35, d=0.0, g=0.05, noise=0.006, seed=0):
    rng = np.random.default_rng(seed)
    v = np.arange(1, n + 1, dtype=float)
    return v, c + a * np.exp(-b * v) + d * np.exp(-g * v) + rng.normal(0.0, noise, n)


@pytest.mark.parametrize("seed", range(5))
def test_planted_fast_decay_stops_early_and_agrees_with_the_full_trial(seed):
    v, f = planted(seed=seed)
    stop = settle_cycle(v, f)
    assert stop is not None and StopRule().min_cycles <= stop.cycles < 100
    full = fit_decay(v, f)
    assert stop.ci_n[0] <= full.f_inf_n <= stop.ci_n[1]
    assert stop.ci_n[0] <= 1.2 <= stop.ci_n[1] or abs(stop.f_inf_n - 1.2) < 0.005


@pytest.mark.parametrize("seed", range(3))
def test_planted_double_decay_stops_only_once_the_slow_part_is_known(seed):
    v, f = planted(d=0.15, g=0.06, seed=seed)
    stop = settle_cycle(v, f)
    full = fit_decay(v, f)
    assert stop is not None and stop.model == "double" and stop.cycles >= 60
    assert stop.ci_n[0] <= full.f_inf_n <= stop.ci_n[1]


def test_a_force_still_falling_never_stops():
    v, f = planted(a=0.0, d=0.4, g=0.008, noise=0.004)  # a 125-cycle time constant: far from its plateau
    assert settle_cycle(v, f) is None


def test_never_before_the_minimum_cycles():
    v, f = planted(noise=0.001)  # settled almost at once
    rule = StopRule(min_cycles=40)
    tracker = SettleTracker(rule)
    stops = [tracker.add(c, x) for c, x in zip(v, f)]
    first = next(i for i, s in enumerate(stops) if s is not None)
    assert 40 <= first + 1 <= 50 and (first + 1) % rule.check_every == 0
    loose = SettleTracker(StopRule(min_cycles=10, stable_checks=1))  # the same data, a lower minimum: sooner
    assert next(i for i, (c, x) in enumerate(zip(v, f)) if loose.add(c, x) is not None) + 1 < 40


def test_still_falling_sees_a_slope_and_not_noise():
    rng = np.random.default_rng(1)
    v = np.arange(60, 80, dtype=float)
    assert still_falling(v, 1.5 - 0.002 * v + rng.normal(0, 0.004, v.size))
    assert not still_falling(v, 1.5 + rng.normal(0, 0.004, v.size))


def _run_on(v, f, planned):
    """The extension's rule over cycles planned+1.. of a trial, primed with its first ``planned`` cycles."""
    tracker = SettleTracker(extension_rule(planned))
    tracker.prime(v[:planned], f[:planned])
    return next((s for c, x in zip(v[planned:], f[planned:]) if (s := tracker.add(c, x)) is not None), None)


@pytest.mark.parametrize("seed", [0, 2, 5])
def test_a_trial_run_on_stops_once_its_fit_settles_and_agrees_with_a_longer_run(seed):
    """A slow second decay (50-cycle time constant) leaves the fit unfinished at 100 cycles; run on, the
    extension's rule stops it within 25 more cycles, with the true F_inf and the 150-cycle fit's inside its
    interval."""
    v, f = planted(n=150, d=0.15, g=0.02, seed=seed)
    assert fit_decay(v[:100], f[:100]).status == "unfinished"
    stop = _run_on(v, f, 100)
    assert stop is not None and 100 < stop.cycles <= 125
    assert stop.ci_n[0] <= 1.2 <= stop.ci_n[1]
    assert stop.ci_n[0] <= fit_decay(v, f).f_inf_n <= stop.ci_n[1]


def test_a_trial_run_on_with_its_force_still_falling_does_not_stop():
    v, f = planted(n=150, a=0.0, d=0.4, g=0.008, noise=0.004)
    assert _run_on(v, f, 100) is None


def test_bad_rules_are_refused():
    with pytest.raises(ValueError, match="min_cycles"):
        StopRule(min_cycles=3)
    with pytest.raises(ValueError, match="max_width_n"):
        StopRule(max_width_n=0.0)


@pytest.mark.parametrize("cut", [12, 30, 47, 60, 64])
def test_a_tracker_primed_with_the_earlier_cycles_stops_where_the_whole_trial_does(cut):
    v, f = planted(d=0.15, g=0.06, seed=1)
    whole = settle_cycle(v, f)
    assert whole is not None and whole.cycles > 64  # every cut falls before the stop
    tracker = SettleTracker()
    tracker.prime(v[:cut], f[:cut])  # a resumed piece: the trial's first ``cut`` cycles came from earlier files
    assert len(tracker.checks) <= StopRule().stable_checks  # only the checks a later decision compares with
    stop = next(s for c, x in zip(v[cut:], f[cut:]) if (s := tracker.add(c, x)) is not None)
    assert stop == whole  # same trial cycle, same F_inf and interval, same model


def test_a_primed_tracker_counts_the_minimum_over_the_whole_trial():
    v, f = planted(noise=0.001)  # settled almost at once: only the minimum holds it back
    rule = StopRule(min_cycles=40)
    tracker = SettleTracker(rule)
    tracker.prime(v[:25], f[:25])
    stops = [(int(c), tracker.add(c, x)) for c, x in zip(v[25:], f[25:])]
    first = next(c for c, s in stops if s is not None)
    assert first == rule.min_cycles and tracker.settled.cycles == rule.min_cycles  # trial cycles, not the piece's


def test_a_primed_history_may_start_late_and_must_come_first():
    v, f = planted(noise=0.001)
    tracker = SettleTracker()
    tracker.prime(v[5:25], f[5:25])  # the first piece is missing: the cycles there keep their trial numbers
    stop = next(s for c, x in zip(v[25:], f[25:]) if (s := tracker.add(c, x)) is not None)
    assert stop.cycles == StopRule().min_cycles
    with pytest.raises(ValueError, match="before"):
        tracker.prime(v[:5], f[:5])
