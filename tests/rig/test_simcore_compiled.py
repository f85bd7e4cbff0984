"""The simulated rig's compiled core gives the Python versions' numbers bit for bit, and fails where they do."""

import math
import random
import struct

import pytest

from smatui.rig import plant, sim
from smatui.rig.plant import Bundle, PlantParams, WirePlant

from .conftest import require_compiled_simcore


@pytest.fixture
def compiled():
    return require_compiled_simcore().substeps


@pytest.fixture
def compiled_readings():
    return require_compiled_simcore().readings


def _bits(values: tuple) -> tuple:
    """Each value's exact bits (floats by their IEEE 754 pattern, so NaN equals NaN and -0.0 differs from 0.0)."""
    return tuple(struct.pack("<d", v) if isinstance(v, float) else (type(v), v) for v in values)


def _cache(rng: random.Random, dt_s: float = 0.2) -> tuple:
    """A step cache as WirePlant builds it, for plant parameters drawn around the defaults."""
    params = PlantParams(
        substeps=rng.choice((1, 2, 3, 5)),
        t_room_c=rng.uniform(10.0, 40.0),
        q_heat_c_per_s=rng.uniform(5.0, 120.0),
        r_drop=rng.uniform(0.0, 0.3),
        k_conv_per_s=rng.uniform(0.01, 0.2),
        k_nl_per_c=rng.uniform(0.0, 0.02),
        latent_c=rng.uniform(0.0, 20.0),
        tc_tau_s=rng.uniform(0.05, 2.0),
        xi_t50_heat_c=rng.uniform(60.0, 120.0),
        xi_width_heat_c=rng.uniform(0.5, 20.0),
        xi_t50_cool_c=rng.uniform(40.0, 100.0),
        xi_width_cool_c=rng.uniform(0.5, 20.0),
    )
    wire = WirePlant(params, Bundle(2.0, rng.uniform(-5.0, 5.0), 0.7, 0.0), random.Random(0))
    return wire._make_step_cache(dt_s)


def _state(rng: random.Random) -> tuple:
    temp = rng.uniform(-20.0, 400.0)
    return (
        temp,
        rng.choice((0.0, 1.0, rng.random(), rng.uniform(0.0, 0.06), rng.uniform(0.1, 0.2))),
        temp + rng.uniform(-30.0, 30.0),
        rng.choice((-math.inf, rng.uniform(20.0, 300.0))),
        rng.random(),
        rng.uniform(0.0, 100.0),
        rng.random() < 0.5,
    )


def test_compiled_substeps_match_plant_py_bit_for_bit_over_random_states(compiled):
    rng = random.Random(20261220)
    stopped = 0
    for _ in range(20_000):
        cache = _cache(rng, rng.choice((0.2, 0.2 + 1e-12, 0.45, 0.05)))
        q = cache[5] * rng.choice((0.0, 1.0, rng.random()))
        args = (cache, q, rng.choice((0, 1, 2, cache[0], 7)), *_state(rng))
        got, want = compiled(*args), plant._substeps_py(*args)
        assert _bits(got) == _bits(want), args
        stopped += want[-1] >= 0
    assert stopped > 1000  # cycle ends in the middle of a step were among them


def test_a_cycle_that_ends_mid_step_stops_there_with_the_substeps_left(compiled):
    # A hot wire that was transformed, no heat, room-temperature air: it falls back to martensite.
    cache = _cache(random.Random(1))
    cache = (5, 0.5, *cache[2:])  # five long substeps
    args = (cache, 0.0, 5, cache[3] - 40.0, 0.1, 60.0, 150.0, 1.0, 30.0, True)
    got, want = compiled(*args), plant._substeps_py(*args)
    assert _bits(got) == _bits(want)
    assert 0 <= got[-1] < 5 and got[6] is True
    # Called again for the substeps left (as WirePlant.advance does, after the fatigue step), it goes on from there.
    rest = (cache, 0.0, got[-1], *got[:6], False)
    assert _bits(compiled(*rest)) == _bits(plant._substeps_py(*rest))
    assert compiled(*rest)[-1] == -1


def test_numbers_of_other_types_and_non_finite_values_are_taken_as_python_takes_them(compiled):
    cache = _cache(random.Random(2))
    for args in (
        (cache, 0, 2, 24, 0, 24, -math.inf, 0, 0, False),  # ints, as a state restored from JSON may carry
        (cache, math.nan, 2, 100.0, 0.5, 90.0, 120.0, 0.5, 1.0, True),
        (cache, math.inf, 2, 100.0, 0.5, 90.0, 120.0, 0.5, 1.0, False),
        (cache, 10.0, 2, math.nan, 0.5, 90.0, 120.0, 0.5, 1.0, True),
        (cache, 10.0, 2, 1e308, 0.5, 1e308, 1e308, 0.5, 1.0, True),
    ):
        assert _bits(compiled(*args)) == _bits(plant._substeps_py(*args)), args


def test_a_zero_divisor_raises_as_in_python(compiled):
    cache = _cache(random.Random(3))
    for bad in (
        cache[:10] + (0.0,) + cache[11:],  # no heating-curve width
        cache[:6] + (1.0,) + cache[7:],  # a resistance drop of 100 % at xi = 1
    ):
        args = (bad, 10.0, 2, 200.0, 1.0, 190.0, 200.0, 1.0, 5.0, True)
        with pytest.raises(ZeroDivisionError):
            plant._substeps_py(*args)
        with pytest.raises(ZeroDivisionError):
            compiled(*args)


def test_wrong_arguments_are_refused_with_a_type_error(compiled):
    cache = _cache(random.Random(4))
    state = (24.0, 0.0, 24.0, -math.inf, 0.0, 0.0, False)
    with pytest.raises(TypeError, match="10 arguments"):
        compiled(cache, 1.0, 2, *state[:-1])
    with pytest.raises(TypeError, match="step cache"):
        compiled(cache[:-1], 1.0, 2, *state)
    with pytest.raises(TypeError):
        compiled(cache, "1.0", 2, *state)
    with pytest.raises(TypeError):
        compiled(cache, 1.0, 2.0, *state)


def test_compiled_readings_match_sim_py_bit_for_bit(compiled_readings):
    rng = random.Random(7)
    halves = 0
    for _ in range(20_000):
        n = rng.choice((1, 4, 8))
        step = rng.choice((1.0 / 16.0, 0.25, 1.0, 0.1, 1e-3))
        values = [
            rng.choice((rng.uniform(-50.0, 400.0), 24.0, 24.0 + step / 2, -0.0, math.nan, math.inf, 1e300))
            for _ in range(n)
        ]
        z = [rng.gauss(0.0, 1.0) if rng.random() < 0.9 else rng.choice((0.0, -0.0, 0.5)) for _ in range(n + 1)]
        noise = rng.choice((0.08, 0.0, 1.0, 1e-6))
        got, want = compiled_readings(values, z, noise, step), sim._readings_py(values, z, noise, step)
        assert _bits(got) == _bits(want), (values, z, noise, step)
        halves += any(v == 24.0 + step / 2 for v in values)
    assert halves > 100  # exact halves of a step (round half to even) were among them


def test_compiled_readings_take_what_python_takes_and_refuse_what_it_refuses(compiled_readings):
    # As many readings as the shorter list, ints as numbers, a zero step raises.
    for args in (([30.0, 40.0], [0.1], 0.08, 0.0625), ([30, 40], [0, 1, 2], 1, 1), ([], [0.5], 0.08, 0.0625)):
        assert _bits(compiled_readings(*args)) == _bits(sim._readings_py(*args))
    with pytest.raises(ZeroDivisionError):
        sim._readings_py([30.0], [0.1], 0.08, 0.0)
    with pytest.raises(ZeroDivisionError):
        compiled_readings([30.0], [0.1], 0.08, 0.0)
    with pytest.raises(TypeError):
        compiled_readings((30.0,), [0.1], 0.08, 0.0625)
    with pytest.raises(TypeError):
        compiled_readings([30.0], [0.1], 0.08)
    with pytest.raises(TypeError):
        compiled_readings(["30"], [0.1], 0.08, 0.0625)


def test_compiled_readings_survive_a_number_that_empties_the_lists_while_it_converts(compiled_readings):
    # A number's __float__ may run any code. The compiled loop must not read past a list that shrank under it.
    values, z = [30.0, 0.0, 40.0], [0.1, 0.2, 0.3, 0.4]

    class Emptying:
        def __float__(self):
            values.clear()
            z.clear()
            return 35.0

    values[1] = Emptying()
    with pytest.raises(RuntimeError, match="changed size"):
        compiled_readings(values, z, 0.08, 0.0625)
