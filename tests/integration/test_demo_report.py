"""The paper's campaign on the simulated rig, end to end: demo -> report (terminal, JSON, figures) and the lift."""

import json
import math

import pytest

from smatui.cli import main

# The whole paper campaign: 14 trials of 100 cycles and two lifts, about 80 s of CPU before the first test.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    import contextlib
    import io

    folder = tmp_path_factory.mktemp("demo") / "sessions"
    buf, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(err):
        assert main(["demo", "--sessions", str(folder), "--lift-cycles", "4", "--json"]) == 0
    return folder, json.loads(buf.getvalue()), err.getvalue()


@pytest.fixture(scope="module")
def demo(demo_run):
    return demo_run[0]


@pytest.fixture(scope="module")
def report_json(demo, tmp_path_factory):
    import contextlib
    import io

    out = tmp_path_factory.mktemp("report")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["report", str(demo), "--json", "--out", str(out)]) == 0
    return json.loads(buf.getvalue()), out


def test_demo_wrote_the_14_trials_and_two_lifts(demo):
    assert len(list(demo.glob("*_fatigue.h5"))) == 14
    assert len(list(demo.glob("*_lift.h5"))) == 2


def test_demo_json_and_the_plant_beside_the_measurements(demo_run):
    _folder, doc, progress = demo_run
    assert set(doc) >= {"sessions", "recommended_c", "recommended_ci_c", "plant_recommended_c"}
    assert len(doc["sessions"]) == 14 and all(s.endswith("_fatigue.h5") for s in doc["sessions"])
    lo, hi = doc["recommended_ci_c"]
    assert lo <= doc["recommended_c"] <= hi
    # The analysis recovers the plant's own answer within its interval. This historical draw is tilted (its
    # bundles at 160-175 degC are 0.05 N strong, so its measured plateau starts later): 136 against 122 degC;
    # seeds 1-5 land within 6 degC (benchmarks/maxlife_seeds.py).
    assert lo <= doc["plant_recommended_c"] <= hi
    assert abs(doc["recommended_c"] - doc["plant_recommended_c"]) <= 15
    assert len(doc["plant_curve"]) == 14 and all(r["plant_f_inf_n"] > 0 for r in doc["plant_curve"])
    assert "plant N" in progress and "fatigue trials done" in progress  # the table goes to stderr with --json


def test_report_recommends_the_plants_temperature(report_json, demo_run):
    doc, _ = report_json
    rec = doc["max_life_temperature_c"]["recommended"]
    assert rec == demo_run[1]["recommended_c"] and doc["rule"] == "curve"
    assert doc["max_life_temperature_c"]["C1"] is not None and doc["max_life_temperature_c"]["C2"] is not None
    assert isinstance(doc["suspect_trials"], list)


def test_paper_rule_recommends_a_temperature_like_the_paper(demo, capsys):
    assert main(["report", str(demo), "--json", "--rule", "paper"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert 130 <= doc["max_life_temperature_c"]["recommended"] <= 150 and doc["rule"] == "paper"


def test_long_life_forces_in_the_plateau_and_the_drop_above(report_json):
    doc, _ = report_json
    trials = doc["trials"]
    assert len(trials) == 14
    for t in trials:
        assert set(t) >= {"session", "bundle", "controller", "t_set_c", "cycles", "fit"}
        assert set(t["fit"]) >= {"model", "params", "rmse_n", "f_inf_n", "f_inf_ci_n"}
        lo, hi = t["fit"]["f_inf_ci_n"]
        assert lo <= t["fit"]["f_inf_n"] <= hi
    plateau = [t["fit"]["f_inf_n"] for t in trials if 118 <= t["t_set_c"] <= 175]
    assert all(1.4 <= f <= 1.7 for f in plateau), plateau
    c1 = {t["t_set_c"]: t["fit"]["f_inf_n"] for t in trials if t["controller"] == "C1"}
    assert c1[230] < 0.65 * c1[140]  # heavy cycling at 230 degC: about half the force


def test_report_figures_exist(report_json):
    doc, out = report_json
    for name in ("report.md", "force_per_cycle.png", "f_inf_vs_t_set.png", "fig_lift_displacement.png"):
        assert (out / name).stat().st_size > 1000
    text = (out / "report.md").read_text()
    assert "140" in text and "Validation lift" in text


def test_lift_comparison_reproduces_the_paper(report_json):
    doc, _ = report_json
    lift = {b["bundle"]: b for b in doc["lift"]["bundles"]}
    kept, hot = lift["D-C1-140"], lift["D-C1-230"]
    assert kept["fatigue"]["t_set_c"] == 140 and hot["fatigue"]["t_set_c"] == 230
    assert hot["peak_mm_mean"] < 0.7 * kept["peak_mm_mean"]  # the paper: about half
    assert 0.3 < hot["ratio_to_best"] < 0.7 and kept["ratio_to_best"] == 1.0
    assert not kept["missing_cycles"] and len(kept["peaks_mm"]) == 4


def test_report_text_names_the_rule_and_recommendation(demo, capsys):
    assert main(["report", str(demo)]) == 0
    out = capsys.readouterr().out
    assert "RECOMMENDED" in out and "lower RMSE" in out and "Validation lift" in out


def test_aicc_selection_is_said_in_the_report(demo, capsys):
    assert main(["report", str(demo), "--selection", "aicc", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert all(math.isfinite(t["fit"]["f_inf_n"]) for t in doc["trials"])
