import math

import pytest

from smatui.core.model import ModelError, ThermalModel


def test_paper_numbers_give_a2_alpha2_times_dt():
    m = ThermalModel.paper()
    assert m.a1 == pytest.approx(1 - 0.079 * 0.2)  # 0.9842
    assert m.a2 == pytest.approx(5.844)  # alpha2*dt, not the paper's typo alpha2/dt (146.1)
    assert m.a3 == pytest.approx(0.079 * 35.16 * 0.2)
    assert (m.t_amb_c, m.alpha1, m.alpha2) == pytest.approx((35.16, -0.079, 29.22))


def test_model_prediction_is_the_euler_step_of_the_continuous_form():
    m = ThermalModel.paper()
    t, u = 80.0, 0.4
    continuous = t + (-0.079 * (t - 35.16) + 29.22 * u) * 0.2
    assert m.predict(t, u) == pytest.approx(continuous)
    assert m.steady_state_c(0.0) == pytest.approx(35.16)


@pytest.mark.parametrize(
    "a1,a2", [(1.0, 5.0), (1.01, 5.0), (0.0, 5.0), (-0.5, 5.0), (0.98, 0.0), (0.98, -1.0), (math.nan, 1.0)]
)
def test_unusable_coefficients_are_refused(a1, a2):
    with pytest.raises(ModelError, match="recalibrate|heater|number"):
        ThermalModel(a1, a2, 0.5)


def test_round_trip_through_dict():
    m = ThermalModel.paper()
    assert ThermalModel.from_dict(m.to_dict()) == m
