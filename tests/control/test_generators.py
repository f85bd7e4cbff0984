import pytest

from smatui.control.generators import (
    C1Generator,
    C1Params,
    C2Generator,
    Phase,
    RandomPWMGenerator,
    RandomPWMParams,
    make_generator,
)

DT = 0.2


def drive(gen, temps, t0=0.0):
    """Feed a temperature sequence at 0.2 s steps; return the steps."""
    return [gen.step(t0 + i * DT, T) for i, T in enumerate(temps)]


def test_c2_heats_45_s_and_cools_65_s_per_cycle():
    gen = C2Generator(140.0, cycles=2)
    steps = []
    k = 0
    while True:
        s = gen.step(k * DT, 50.0)
        steps.append(s)
        k += 1
        if s.done:
            break
    cycle1 = [s for s in steps if s.cycle == 1]
    assert sum(s.phase == Phase.HEAT for s in cycle1) == 225  # 45 s
    assert sum(s.phase == Phase.COOL for s in cycle1) == 325  # 65 s
    assert all(s.u_hat == 0.5 for s in cycle1 if s.phase == Phase.HEAT)
    assert all(s.u_hat == 0.0 for s in cycle1 if s.phase == Phase.COOL)
    assert [s.completed_cycle for s in steps if s.completed_cycle] == [1, 2]
    assert steps[-1].done and steps[-1].u_hat == 0.0
    assert len(steps) == 2 * 550 + 1


def c1_trajectory(t_set, n_heat=50, n_hold=150, n_cool=60):
    up = [30 + (t_set - 30) * i / n_heat for i in range(n_heat)]
    hold = [t_set - 1.0] * n_hold
    down = [t_set - (t_set - 30) * i / n_cool for i in range(n_cool)]
    return up + hold + down


def test_c1_phases_follow_temperature():
    gen = C1Generator(140.0, cycles=1)
    steps = drive(gen, c1_trajectory(140.0))
    phases = [s.phase for s in steps]
    first_hold = phases.index(Phase.HOLD)
    first_cool = phases.index(Phase.COOL)
    # Hold starts once |T - T_SET| < 8 and lasts 20 s (100 steps).
    assert steps[first_hold - 1].phase == Phase.HEAT
    assert first_cool - first_hold == 100
    assert all(s.u_hat == 0.5 for s in steps[:first_cool])
    assert all(s.u_hat == 0.0 for s in steps[first_cool:])
    done = [s for s in steps if s.done]
    assert done and done[0].completed_cycle == 1


def test_c1_next_cycle_starts_when_cooled_below_35():
    gen = C1Generator(140.0, cycles=2)
    steps = drive(gen, c1_trajectory(140.0) + c1_trajectory(140.0))
    ends = [i for i, s in enumerate(steps) if s.completed_cycle == 1]
    assert len(ends) == 1
    assert steps[ends[0]].cycle == 2 and steps[ends[0]].phase == Phase.HEAT


def test_c1_setpoint_never_reached_times_out():
    gen = C1Generator(140.0, cycles=5, params=C1Params(heat_timeout_s=10.0))
    steps = drive(gen, [60.0] * 200)
    assert steps[-1].done or any(s.timeout for s in steps)
    out = next(s for s in steps if s.timeout)
    assert out.timeout == "heat_timeout" and out.u_hat == 0.0 and out.done


def test_c1_cool_down_that_never_ends_times_out():
    gen = C1Generator(140.0, cycles=5, params=C1Params(cool_timeout_s=5.0))
    steps = drive(gen, [30.0 + i for i in range(110)] + [139.0] * 100 + [60.0] * 200)
    out = next(s for s in steps if s.timeout)
    assert out.timeout == "cool_timeout" and out.done


def test_random_pwm_is_seeded_bounded_and_limited():
    p = RandomPWMParams(duration_s=60, duty_min=0.1, duty_max=0.4, temp_limit_c=100.0)
    a = [s.u_hat for s in drive(RandomPWMGenerator(p, seed=7), [50.0] * 300)]
    b = [s.u_hat for s in drive(RandomPWMGenerator(p, seed=7), [50.0] * 300)]
    c = [s.u_hat for s in drive(RandomPWMGenerator(p, seed=8), [50.0] * 300)]
    assert a == b and a != c
    assert all(0.1 <= u <= 0.4 for u in a)
    assert len(set(a)) > 3
    hot = drive(RandomPWMGenerator(p, seed=7), [120.0] * 10)
    assert all(s.u_hat == 0.0 for s in hot)
    end = drive(RandomPWMGenerator(p, seed=7), [50.0] * 301)[-1]
    assert end.done


@pytest.mark.parametrize("bad", [{"duty_min": 0.5, "duty_max": 0.2}, {"duration_s": 0}, {"switch_min_s": 0}])
def test_random_pwm_refuses_bad_ranges(bad):
    with pytest.raises(ValueError):
        RandomPWMGenerator(RandomPWMParams(**bad))


def test_make_generator_names_and_refuses_unknown():
    assert make_generator("C1", 140, 3).name == "C1"
    assert make_generator("C2", 140, 3, heat_s=10).params.heat_s == 10
    with pytest.raises(ValueError, match="C1 or C2"):
        make_generator("C3", 140, 3)
    with pytest.raises(ValueError, match="at least 1"):
        make_generator("C2", 140, 0)


def test_random_pwm_cuts_heating_before_a_rising_wire_passes_its_ceiling():
    from smatui.control.generators import RandomPWMGenerator, RandomPWMParams

    gen = RandomPWMGenerator(RandomPWMParams(duty_min=0.5, duty_max=0.5, temp_limit_c=110.0), seed=0)
    assert gen.step(0.0, 100.0).u_hat == 0.5
    assert gen.step(0.2, 101.0).u_hat == 0.5  # 5 degC/s: 106 degC in 1 s
    assert gen.step(0.4, 106.0).u_hat == 0.0  # 25 degC/s would pass 110 within the look-ahead
    assert gen.step(0.6, 106.0).u_hat == 0.0  # stays off until 5 degC under the ceiling
    assert gen.step(0.8, 104.9).u_hat == 0.5
    steady = RandomPWMGenerator(RandomPWMParams(duty_min=0.5, duty_max=0.5, temp_limit_c=110.0), seed=0)
    assert [steady.step(0.2 * k, 109.5).u_hat for k in range(3)] == [0.5] * 3  # not rising: heating allowed


def test_random_pwm_look_ahead_must_not_be_negative():
    from smatui.control.generators import RandomPWMGenerator, RandomPWMParams

    with pytest.raises(ValueError, match="look-ahead"):
        RandomPWMGenerator(RandomPWMParams(limit_lookahead_s=-1.0))
