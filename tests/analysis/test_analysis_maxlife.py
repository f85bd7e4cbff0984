"""Maximum-life temperature rule on cases with a planted answer."""

import numpy as np
import pytest

from smatui.analysis.maxlife import LongLifePoint, inflection_temperature, long_life_points, max_life_temperature


def pts(temps, forces, half=0.0):
    return long_life_points(temps, forces, [(f - half, f + half) for f in forces])


def paper_like(temps, knee, plateau=1.55, rng=None, sd=0.0):
    """Rising to `plateau` at `knee`, flat to 175 degC, falling above (half at 230)."""
    out = []
    for t in temps:
        if t < knee:
            f = plateau - 0.015 * (knee - t)
        elif t <= 175:
            f = plateau
        else:
            f = plateau * (1 - 0.5 * ((t - 175) / 55))
        out.append(f + (rng.normal(0, sd) if rng is not None else 0.0))
    return out


C1_T = [100, 118, 130, 140, 150, 175, 200, 230]
C2_T = [110, 125, 140, 160, 190, 240]


def test_planted_inflection_without_noise():
    g = inflection_temperature(pts(C1_T, paper_like(C1_T, 140)), "C1")
    assert (g.status, g.t_c) == ("ok", 140)


@pytest.mark.parametrize("seed", range(20))
def test_planted_inflection_with_noise(seed):
    # trial-to-trial scatter of F_inf 0.01 N, reported with honest 95 % half-widths (1.96 x 0.01)
    rng = np.random.default_rng(seed)
    c1 = pts(C1_T, paper_like(C1_T, 140, rng=rng, sd=0.01), half=0.02)
    c2 = pts(C2_T, paper_like(C2_T, 160, rng=rng, sd=0.01), half=0.02)
    res = max_life_temperature({"C1": c1, "C2": c2})
    assert res.generators["C1"].t_c == 140
    assert res.generators["C2"].t_c == 160
    assert (res.recommended_c, res.recommended_from) == (140, "C1")


@pytest.mark.parametrize("seed", range(20))
def test_heavy_noise_moves_the_point_at_most_one_temperature(seed):
    rng = np.random.default_rng(100 + seed)
    c1 = pts(C1_T, paper_like(C1_T, 140, rng=rng, sd=0.025), half=0.05)
    g = inflection_temperature(c1, "C1")
    assert g.status == "ok" and g.t_c in (130, 140, 150)


def test_noisy_high_temperature_fit_with_wide_interval_is_not_a_gain():
    temps = [100, 118, 140, 160, 200]
    forces = [1.2, 1.4, 1.55, 1.56, 1.75]
    halves = [0.02, 0.02, 0.02, 0.02, 0.3]  # the 200 degC fit is uncertain
    points = long_life_points(temps, forces, [(f - h, f + h) for f, h in zip(forces, halves)])
    assert inflection_temperature(points, "C1").t_c == 140
    # the same gain, measured precisely, does count: then F_inf keeps rising
    sharp = pts(temps, forces, half=0.02)
    assert inflection_temperature(sharp, "C1").status == "still_rising"


def test_small_wiggles_within_tolerance_do_not_move_the_point():
    temps = [100, 120, 140, 160, 180]
    g = inflection_temperature(pts(temps, [1.2, 1.52, 1.55, 1.56, 1.50]), "C2")
    assert g.t_c == 120  # 1.56 - 1.52 = 0.04 N: within the 0.05 N tolerance
    g = inflection_temperature(pts(temps, [1.2, 1.45, 1.55, 1.56, 1.50]), "C2")
    assert g.t_c == 140


def test_all_rising_has_no_inflection():
    g = inflection_temperature(pts([100, 120, 140], [1.0, 1.2, 1.4]), "C1")
    assert g.status == "still_rising" and g.t_c is None
    assert "still rises" in g.message and "140" in g.message


def test_one_trial_and_no_trial():
    g = inflection_temperature(pts([140], [1.5]), "C1")
    assert g.status == "too_few_trials" and g.t_c is None
    g = inflection_temperature((), "C2")
    assert g.status == "no_data" and g.t_c is None
    res = max_life_temperature({"C1": pts([140], [1.5])})
    assert res.recommended_c is None and "no maximum-life temperature" in res.message


def test_plateau_from_the_first_temperature_is_reported_with_a_note():
    g = inflection_temperature(pts([120, 140, 160], [1.55, 1.56, 1.54]), "C1")
    assert g.t_c == 120 and "may lie lower" in g.message


def test_repeated_temperatures_are_averaged():
    p = long_life_points([140, 140, 120], [1.5, 1.6, 1.2], [(1.45, 1.55), (1.55, 1.65), None])
    assert [q.t_set_c for q in p] == [120, 140]
    assert p[1].f_inf_n == pytest.approx(1.55) and p[1].n_trials == 2
    assert p[1].half_width_n == pytest.approx(np.hypot(0.05, 0.05) / 2)
    assert p[0].half_width_n == 0.0


def test_recommendation_is_the_lower_point_and_respects_a_still_rising_generator():
    c1 = pts([100, 120, 140, 160], [1.2, 1.4, 1.55, 1.55])  # T* 140
    c2_rising_hot = pts([110, 130, 150], [1.0, 1.2, 1.4])  # still rising at 150 >= 140: T*(C2) > 150
    res = max_life_temperature({"C1": c1, "C2": c2_rising_hot})
    assert (res.recommended_c, res.recommended_from) == (140, "C1")
    c2_rising_cool = pts([100, 120], [1.0, 1.3])  # still rising at 120 < 140: its T* may be 125
    res = max_life_temperature({"C1": c1, "C2": c2_rising_cool})
    assert res.recommended_c is None and "C2 still rises at 120" in res.message


def test_single_generator_campaign_is_named_in_the_message():
    c1 = pts([100, 120, 140, 160], [1.2, 1.4, 1.55, 1.55])
    res = max_life_temperature({"C1": c1, "C2": ()})
    assert res.recommended_c == 140 and "C2 could not be judged" in res.message


def test_non_finite_points_are_dropped():
    p = long_life_points([100, 120, np.nan], [1.0, np.nan, 1.0])
    assert [q.t_set_c for q in p] == [100]
    assert isinstance(p[0], LongLifePoint)
