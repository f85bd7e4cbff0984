"""The curve rule for the maximum-life temperature, on planted data (truth known)."""

import json
from types import SimpleNamespace

import numpy as np
import pytest

from smatui.analysis import maxlife_curve as mc
from smatui.analysis import report as report_mod
from smatui.analysis.report import TrialRecord, analyse, finf_figure, fit_settled, render_text, to_json

C1 = (100, 118, 130, 140, 160, 175, 200, 230)
C2 = (100, 120, 140, 160, 190, 220)
V = np.arange(1, 101)


def truth(t):
    """Rise completing near 157 degC (by the rule with 0.05 N), knee at 188 degC."""
    return mc.curve(t, 1.6, 128.0, 9.0, 188.0, 0.015)


def planted(seed=0, changes=None, half_width=0.04):
    changes = changes or {}
    rng = np.random.default_rng(seed)
    out = []
    for gen, temps in (("C1", C1), ("C2", C2)):
        for t in temps:
            name = f"{gen}-{t}"
            f = float(truth(t) + rng.normal(0, 0.03))
            out.append(
                mc.CurveTrial(name, gen, float(t), changes.get(name, f), 0.03 if name in changes else half_width)
            )
    return out


def test_the_truth_by_the_rule():
    grid = np.arange(100, 240.5, 0.5)
    onset, tol, rising = mc.plateau_onset(grid, truth(grid))
    assert onset == pytest.approx(157.5) and tol == pytest.approx(0.05) and not rising


def test_planted_campaign_recovers_the_plateau_onset_with_an_interval_around_it():
    for seed in range(3):
        r = mc.fit_curve(planted(seed))
        assert r.status == "ok", r.message
        assert abs(r.recommended_c - 157.5) <= 5
        assert r.ci_c[0] <= r.recommended_c <= r.ci_c[1] and r.ci_c[1] - r.ci_c[0] < 20
        assert r.suspects == ()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_one_strong_bundle_at_118_is_named_and_does_not_pull_the_answer(seed):
    base = mc.fit_curve(planted(seed)).recommended_c
    r = mc.fit_curve(planted(seed, {"C1-118": 1.75}))
    assert abs(r.recommended_c - base) <= 5 and r.recommended_c > 145
    assert [s.session for s in r.suspects] == ["C1-118"]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_two_strong_bundles_at_190_and_200_do_not_push_it_hotter(seed):
    base = mc.fit_curve(planted(seed)).recommended_c
    r = mc.fit_curve(planted(seed, {"C2-190": 1.75, "C1-200": 1.75}))
    assert r.recommended_c < 175 and r.recommended_c - base <= 10


def test_the_paper_rule_is_pulled_by_the_same_bundles():
    """Why the curve is the default: the per-trial rule follows single bundles (the issue's numbers)."""
    from smatui.analysis import maxlife

    def paper(trials):
        by = {}
        for tr in trials:
            by.setdefault(tr.controller, []).append(tr)
        pts = {
            g: maxlife.long_life_points(
                [x.t_set_c for x in v],
                [x.f_inf_n for x in v],
                [(x.f_inf_n - x.half_width_n, x.f_inf_n + x.half_width_n) for x in v],
            )
            for g, v in by.items()
        }
        return maxlife.max_life_temperature(pts).recommended_c

    assert paper(planted(0)) == 160
    assert paper(planted(0, {"C1-118": 1.75})) == 118
    assert paper(planted(0, {"C2-190": 1.75, "C1-200": 1.75})) == 190


def test_too_few_trials_gives_no_number_and_says_why():
    r = mc.fit_curve(planted(0)[:3])
    assert r.recommended_c is None and r.status == "too_few_trials" and "run more trials" in r.message


def test_still_rising_at_the_top_gives_no_number():
    trials = [mc.CurveTrial(f"T{t}", "C1", float(t), 0.5 + 0.008 * (t - 100), 0.03) for t in (100, 120, 140, 160, 180)]
    r = mc.fit_curve(trials)
    assert r.recommended_c is None and r.status == "still_rising" and "test hotter" in r.message


def test_scatter_that_cannot_place_the_temperature_gives_no_number():
    rng = np.random.default_rng(3)
    trials = [
        mc.CurveTrial(f"T{t}-{k}", "C1", float(t), float(rng.uniform(0.6, 1.6)), 0.03)
        for t in (100, 130, 160, 190, 220)
        for k in range(2)
    ]
    r = mc.fit_curve(trials)
    assert r.recommended_c is None, r.message
    assert r.status in ("uncertain", "still_rising", "no_fit")


def test_onset_at_the_lowest_temperature_is_said():
    trials = [mc.CurveTrial(f"T{t}", "C1", float(t), 1.55 + 0.01 * np.sin(t), 0.03) for t in (130, 140, 150, 160, 170)]
    r = mc.fit_curve(trials)
    assert r.recommended_c == 130 and "may start lower" in r.message


def test_plateau_onset_on_a_sampled_curve():
    t = np.array([100.0, 110, 120, 130, 140])
    onset, tol, rising = mc.plateau_onset(t, [1.0, 1.3, 1.52, 1.56, 1.50])
    assert onset == 120 and tol == pytest.approx(0.05) and not rising
    assert mc.plateau_onset(t, [1.0, 1.1, 1.2, 1.3, 1.4])[2]  # still rising


# ---------------------------------------------------------------- through the report


def records(changes=None, seed=0):
    """Per-cycle decays settling on the planted F_inf (changes: session -> F_inf)."""
    rng = np.random.default_rng(seed)
    out = []
    for tr in planted(seed, changes):
        y = (2.2 - tr.f_inf_n) * (0.6 * np.exp(-0.3 * V) + 0.4 * np.exp(-0.06 * V)) + tr.f_inf_n
        out.append(
            TrialRecord(tr.session, f"B-{tr.session}", tr.controller, tr.t_set_c, V, y + rng.normal(0, 0.01, V.size))
        )
    return out


def test_report_default_rule_is_the_curve_and_keeps_the_json_contract():
    rep = analyse(records({"C1-118": 1.75}), n_boot=60)
    j = to_json(rep)
    assert json.loads(json.dumps(j, allow_nan=False)) == j
    m = j["max_life_temperature_c"]
    assert set(m) == {"C1", "C2", "recommended"}
    assert 145 < m["recommended"] < 170  # the paper rule says 118 here
    lo, hi = j["recommended_ci_c"]
    assert lo <= m["recommended"] <= hi
    assert j["suspect_trials"] == ["C1-118"] and j["rule"] == "curve"
    assert j["max_life"]["rule_name"] == "curve" and j["max_life"]["paper"]["recommended"] == 118
    assert j["max_life"]["curve"]["status"] == "ok" and len(j["max_life"]["curve"]["grid"]["band_lo_n"]) > 10
    text = render_text(rep)
    assert "RECOMMENDED maximum-life temperature" in text and "95 % interval" in text and "C1-118" in text


def test_report_rule_paper_is_the_old_rule():
    j = to_json(analyse(records({"C1-118": 1.75}), rule="paper"))
    assert j["max_life_temperature_c"]["recommended"] == 118 and j["rule"] == "paper"
    assert j["recommended_ci_c"] is None and j["suspect_trials"] == []


def test_report_says_when_it_cannot_recommend():
    j = to_json(analyse(records()[:4], n_boot=20))
    assert j["max_life_temperature_c"]["recommended"] is None and j["recommended_ci_c"] is None
    assert "run more trials" in j["max_life"]["reason"]


class Unsettled:
    """A fit as the decay-fit helper will hand it over: numbers present, decay not finished."""

    def __init__(self, fit):
        self._fit = fit
        self.settled = False
        self.status = "unfinished"

    def __getattr__(self, name):
        return getattr(self._fit, name)


def test_unsettled_fits_do_not_feed_the_curve(monkeypatch):
    real = report_mod.fit_decay

    def fake(cycles, f_max_n, **kw):
        fit = real(cycles, f_max_n, **kw)
        return Unsettled(fit) if abs(fit.f_inf_n - 1.75) < 0.02 else fit

    already = analyse(records({"C1-118": 1.75}), n_boot=40).unsettled  # trials the fits themselves flag
    assert "C1-118" not in already
    monkeypatch.setattr(report_mod, "fit_decay", fake)
    rep = analyse(records({"C1-118": 1.75}), n_boot=40)
    assert set(rep.unsettled) == {"C1-118", *already}
    assert "C1-118" not in [t.session for t in rep.curve.trials] and rep.suspect_sessions == []
    assert "C1-118" in to_json(rep)["unsettled_trials"]
    assert 118 not in [pt.t_set_c for pt in rep.paper.generators["C1"].points]  # the paper rule leaves it out too


def test_fit_settled_reads_the_flag_or_the_status():
    assert fit_settled(SimpleNamespace(f_inf_n=1.5, status="ok"))
    assert not fit_settled(SimpleNamespace(f_inf_n=1.5, status="unfinished"))
    assert not fit_settled(SimpleNamespace(f_inf_n=1.5, status="ok", settled=False))
    assert fit_settled(SimpleNamespace(f_inf_n=1.5))  # no flag at all: settled
    assert not fit_settled(SimpleNamespace(f_inf_n=None, status="ok"))


def test_figure_shows_the_curve_its_band_and_the_suspects():
    rep = analyse(records({"C1-118": 1.75}), n_boot=40)
    ax = finf_figure(rep).axes[0]
    labels = ax.get_legend_handles_labels()[1]
    assert any("fitted F_inf curve" in s for s in labels) and any("95 % band" in s for s in labels)
    assert any("suspect" in s for s in labels) and any("recommended" in s for s in labels)
    assert "C1-118" in [t.get_text() for t in ax.texts]
