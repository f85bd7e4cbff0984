"""Calibration that can be refused: plausibility checks, the held-out window, heating and peak errors."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from smatui.control.calibration import (
    CalibrationResult,
    calibrate,
    check_plausible,
    choose_holdout,
    extrapolation_warning,
    peak_errors,
    plausibility_checks,
    random_pwm_duties,
    synthetic_run,
)
from smatui.core.model import ThermalModel

LAB_LOG = Path("/work/shared/data/ezloophw_2limb_2023-4-4_172244.csv")


def paper_run(n=3000, seed=0, duty=None):
    model = ThermalModel.paper()
    duty = random_pwm_duties(n, duty_max=0.5, seed=seed) if duty is None else duty
    return model, synthetic_run(model, duty, noise_c=0.3, seed=seed + 100), duty


def failed(fit: CalibrationResult) -> set[str]:
    return {c.name for c in fit.checks if not c.ok}


def test_a_good_run_passes_every_check_and_reports_the_new_fields():
    _, temp, duty = paper_run()
    fit = calibrate(temp, duty)
    assert fit.accepted and fit.refusal() == "" and check_plausible(fit) == []
    doc = fit.to_json()
    assert doc["accepted"] is True
    assert {c["name"] for c in doc["checks"]} == {
        "stable",
        "heats",
        "ambient",
        "excitation",
        "heating",
        "held_out_error",
        "peaks",
    }
    assert doc["free_run_rmse_heating_c"] < 0.6 and abs(doc["peak_error_c"]) < 1.0 and doc["peaks_scored"] >= 5
    assert doc["t_max_seen_c"] == pytest.approx(temp.max(), abs=1e-3)
    assert abs(doc["room_temp_c"] - temp[0]) < 1.0  # the wire started at room temperature
    # The stored coefficients load back into the very same model.
    assert ThermalModel.from_dict(doc) == fit.model


def test_a_tiny_a2_survives_the_json_round_trip():
    # A 6-decimal a2 used to be written as 0.0, a model file that could not be loaded back.
    _, temp, duty = paper_run()
    fit = calibrate(temp, duty)
    weak = replace(fit, model=ThermalModel(fit.model.a1, 4e-7, fit.model.a3))
    assert ThermalModel.from_dict(weak.to_json()).a2 == 4e-7
    assert "heats" in {c.name for c in plausibility_checks(weak) if not c.ok}


def test_a_few_pulses_are_refused_for_lack_of_excitation():
    # Like the lab's 35 s log: three heating pulses, no random PWM.
    duty = np.zeros(175)
    for a in (10, 70, 130):
        duty[a : a + 20] = 0.5
    _, temp, duty = paper_run(duty=duty)
    fit = calibrate(temp, duty)
    assert not fit.accepted and "excitation" in failed(fit)
    line = fit.refusal()
    assert line.startswith("calibration refused: ") and "random-PWM" in line and "\n" not in line


def test_a_run_shorter_than_five_cooling_time_constants_is_refused():
    # The paper's wire cools with a 12.7 s time constant: a minute of random PWM is 4.7 of them.
    _, temp, duty = paper_run(n=300)
    fit = calibrate(temp, duty)
    assert failed(fit) == {"excitation"} and "4.7 cooling time constants" in fit.refusal()
    _, temp, duty = paper_run(n=450)
    assert calibrate(temp, duty).accepted


def test_the_room_reading_is_compared_with_the_fitted_ambient():
    _, temp, duty = paper_run()  # T_amb 35.2 degC
    fit = calibrate(temp, duty, room_temp_c=50.0)
    assert failed(fit) == {"ambient"}
    assert "room 50.0 degC (allowed 40.0 to" in fit.refusal()
    # The bench service may re-check with the technician's own reading.
    assert check_plausible(fit, room_temp_c=35.0) == []
    # A linear fit over a wide range sees a warmer ambient: more is allowed above the room, the hotter the run went.
    rise = fit.t_max_seen_c - 20.0
    assert check_plausible(fit, room_temp_c=20.0) == [] and 10.0 + 0.15 * rise > 15.2
    narrow = replace(fit, data=replace(fit.data, t_max_seen_c=40.0))  # allowed up to 33 degC
    assert "ambient" in {c.name for c in plausibility_checks(narrow, room_temp_c=20.0) if not c.ok}


def test_a_run_that_never_gets_hot_is_refused():
    _, temp, duty = paper_run(duty=random_pwm_duties(3000, duty_max=0.065, seed=1))
    fit = calibrate(temp, duty)
    assert "heating" in failed(fit)


def test_the_held_out_window_heats_like_the_run_not_an_idle_tail():
    # Heating for the first 70 %, idle for the last 30 %: the old tail split scored the model on idle samples only.
    duty = random_pwm_duties(3000, duty_max=0.5, seed=3)
    duty[2100:] = 0.0
    _, temp, duty = paper_run(duty=duty)
    fit = calibrate(temp, duty)
    assert fit.data.holdout_heating_share > 0.4
    assert fit.test_start_sample < 2100 - 300
    assert fit.free_run_rmse_heating_c is not None and fit.accepted
    assert fit.train_samples + fit.test_samples >= fit.samples  # edge samples are shared


def test_choose_holdout_keeps_the_tail_when_it_is_representative():
    duty = np.tile([0.0, 0.3], 500)
    assert choose_holdout(duty, 300) == 700
    duty[700:] = 0.0
    start = choose_holdout(duty, 300)
    heat = duty >= 0.05
    assert start < 700 and abs(heat[start : start + 300].mean() - heat.mean()) <= 0.03


def test_a_model_that_underpredicts_heating_is_seen_at_the_peaks_and_refused():
    model, temp, duty = paper_run()
    weak = ThermalModel(model.a1, model.a2 * 0.8, model.a3)  # heats 20 % too little
    err = peak_errors(weak, temp, duty, 0.2)
    assert len(err) > 10 and np.median(err) < -5.0
    fit = calibrate(temp, duty)
    bad = replace(fit, peak_underprediction_c=float(-err.min()))
    assert "peaks" in {c.name for c in plausibility_checks(bad) if not c.ok}


def test_equation_error_never_returns_an_unstable_or_non_heating_model():
    # A thermocouple that does not follow the driven wire (another wire's channel): ordinary least squares says a2 < 0.
    duty = random_pwm_duties(1500, duty_max=0.5, seed=5)
    other = synthetic_run(ThermalModel.paper(), random_pwm_duties(1500, duty_max=0.5, seed=10), 0.3, seed=1)
    unbounded = np.linalg.lstsq(np.column_stack([other[:-1], duty[:-1], np.ones(1499)]), other[1:], rcond=None)[0]
    assert unbounded[1] < 0  # the planted failure
    fit = calibrate(other, duty, method="equation_error")
    assert 0.0 < fit.model.a1 < 1.0 and fit.model.a2 > 0.0
    assert not fit.accepted and {"heats", "held_out_error"} <= failed(fit)


def test_extrapolation_warning_when_t_set_is_far_above_the_calibration():
    doc = {"t_max_seen_c": 110.0}
    assert "extrapolated" in extrapolation_warning(doc, 150.0)
    assert "ceiling of 150 degC" in extrapolation_warning(doc, 150.0)
    assert extrapolation_warning(doc, 120.0) == ""
    assert extrapolation_warning({}, 250.0) == "" and extrapolation_warning(None, 250.0) == ""


@pytest.mark.skipif(not LAB_LOG.exists(), reason="the lab's logs are not on this machine")
@pytest.mark.parametrize("method", ["output_error", "equation_error"])
def test_the_lab_35_s_log_is_refused_on_every_wire(method):
    from smatui.analysis.importers import read_calibration

    for wire in ("limb0_fwd", "limb0_rev", "limb1_fwd", "limb1_rev"):
        data = read_calibration(LAB_LOG, wire=wire)
        fit = calibrate(data.temp_c, data.duty, dt_s=0.2, method=method)
        assert not fit.accepted, (wire, fit.to_json())
        assert "excitation" in failed(fit)  # 35 s of staircase pulses
        assert 0.0 < fit.model.a1 < 1.0 and fit.model.a2 > 0.0


def test_a_wire_that_starts_warm_takes_the_room_from_the_idle_thermocouples():
    from smatui.procedures.calibration import room_from_session

    _, temp, duty = paper_run()
    warm = temp + 20.0  # heated just before: its first samples are not the room
    temps = np.column_stack([warm, np.full(len(warm), 23.0), np.full(len(warm), np.nan), np.full(len(warm), 24.0)])
    assert room_from_session(temps, 0, warm, duty, 0.2) == pytest.approx(23.5)
    # Idle channels warmer than the wire's own start do not count.
    assert room_from_session(temps + [0, 40, 0, 40], 0, warm, duty, 0.2) == pytest.approx(warm[0], abs=0.5)
