import numpy as np
import pytest

from smatui.control.calibration import CalibrationError, calibrate, random_pwm_duties, synthetic_run
from smatui.control.generators import RandomPWMParams
from smatui.core.clock import VirtualClock
from smatui.core.model import ThermalModel
from smatui.procedures.calibration import run_calibration
from smatui.rig.sim import SIM_NOMINAL_MODEL, SimulatedRig
from smatui.store.session import read_session


def ten_minutes_on_the_paper_model(seed=0):
    model = ThermalModel.paper()
    duty = random_pwm_duties(3000, duty_max=0.5, seed=seed)  # 10 min at 0.2 s
    temp = synthetic_run(model, duty, noise_c=0.3, seed=seed + 100)
    return model, temp, duty


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_output_error_fit_recovers_the_paper_model(seed):
    model, temp, duty = ten_minutes_on_the_paper_model(seed)
    fit = calibrate(temp, duty, dt_s=0.2)
    m = fit.model
    assert abs(m.t_amb_c - 35.16) < 0.5
    assert m.alpha1 == pytest.approx(-0.079, rel=0.03)
    assert m.alpha2 == pytest.approx(29.22, rel=0.03)
    assert fit.free_run_rmse_c < 0.5  # about the noise level
    assert fit.test_samples > 800 and fit.samples == 3000


def test_equation_error_fit_is_offered_and_close():
    model, temp, duty = ten_minutes_on_the_paper_model(0)
    fit = calibrate(temp, duty, dt_s=0.2, method="equation_error")
    assert fit.method == "equation_error"
    assert fit.model.alpha2 == pytest.approx(29.22, rel=0.05)
    assert fit.one_step_rmse_c == pytest.approx(0.3 * np.sqrt(2), rel=0.25)


def test_output_error_predicts_better_on_a_lagging_sensor():
    # A thermocouple lag is the classic reason the one-step fit drifts in free run.
    model = ThermalModel.paper()
    duty = random_pwm_duties(3000, duty_max=0.5, seed=5)
    wire = synthetic_run(model, duty, 0.0)
    tc = np.empty_like(wire)
    tc[0] = wire[0]
    for k in range(1, len(wire)):
        tc[k] = tc[k - 1] + (wire[k] - tc[k - 1]) * 0.4
    tc += np.random.default_rng(1).normal(0, 0.3, len(tc))
    oe = calibrate(tc, duty, method="output_error")
    ee = calibrate(tc, duty, method="equation_error")
    assert oe.free_run_rmse_c < ee.free_run_rmse_c


def test_bad_data_is_refused_with_a_reason():
    with pytest.raises(CalibrationError, match="at least 100"):
        calibrate(np.full(50, 30.0), np.zeros(50))
    with pytest.raises(CalibrationError, match="excite"):
        calibrate(np.full(500, 30.0), np.full(500, 0.2))


def test_missing_samples_use_the_longest_clean_stretch():
    model, temp, duty = ten_minutes_on_the_paper_model(0)
    temp = temp.copy()
    temp[100] = np.nan
    fit = calibrate(temp, duty)
    assert fit.samples == 3000 - 101


def test_calibration_run_on_the_simulated_rig_matches_the_pinned_nominal_model(tmp_path):
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=0)
    fit, status, path = run_calibration(rig, clock, tmp_path / "cal.h5", params=RandomPWMParams(duration_s=600), seed=0)
    assert status == "completed"
    assert rig.applied_duties == (0.0,) * 4
    m = fit.model
    assert m.alpha1 == pytest.approx(SIM_NOMINAL_MODEL.alpha1, rel=0.05)
    assert m.alpha2 == pytest.approx(SIM_NOMINAL_MODEL.alpha2, rel=0.05)
    # T_amb is the least determined coefficient (a3 / (1 - a1)): the held-out window and the ceiling shift it.
    assert abs(m.t_amb_c - SIM_NOMINAL_MODEL.t_amb_c) < 2.0
    assert fit.accepted, fit.refusal()
    session = read_session(path)
    assert session.status == "completed"
    assert session.meta("calibration")["a2"] == pytest.approx(m.a2, rel=1e-5)
    assert session.meta("calibration")["accepted"] is True
    # The conservative limit is a ceiling the run holds (it used to overshoot by 6 degC: the thermocouple lags).
    assert session.samples["temp_c"][:, 0].max() <= 110 + 0.5
    assert fit.t_max_seen_c == session.samples["temp_c"][:, 0].max()


def test_equation_error_on_the_simulated_rig_is_refused_not_returned(tmp_path):
    # The lagging thermocouple biases the one-step fit (it returned a1 > 1 or T_amb of -26/-79 degC): refused now.
    from smatui.procedures.calibration import fit_session

    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=1)
    oe, _, path = run_calibration(rig, clock, tmp_path / "cal.h5", params=RandomPWMParams(duration_s=600), seed=1)
    ee = fit_session(path, method="equation_error")
    assert oe.accepted, oe.refusal()
    assert 0.0 < ee.model.a1 < 1.0 and ee.model.a2 > 0.0
    assert not ee.accepted and "ambient" in {c.name for c in ee.checks if not c.ok}
    assert "T_amb" in ee.refusal()
