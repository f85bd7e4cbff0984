"""The simulated rig's fast paths give exactly the numbers of the plain code they replaced."""

import dataclasses
import hashlib
import math
import random

import numpy as np
import pytest
from numpy.lib import recfunctions as rfn

from smatui.core.clock import VirtualClock
from smatui.procedures.fatigue import TrialSpec, run_trial
from smatui.rig.base import RigStatus, Sample
from smatui.rig.plant import Bundle, LiftParams, PlantParams, WirePlant
from smatui.rig.sim import ROUND_MAGIC, Fault, SensorNoise, SimulatedRig, new_sample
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


def test_noise_stream_is_the_same_sequence_however_it_is_taken():
    # The fast path takes a sample's worth at once, the plain path one value per reading: same numbers,
    # across block boundaries too.
    a, b = SensorNoise("noise-7", 0.0), SensorNoise("noise-7", 0.0)
    taken = []
    for k in (5, 1, 2, 3, 4, 5, 5, 1) * 1000:
        taken += a.normals(k)
    assert len(taken) > 3 * SensorNoise.BLOCK
    assert taken == [b.normals(1)[0] for _ in range(len(taken))]
    assert SensorNoise("noise-7", 0.0).normals(10) == taken[:10]  # run to run
    assert SensorNoise("noise-8", 0.0).normals(10) != taken[:10]  # another seed, another stream


def test_noise_stream_is_standard_normal_and_spikes_come_at_their_rate():
    noise = SensorNoise("noise-0", 0.0)
    z = np.array(noise.normals(200_000))
    assert abs(z.mean()) < 0.01 and abs(z.std() - 1.0) < 0.01
    assert abs((np.abs(z) < 1.0).mean() - 0.6827) < 0.005  # Gaussian, not just unit variance
    # Spikes: independent per read with probability p, sizes spike_n * U(0.5, 1.5) of either sign.
    p, reads = 0.01, 200_000
    noise = SensorNoise("noise-0", p)
    sizes = []
    for _ in range(reads):
        noise.reads_to_spike -= 1
        if not noise.reads_to_spike:
            sizes.append(noise.spike(1.2))
    assert abs(len(sizes) - p * reads) < 4 * math.sqrt(p * reads)
    sizes = np.array(sizes)
    assert np.all((np.abs(sizes) >= 0.6) & (np.abs(sizes) <= 1.8))
    assert abs((sizes > 0).mean() - 0.5) < 0.1
    assert SensorNoise("noise-0", 0.0).reads_to_spike == math.inf


def test_fault_path_gives_the_fast_paths_samples_until_a_fault_acts():
    # A fault that is injected but not yet active must not change the data: both paths draw the same noise.
    clocks = VirtualClock(), VirtualClock()
    params = PlantParams(spike_prob=0.01)  # spikes often enough to take that path too
    fast = SimulatedRig(clocks[0], seed=5, params=params)
    plain = SimulatedRig(clocks[1], seed=5, params=params, faults=[Fault("stuck", 2, at_s=1e9)])
    drive = random.Random(1)
    spikes = 0
    for k in range(3000):
        duties = [0.5 if (k // 150) % 2 == 0 else 0.0, 0.0, drive.choice((0.0, 0.3)), 0.0]
        got = []
        for clock, rig in zip(clocks, (fast, plain)):
            clock.advance(0.2)
            got.append(rig.read_sample())
            rig.set_duties(duties)
        assert got[0] == got[1]
        spikes += abs(got[0].force_n - fast._wire_force()) > 0.3  # noise is 0.012 N, a spike at least 0.6 N
    assert spikes > 10
    assert fast.export_bundle_state() == plain.export_bundle_state()


@pytest.mark.parametrize(
    "rig_kwargs",
    [{}, {"heater_map": [1, 0, 2, 3]}, {"lift": LiftParams()}],
    ids=["blocked", "miswired", "lift"],
)
def test_fast_read_gives_the_full_paths_samples_over_odd_schedules(rig_kwargs):
    # The fast read advances, reads and weighs each wire in one pass and hands the lift, a miswired bundle and a
    # lapsed heat permission to _advance_plain. Against the fault path (always _advance_plain, then the readings)
    # over uneven steps, reads with no time between them, duties set between reads, and silences long enough for
    # the board's watchdog to switch the heat off.
    clocks = VirtualClock(), VirtualClock()
    fast = SimulatedRig(clocks[0], seed=9, **rig_kwargs)
    plain = SimulatedRig(clocks[1], seed=9, faults=[Fault("stuck", 3, at_s=1e9)], **rig_kwargs)
    drive = random.Random(2)
    tripped = 0
    for k in range(4000):
        duties = [drive.choice((0.0, 0.4, 1.0)) if (k // 120) % 2 == 0 else 0.0, 0.0, drive.choice((0.0, 0.2)), 0.0]
        step = drive.choice((0.2, 0.2, 0.2, 0.0, 0.05, 0.7 if k % 97 == 0 else 0.2))
        command = drive.random() > 0.02  # now and then no command: the watchdog lapses
        got = []
        for clock, rig in zip(clocks, (fast, plain)):
            clock.advance(step)
            got.append(rig.read_sample())
            if command:
                clock.advance(step / 4)  # a command that comes a little after the read moves the plant itself
                rig.set_duties(duties)
        assert got[0] == got[1], k
        tripped += bool(got[0].status & RigStatus.WATCHDOG_TRIPPED)
    assert tripped > 0
    assert fast.true_state() == plain.true_state()
    assert fast.export_bundle_state() == plain.export_bundle_state()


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


def test_same_seed_gives_the_same_session_as_recorded(tmp_path):
    # Fingerprint first recorded with the code before the speed work (commit 2ed498b); re-recorded when the sensor
    # noise moved to numpy blocks (SensorNoise: another realisation of the same noise, the plant unchanged). If
    # the physics or the noise stream is changed on purpose, record the new fingerprint here and say so in the commit.
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=3)
    res, path = run_trial(TrialSpec("C2", 140.0, 5, "FP"), rig, clock, rig.nominal_model(), tmp_path / "x.h5")
    s = read_session(path)
    assert res.samples == 2751
    assert hashlib.sha256(s.samples.tobytes()).hexdigest()[:16] == "eaacbf7c64f1fe3a"
    # The cycle fields of that time (later columns, e.g. the model error, are new and not part of the fingerprint).
    old = rfn.repack_fields(s.cycles[list(OLD_CYCLE_FIELDS)])
    assert hashlib.sha256(old.tobytes()).hexdigest()[:16] == "10610fcbd6be3742"


def test_new_sample_builds_the_same_sample_as_the_constructor():
    args = (1.25, (140.0625, 24.0, math.nan, 23.9375), -0.5, (0, 0, 0x21, 0), 0x24, 7)
    fast, plain = new_sample(*args), Sample(*args)
    assert type(fast) is Sample
    assert repr(fast) == repr(plain)
    assert [getattr(fast, f.name) for f in dataclasses.fields(Sample)] == list(args)
    assert dataclasses.replace(fast, status=0).status == 0
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.force_n = 0.0


def test_quantising_by_the_magic_constant_is_round_half_even_bit_for_bit():
    # The fast path's (x / step + M - M) * step against the plain path's round(x / step) * step: random
    # readings over the thermocouple's whole range, and exact half steps (the ties, which go to even).
    step = PlantParams().tc_step_c
    rng = random.Random(11)
    xs = [rng.uniform(-300.0, 2000.0) for _ in range(200_000)]
    xs += [(k + 0.5) * step for k in range(-5000, 5000)] + [0.0, -0.0, step / 2, -step / 2, 1e-300, -1e-300]
    xs += [rng.uniform(-1.0, 1.0) * 2.0**50 * step for _ in range(1000)]  # far past any reading
    for x in xs:
        expected = round(x / step) * step
        got = (x / step + ROUND_MAGIC - ROUND_MAGIC) * step
        assert got.hex() == expected.hex(), x


def test_a_command_equal_to_the_duties_in_force_keeps_them_checked_and_unshared():
    rig = SimulatedRig(VirtualClock(), seed=0)
    command = [0.5, 0.0, 0.0, 0.0]
    rig.set_duties(command)
    command[0] = 0.9  # the caller's list is the caller's: the rig kept its own copy
    assert rig.applied_duties == (0.5, 0.0, 0.0, 0.0)
    # Equal values of other types: still the checked floats.
    rig.set_duties([np.float64(0.5), 0, False, 0.0])
    assert rig.applied_duties == (0.5, 0.0, 0.0, 0.0)
    assert all(type(d) is float for d in rig.applied_duties)
    # NaN never equals the duties in force: it is clamped to off, as are values out of range.
    rig.set_duties([math.nan, 0.0, 0.0, 0.0])
    assert rig.applied_duties == (0.0, 0.0, 0.0, 0.0)
    rig.set_duties([1.5, -0.2, 0.0, 0.0])
    assert rig.applied_duties == (1.0, 0.0, 0.0, 0.0)
    rig.set_duties(np.array([0.25, 0.0, 0.0, 0.0]))  # not a list: checked element by element
    assert rig.applied_duties == (0.25, 0.0, 0.0, 0.0) and type(rig.applied_duties[0]) is float
    with pytest.raises(ValueError, match="expected 4 duties"):
        rig.set_duties([0.25, 0.0, 0.0])
