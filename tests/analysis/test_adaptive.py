"""The adaptive campaign's choice of the next T_SET: seeds, then until the report's interval is narrow enough."""

import pytest

from smatui.analysis.adaptive import AdaptiveRule, Answer, extension_cycles, next_temperature, widest_gap
from smatui.analysis.maxlife import LongLifePoint

RULE = AdaptiveRule(seeds_c=(100.0, 140.0, 180.0))
THREE = AdaptiveRule(seeds_c=(100.0, 130.0, 160.0))  # the default before the five-point start


def pts(*tf):
    return tuple(LongLifePoint(t, f, 0.01) for t, f in tf)


def test_seeds_come_first_in_order():
    assert AdaptiveRule().seeds_c == (100.0, 115.0, 130.0, 145.0, 160.0)
    tested = []
    for seed in AdaptiveRule().seeds_c:  # each seed in turn, whatever the trials before it gave
        assert next_temperature(tested, pts(*((t, 1.5) for t in tested)), AdaptiveRule()).t_set_c == seed
        tested.append(seed)
    assert next_temperature([], (), RULE).t_set_c == 100.0
    assert next_temperature([100.0], pts((100, 1.1)), RULE).t_set_c == 140.0
    assert next_temperature([100.0, 140.0], pts((100, 1.1), (140, 1.55)), RULE).t_set_c == 180.0


def test_without_a_recommendation_it_bisects_the_knee_bracket():
    done = pts((100, 1.1), (140, 1.56), (180, 1.46))
    c = next_temperature([100.0, 140.0, 180.0], done, RULE, Answer(None, None, "too few trials"))
    assert (c.t_set_c, c.bracket_c) == (120.0, (100.0, 140.0)) and "bisect" in c.why
    # 120 is still improved on by 140: the knee lies in (120, 140]
    c = next_temperature([100.0, 140.0, 180.0, 120.0], done + pts((120, 1.45)), RULE)
    assert (c.t_set_c, c.bracket_c) == (130.0, (120.0, 140.0))


def test_a_narrow_bracket_alone_does_not_stop_it():
    """The old rule stopped on a 10 degC bracket of single trials, often with no recommendation the report
    would give; now the campaign goes on until the report's own interval is narrow (or the budget ends)."""
    done = pts((100, 1.1), (140, 1.56), (180, 1.46), (120, 1.45), (130, 1.55))
    tested = [100.0, 140.0, 180.0, 120.0, 130.0]
    c = next_temperature(tested, done, RULE, Answer(None, None, "4 settled trials"))
    assert c.t_set_c is not None and not c.done and all(abs(c.t_set_c - t) >= 5 for t in tested)


def test_stops_when_the_reports_interval_is_narrow_enough():
    done = pts((100, 1.1), (140, 1.56), (180, 1.46), (120, 1.45), (130, 1.55))
    tested = [100.0, 140.0, 180.0, 120.0, 130.0]
    c = next_temperature(tested, done, RULE, Answer(124.0, (115.0, 133.0)))
    assert c.t_set_c is None and c.done and c.bracket_c == (115.0, 133.0) and "within 25" in c.why


def test_a_wide_interval_gets_a_trial_where_it_is_untested():
    done = pts((100, 1.1), (140, 1.56), (180, 1.46), (120, 1.45), (130, 1.55))
    tested = [100.0, 140.0, 180.0, 120.0, 130.0]
    c = next_temperature(tested, done, RULE, Answer(124.0, (104.0, 136.0)))
    assert c.t_set_c == 112.0 and "interval" in c.why  # the widest untested stretch, (104, 120)


def test_still_rising_goes_hotter_up_to_the_safe_maximum():
    rising = pts((100, 0.9), (140, 1.2), (180, 1.5))
    c = next_temperature([100.0, 140.0, 180.0], rising, RULE)
    assert c.t_set_c == 210.0
    rule = AdaptiveRule(seeds_c=(100.0, 140.0, 180.0), max_trials=8)
    c = next_temperature([100.0, 140.0, 180.0, 230.0], rising + pts((230, 1.9)), rule)
    assert c.t_set_c is None and "safe maximum" in c.why


def test_the_trial_budget_ends_the_campaign():
    done = pts((100, 1.1), (140, 1.56), (180, 1.46))
    rule = AdaptiveRule(seeds_c=(100.0, 140.0, 180.0), max_trials=3)
    c = next_temperature([100.0, 140.0, 180.0], done, rule)
    assert c.t_set_c is None and not c.done and "budget" in c.why and "no recommendation" in c.why
    c = next_temperature([100.0, 140.0, 180.0], done, rule, Answer(124.0, (100.0, 150.0)))
    assert "still wider than 25" in c.why


def test_widest_gap_keeps_its_distance_from_tested_temperatures():
    assert widest_gap(110.0, 130.0, {110.0, 120.0, 130.0}, RULE) == 125.0  # equal stretches: the hotter one
    assert widest_gap(118.0, 124.0, {120.0}, RULE) is None  # nothing 5 degC from 120 inside it
    assert widest_gap(200.0, 260.0, set(), RULE) == 215.0  # clipped to the safe range


def test_an_unsettled_trial_runs_on_once_up_to_the_share():
    # A ceiling: the extension's own end-of-test rule ends it once the fit settles (stopping.extension_rule).
    assert extension_cycles(100, 100, 100, RULE) == 150
    assert extension_cycles(60, 60, 60, AdaptiveRule(max_extension_share=0.25)) == 75
    assert extension_cycles(125, 125, 100, RULE) is None  # extended once already
    assert extension_cycles(80, 100, 100, RULE) is None  # did not finish its cycles (stopped, faulted)
    assert extension_cycles(100, 100, 100, AdaptiveRule(max_extension_share=0.0)) is None  # extensions off


def test_a_small_step_at_the_hottest_trial_is_bundle_scatter_not_a_rise():
    """160 degC 0.054 N above 130 degC passes the paper's 0.05 N tolerance, but two fresh bundles at one
    temperature differ by about that much: the knee is looked for below 160 instead of testing hotter."""
    seeds = [100.0, 130.0, 160.0]
    c = next_temperature(seeds, pts((100, 1.135), (130, 1.589), (160, 1.643)), THREE)
    assert (c.t_set_c, c.bracket_c) == (115.0, (100.0, 130.0)) and "bisect" in c.why
    done = pts((100, 1.135), (115, 1.47), (130, 1.589), (160, 1.643))
    c = next_temperature([*seeds, 115.0], done, THREE)
    assert (c.t_set_c, c.bracket_c) == (122.0, (115.0, 130.0))
    # A step well beyond the scatter is a rise: test hotter, as before.
    c = next_temperature(seeds, pts((100, 1.1), (130, 1.35), (160, 1.6)), THREE)
    assert c.t_set_c == 190.0 and "test hotter" in c.why


def test_the_reports_still_rising_curve_sends_the_next_trial_hotter():
    done = pts((100, 1.1), (115, 1.45), (122, 1.5), (130, 1.56), (160, 1.6))
    tested = [100.0, 130.0, 160.0, 115.0, 122.0]
    still = Answer(None, None, "the long-life force still rises", status="still_rising")
    c = next_temperature(tested, done, THREE, still)
    assert c.t_set_c == 190.0 and "test hotter" in c.why
    assert next_temperature(tested, done, THREE, Answer(None, None, "uncertain")).t_set_c != 190.0


def test_unsafe_seeds_are_refused():
    with pytest.raises(ValueError, match="safe range"):
        AdaptiveRule(seeds_c=(80.0, 140.0, 180.0))
    with pytest.raises(ValueError, match="max_extension_share"):
        AdaptiveRule(max_extension_share=-1)
