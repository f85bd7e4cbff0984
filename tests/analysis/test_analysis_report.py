"""Report over a planted campaign: table, JSON contract, Markdown and figures."""

import json

import numpy as np
import pytest

from smatui.analysis.report import (
    TrialRecord,
    analyse,
    record_from_samples,
    render_markdown,
    render_text,
    to_json,
    write_report,
)
from smatui.core.phases import PHASE_COOL, PHASE_HEAT, PHASE_IDLE

V = np.arange(1, 101)


def plateau(t, knee):
    if t < knee:
        return 1.55 - 0.012 * (knee - t)
    if t <= 175:
        return 1.55
    return 1.55 * (1 - 0.5 * (t - 175) / 55)


def campaign(seed=0, knees=(140, 150)):
    rng = np.random.default_rng(seed)
    trials = []
    for gen, temps, knee in (
        ("C1", [100, 118, 130, 140, 150, 175, 200, 230], knees[0]),
        ("C2", [110, 125, 150, 160, 190, 240], knees[1]),
    ):
        for t in temps:
            c = plateau(t, knee)
            y = (2.2 - c) * (0.6 * np.exp(-0.3 * V) + 0.4 * np.exp(-0.04 * V)) + c + rng.normal(0, 0.02, V.size)
            trials.append(TrialRecord(f"{gen}-{t}", f"B{len(trials) + 1:02d}", gen, float(t), V, y))
    return trials


def test_planted_campaign_recommends_the_lower_knee():
    rep = analyse(campaign(), rule="paper")
    assert len(rep.trials) == 14 and all(ta.fit.ok for ta in rep.trials)
    assert rep.max_life.generators["C1"].t_c == 140
    assert rep.max_life.generators["C2"].t_c == 150
    assert rep.max_life.recommended_c == 140
    plateau_fits = [ta.fit.f_inf_n for ta in rep.trials if 140 <= ta.record.t_set_c <= 175]
    assert all(1.5 < f < 1.6 for f in plateau_fits)


def test_json_contract_and_nulls():
    trials = campaign()
    trials.append(TrialRecord("short", None, "C2", 170.0, V[:5], np.full(5, 1.5)))
    j = to_json(analyse(trials, rule="paper"))
    text = json.dumps(j, allow_nan=False)  # strict JSON: no NaN anywhere
    assert json.loads(text) == j
    assert set(j) >= {"trials", "max_life_temperature_c"}
    for t in j["trials"]:
        assert set(t) >= {"session", "bundle", "controller", "t_set_c", "cycles", "fit"}
        assert set(t["fit"]) >= {"model", "params", "rmse_n", "f_inf_n", "f_inf_ci_n"}
    short = next(t for t in j["trials"] if t["session"] == "short")
    assert short["cycles"] == 5 and short["bundle"] is None
    assert short["fit"]["model"] is None and short["fit"]["f_inf_n"] is None and short["fit"]["f_inf_ci_n"] is None
    assert short["fit"]["status"] == "too_few_cycles"
    good = next(t for t in j["trials"] if t["session"] == "C1-140")
    lo, hi = good["fit"]["f_inf_ci_n"]
    assert lo < good["fit"]["f_inf_n"] < hi and good["cycles"] == 100
    assert good["fit"]["model"] in ("single", "double") and "c" in good["fit"]["params"]
    m = j["max_life_temperature_c"]
    assert (m["C1"], m["C2"], m["recommended"]) == (140, 150, 140)
    assert j["max_life"]["recommended_from"] == "C1"
    assert j["max_life"]["generators"]["C2"]["status"] == "ok"


def test_json_with_one_generator_has_null_for_the_other():
    only_c1 = [t for t in campaign() if t.controller == "C1"]
    m = to_json(analyse(only_c1, rule="paper"))["max_life_temperature_c"]
    assert m["C2"] is None and m["C1"] == 140 and m["recommended"] == 140
    m = to_json(analyse([], rule="paper"))["max_life_temperature_c"]
    assert (m["C1"], m["C2"], m["recommended"]) == (None, None, None)


def test_aicc_selection_is_named():
    rep = analyse(campaign(), selection="aicc")
    assert "AICc" in render_text(rep)
    assert all(t["fit"]["selection"] == "aicc" for t in to_json(rep)["trials"])


def test_text_table_lists_every_trial_and_the_recommendation():
    trials = campaign()
    trials.append(TrialRecord("short", "B99", "C1", 165.0, V[:3], np.ones(3)))
    text = render_text(analyse(trials, rule="paper"))
    lines = text.splitlines()
    assert lines[0].split()[:5] == ["Session", "Bundle", "Gen", "T_SET", "C"]
    for t in trials:
        assert any(line.startswith(t.session + " ") for line in lines), t.session
    row = next(line for line in lines if line.startswith("C1-140 "))
    assert "B04" in row and "100" in row and "[" in row
    short = next(line for line in lines if line.startswith("short "))
    assert " none " in short and "[" not in short
    assert "RECOMMENDED maximum-life temperature: 140 degC" in text
    assert "lower RMSE" in text


def test_write_report_makes_markdown_and_pngs(tmp_path):
    paths = write_report(analyse(campaign(), rule="paper"), tmp_path / "out")
    names = sorted(p.name for p in paths)
    assert names == ["f_inf_vs_t_set.png", "force_per_cycle.png", "report.md"]
    for p in paths:
        assert p.stat().st_size > 1000
    for png in ("f_inf_vs_t_set.png", "force_per_cycle.png"):
        assert (tmp_path / "out" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (tmp_path / "out" / "report.md").read_text()
    assert "Recommended maximum-life temperature: 140 °C" in md
    assert "](force_per_cycle.png)" in md and "](f_inf_vs_t_set.png)" in md
    assert md.count("\n| C") == 14  # one table row per trial


def test_record_from_samples_glues_windows_to_a_trial():
    # 10 C2 cycles with a known peak each, one spike
    cycle, phase, force = [0] * 5, [PHASE_IDLE] * 5, [0.0] * 5
    peaks = 1.5 + 0.5 * np.exp(-0.3 * np.arange(1, 11))
    for v, pk in enumerate(peaks, start=1):
        cycle += [v] * 30
        phase += [PHASE_HEAT] * 15 + [PHASE_COOL] * 15
        force += list(np.linspace(0.2, pk, 15)) + [0.2] * 15
    force = np.array(force)
    spike = 5 + 30 * 3 + 7
    force[spike] = 9.0
    n = force.size
    rec = record_from_samples(
        "s1", "B1", "c2", 140, np.arange(n) * 0.2, np.full(n, 100.0), force, np.array(cycle), np.array(phase)
    )
    assert rec.controller == "C2" and rec.cycles.tolist() == list(range(1, 11))
    assert rec.f_max_n == pytest.approx(peaks)
    assert rec.removed == {4: (spike,)} and rec.n_removed == 1


def flagged_campaign():
    """The planted campaign plus an unfinished C1 trial at 200 degC that would look like a strong bundle,
    and a C2 trial whose load cell dropped out for its last 5 cycles."""
    trials = campaign()
    rng = np.random.default_rng(5)
    slow = 0.6 * np.exp(-0.005 * V) + 1.3 + rng.normal(0, 0.02, V.size)  # old fit: ok, F_inf ~1.6 N
    trials.append(TrialRecord("C1-200-slow", "B20", "C1", 200.0, V, slow))
    drop = 0.65 * np.exp(-0.06 * V) + 1.55 + rng.normal(0, 0.02, V.size)
    drop[-5:] = 0.2
    trials.append(TrialRecord("C2-160-drop", "B21", "C2", 160.0, V, drop))
    return trials


def test_unfinished_trial_is_shown_flagged_and_left_out_of_the_temperature_rule():
    paper = analyse(flagged_campaign(), rule="paper")
    c1_200 = next(p for p in paper.max_life.generators["C1"].points if p.t_set_c == 200)
    assert c1_200.n_trials == 1  # only the settled trial at 200 degC
    assert paper.max_life.recommended_c == 140
    rep = analyse(flagged_campaign())  # the default rule (the curve) leaves it out too
    assert rep.unsettled == ("C1-200-slow",)
    assert "C1-200-slow" not in [t.session for t in rep.curve.trials]
    slow = next(ta for ta in rep.trials if ta.record.session == "C1-200-slow")
    assert slow.fit.status == "unfinished" and not slow.fit.settled and slow.fit.f_inf_n is not None

    text = render_text(rep)
    row = next(line for line in text.splitlines() if line.startswith("C1-200-slow "))
    assert "unfinished" in row and "more cycles needed" in row and "[" in row  # numbers shown, flagged
    drop_row = next(line for line in text.splitlines() if line.startswith("C2-160-drop "))
    assert " ok " in drop_row and "0/5" in drop_row and "96, 97, 98, 99, 100" in drop_row

    md = render_markdown(rep)
    md_row = next(line for line in md.splitlines() if line.startswith("| C1-200-slow "))
    assert "**unfinished**" in md_row and "more cycles needed" in md_row
    assert "- C2-160-drop: 96 (0.200 N), 97 (0.200 N)" in md
    assert "Only 'ok' trials feed the temperature rule" in md


def test_json_adds_status_fields_and_keeps_the_contract():
    j = to_json(analyse(flagged_campaign()))
    json.dumps(j, allow_nan=False)
    by = {t["session"]: t for t in j["trials"]}
    for t in j["trials"]:
        assert set(t["fit"]) >= {
            "model",
            "params",
            "rmse_n",
            "f_inf_n",
            "f_inf_ci_n",
            "status",
            "message",
            "settled",
            "cycles_needed",
            "outliers",
            "noise",
            "checks",
        }
        assert t["fit"]["settled"] == (t["fit"]["status"] == "ok")
    slow = by["C1-200-slow"]["fit"]
    assert slow["status"] == "unfinished" and slow["settled"] is False and slow["cycles_needed"] >= 100
    drop = by["C2-160-drop"]["fit"]
    assert drop["settled"] is True
    assert drop["outliers"] == [{"cycle": c, "f_max_n": 0.2} for c in (96, 97, 98, 99, 100)]
    assert 0 <= drop["noise"]["rho"] < 1 and drop["noise"]["sd_n"] > 0
    assert by["C1-140"]["fit"]["outliers"] == [] and by["C1-140"]["fit"]["cycles_needed"] is None
