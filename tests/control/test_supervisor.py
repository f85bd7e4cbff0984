import math
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smatui.control.supervisor import Supervisor
from smatui.core.model import ThermalModel

models = st.builds(
    ThermalModel.from_continuous,
    t_amb_c=st.floats(10, 45),
    alpha1=st.floats(-0.5, -0.005),
    alpha2=st.floats(1.0, 80.0),
    dt_s=st.just(0.2),
)


@settings(max_examples=400, deadline=None)
@given(model=models, t_set=st.floats(50, 250), gamma=st.floats(0.01, 1.0), frac=st.floats(0, 1), u_hat=st.floats(0, 1))
def test_next_temperature_never_exceeds_t_set(model, t_set, gamma, frac, u_hat):
    sup = Supervisor(model, t_set, gamma)
    temp = model.t_amb_c + frac * (t_set - model.t_amb_c)  # any temperature between ambient and T_SET
    out = sup.limit(temp, u_hat)
    assert 0.0 <= out.duty <= 1.0
    assert out.duty <= u_hat + 1e-12
    assert model.predict(temp, out.duty) <= t_set + 1e-9


@settings(max_examples=200, deadline=None)
@given(model=models, t_set_frac=st.floats(0.2, 0.9), gamma=st.floats(0.05, 1.0))
def test_closed_loop_on_the_exact_plant_settles_at_t_set(model, t_set_frac, gamma):
    # A setpoint the plant can reach at the nominal duty 0.5, as in the trials.
    t_set = model.t_amb_c + t_set_frac * (model.steady_state_c(0.5) - model.t_amb_c)
    if t_set - model.t_amb_c < 5:
        return
    sup = Supervisor(model, t_set, gamma)
    temp = model.t_amb_c
    for _ in range(20000):
        temp = model.predict(temp, sup.limit(temp, 0.5).duty)
    assert abs(temp - t_set) < 0.5


def test_the_paper_settles_at_140():
    model = ThermalModel.paper()
    sup = Supervisor(model, 140.0, 0.15)
    temp, limited = 30.0, []
    for _ in range(3000):
        out = sup.limit(temp, 0.5)
        limited.append(out.limited)
        temp = model.predict(temp, out.duty)
    assert temp == pytest.approx(140.0, abs=0.01)
    assert not limited[0] and limited[-1]  # free heating at first, held by the supervisor at the end


def test_limited_flag_only_when_duty_lowered():
    sup = Supervisor(ThermalModel.paper(), 140.0)
    assert not sup.limit(40.0, 0.5).limited
    assert sup.limit(139.0, 0.5).limited
    assert not sup.limit(139.0, 0.0).limited


def test_gamma_outside_range_refused():
    with pytest.raises(ValueError, match="gamma"):
        Supervisor(ThermalModel.paper(), 140.0, 0.0)


def test_duty_is_limit_without_the_object():
    rng = random.Random(5)
    sup = Supervisor(ThermalModel.paper(), 140.0, 0.15)
    specials = [0.0, -0.0, 1.0, -1.0, 2.0, 0.5, math.nan, math.inf, -math.inf]
    cases = [(rng.uniform(0, 300), rng.choice(specials + [rng.uniform(-1, 2)])) for _ in range(2000)]
    cases += [(t, u) for t in (math.nan, 139.9, 140.0, 400.0, -50.0) for u in specials]
    for temp, u_hat in cases:
        out = sup.limit(temp, u_hat)
        u, limited = sup.duty(temp, u_hat)
        assert (math.copysign(1.0, u), limited) == (math.copysign(1.0, out.duty), out.limited)
        assert u == out.duty or (math.isnan(u) and math.isnan(out.duty))
