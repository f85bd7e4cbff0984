"""The adaptive campaign's choice of the next T_SET: seeds, then bisection of the knee's bracket."""

import pytest

from smatui.analysis.adaptive import AdaptiveRule, next_temperature
from smatui.analysis.maxlife import LongLifePoint

RULE = AdaptiveRule()


def pts(*tf):
    return tuple(LongLifePoint(t, f, 0.01) for t, f in tf)


def test_seeds_come_first_in_order():
    assert next_temperature([], (), RULE).t_set_c == 100.0
    assert next_temperature([100.0], pts((100, 1.1)), RULE).t_set_c == 140.0
    assert next_temperature([100.0, 140.0], pts((100, 1.1), (140, 1.55)), RULE).t_set_c == 180.0


def test_bisects_the_bracket_below_the_knee():
    done = pts((100, 1.1), (140, 1.56), (180, 1.46))
    c = next_temperature([100.0, 140.0, 180.0], done, RULE)
    assert (c.t_set_c, c.bracket_c) == (120.0, (100.0, 140.0))
    # 120 is still improved on by 140: the knee lies in (120, 140]
    c = next_temperature([100.0, 140.0, 180.0, 120.0], done + pts((120, 1.45)), RULE)
    assert (c.t_set_c, c.bracket_c) == (130.0, (120.0, 140.0))


def test_stops_once_the_bracket_is_narrow_enough():
    done = pts((100, 1.1), (140, 1.56), (180, 1.46), (120, 1.45), (130, 1.55))
    c = next_temperature([100.0, 140.0, 180.0, 120.0, 130.0], done, RULE)
    assert c.t_set_c is None and c.bracket_c == (120.0, 130.0) and "within 10" in c.why


def test_still_rising_goes_hotter_up_to_the_safe_maximum():
    rising = pts((100, 0.9), (140, 1.2), (180, 1.5))
    c = next_temperature([100.0, 140.0, 180.0], rising, RULE)
    assert c.t_set_c == 210.0
    c = next_temperature([100.0, 140.0, 180.0, 230.0], rising + pts((230, 1.9)), AdaptiveRule(max_trials=8))
    assert c.t_set_c is None and "safe maximum" in c.why


def test_the_trial_budget_ends_the_campaign():
    done = pts((100, 1.1), (140, 1.56), (180, 1.46))
    c = next_temperature([100.0, 140.0, 180.0], done, AdaptiveRule(max_trials=3))
    assert c.t_set_c is None and "budget" in c.why


def test_unsafe_seeds_are_refused():
    with pytest.raises(ValueError, match="safe range"):
        AdaptiveRule(seeds_c=(80.0, 140.0, 180.0))
