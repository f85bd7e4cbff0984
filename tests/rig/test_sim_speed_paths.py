"""The simulated rig's fast paths give exactly the numbers of the plain code they replaced."""

import dataclasses
import hashlib
import math
import random

import pytest
from numpy.lib import recfunctions as rfn

from smatui.core.clock import VirtualClock
from smatui.procedures.fatigue import TrialSpec, run_trial
from smatui.rig.base import Sample, new_sample
from smatui.rig.plant import Bundle, PlantParams, WirePlant
from smatui.rig.sim import SimulatedRig, standard_normals
from smatui.store.session import read_session

OLD_CYCLE_FIELDS = (
    "cycle",
    "t_start_s",
    "t_end_s",
    "max_temp_c",
    "f_max_n",
    "t_f_max_s",
    "window_start_s",
    "window_end_s",
    "n_samples",
    "limited_fraction",
)


def test_standard_normals_match_gauss_call_for_call():
    a, b = random.Random(7), random.Random(7)
    for k in (5, 1, 2, 3, 4, 5, 5, 1):
        batched = standard_normals(a, k)
        assert batched == [b.gauss(0.0, 1.0) for _ in range(k)]
        assert a.gauss_next == b.gauss_next
    assert a.random() == b.random()


def _reference_advance(w: WirePlant, duty: float, dt_s: float) -> None:
    """The plant step as first written (attribute lookups, no caches): the fast version must match it bit for bit."""
    p, s = w.p, w.state
    if duty == 0.0 and s.xi == 0.0 and abs(s.temp_c - p.t_room_c) < 1e-6 and abs(s.tc_c - s.temp_c) < 1e-6:
        return

    def logistic(x):
        return 0.0 if x < -40.0 else 1.0 if x > 40.0 else 1.0 / (1.0 + math.exp(-x))

    n = max(1, int(round(p.substeps * dt_s / p.dt_s)))
    h = dt_s / n
    t50_h = p.xi_t50_heat_c + w.bundle.t50_shift_c
    t50_c = p.xi_t50_cool_c + w.bundle.t50_shift_c
    for _ in range(n):
        dtr = s.temp_c - p.t_room_c
        power = p.q_heat_c_per_s * duty / (1.0 - p.r_drop * s.xi)
        cooling = p.k_conv_per_s * dtr * (1.0 + p.k_nl_per_c * max(dtr, 0.0))
        temp = s.temp_c + h * (power - cooling)
        xi_heat = logistic((temp - t50_h) / p.xi_width_heat_c)
        xi_cool = logistic((temp - t50_c) / p.xi_width_cool_c)
        xi = s.xi
        if xi_heat > xi:
            xi = xi_heat
        elif xi_cool < xi:
            xi = xi_cool
        temp -= p.latent_c * (xi - s.xi)
        s.xi = xi
        s.temp_c = temp
        s.tc_c += (temp - s.tc_c) * (1.0 - math.exp(-h / p.tc_tau_s))
        s.peak_c = max(s.peak_c, temp)
        s.xi_peak = max(s.xi_peak, xi)
        s.hot_s += xi * h
        if xi > 0.15:
            s.was_hot = True
        elif s.was_hot and xi < 0.05:
            w._end_cycle()
            s.was_hot = False


def test_fast_plant_step_matches_the_reference_bit_for_bit():
    params = PlantParams()
    bundle = Bundle(f_cap_n=2.2, t50_shift_c=1.5, h_floor=0.7, hot_spread=0.1)
    fast, ref = WirePlant(params, bundle, random.Random(1)), WirePlant(params, bundle, random.Random(1))
    drive = random.Random(3)
    for k in range(6000):
        duty = 0.6 if (k // 300) % 2 == 0 else 0.0  # 60 s hot, 60 s cold: many cycles, with fatigue
        dt = 0.2 + drive.uniform(-1e-9, 1e-9) if k % 7 else 0.45  # float jitter and the odd long gap
        fast.advance(duty, dt)
        _reference_advance(ref, duty, dt)
    assert fast.cycles_seen == ref.cycles_seen > 5
    assert fast.state == ref.state
    assert fast.export_state() == ref.export_state()
    assert fast.force_n() == ref.force_n()


def test_same_seed_gives_the_same_session_as_before_the_speed_work(tmp_path):
    # Fingerprint recorded with the code before the speed work (commit 2ed498b). If the plant's physics is
    # changed on purpose, record the new fingerprint here and say so in the commit.
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=3)
    res, path = run_trial(TrialSpec("C2", 140.0, 5, "FP"), rig, clock, rig.nominal_model(), tmp_path / "x.h5")
    s = read_session(path)
    assert res.samples == 2751
    assert hashlib.sha256(s.samples.tobytes()).hexdigest()[:16] == "0a7c3365b7e5ffbc"
    # The cycle fields of that time (later columns, e.g. the model error, are new and not part of the fingerprint).
    old = rfn.repack_fields(s.cycles[list(OLD_CYCLE_FIELDS)])
    assert hashlib.sha256(old.tobytes()).hexdigest()[:16] == "346e3d7bcc6ea10a"


def test_new_sample_builds_the_same_sample_as_the_constructor():
    args = (1.25, (140.0625, 24.0, math.nan, 23.9375), -0.5, (0, 0, 0x21, 0), 0x24, 7)
    fast, plain = new_sample(*args), Sample(*args)
    assert type(fast) is Sample
    assert repr(fast) == repr(plain)
    assert [getattr(fast, f.name) for f in dataclasses.fields(Sample)] == list(args)
    assert dataclasses.replace(fast, status=0).status == 0
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.force_n = 0.0
