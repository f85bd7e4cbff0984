"""Windows and outlier rule on hand-made time series with known answers."""

import numpy as np
import pytest

from smatui.analysis.cycles import OutlierRule, cycle_maxima, maxima_arrays, outlier_mask, removed_by_cycle
from smatui.core.phases import PHASE_COOL, PHASE_HEAT, PHASE_HOLD, PHASE_IDLE, as_phase_codes

DT = 0.2


def c2_series(n_cycles=3, idle=10, heat=20, cool=25):
    """Trajectory: idle, then per cycle `heat` heat samples and `cool` cool samples; force rises while heating."""
    cycle, phase, force = [0] * idle, [PHASE_IDLE] * idle, [0.1] * idle
    peaks = []
    for v in range(1, n_cycles + 1):
        peak = 2.0 - 0.1 * v
        ramp = list(np.linspace(0.2, peak, heat))
        cycle += [v] * (heat + cool)
        phase += [PHASE_HEAT] * heat + [PHASE_COOL] * cool
        force += ramp + list(np.linspace(peak * 0.9, 0.2, cool))
        peaks.append(peak)
    n = len(cycle)
    t = np.arange(n) * DT
    return t, np.full(n, 100.0), np.array(force), np.array(cycle), np.array(phase, dtype=np.int8), peaks


def test_c2_window_is_the_heating_phase_and_max_is_found():
    t, temp, force, cycle, phase, peaks = c2_series()
    res = cycle_maxima(t, temp, force, cycle, phase, controller="C2")
    assert [r.cycle for r in res] == [1, 2, 3]
    for r, peak in zip(res, peaks):
        heat = np.flatnonzero((cycle == r.cycle) & (phase == PHASE_HEAT))
        assert (r.start, r.stop) == (heat[0], heat[-1] + 1)
        assert r.status == "ok" and r.f_max_n == pytest.approx(peak)
        assert r.t_at_max_s == pytest.approx(t[heat[-1]])  # ramp peaks at the last heating sample
        assert r.removed == ()


def test_c2_force_outside_the_heating_period_is_ignored():
    t, temp, force, cycle, phase, peaks = c2_series()
    cool2 = np.flatnonzero((cycle == 2) & (phase == PHASE_COOL))
    force[cool2[3]] = 5.0  # a big reading while cooling must not count
    res = cycle_maxima(t, temp, force, cycle, phase, controller="c2")
    assert res[1].f_max_n == pytest.approx(peaks[1])


def test_spike_in_window_is_removed_and_recorded():
    t, temp, force, cycle, phase, peaks = c2_series()
    heat = np.flatnonzero((cycle == 1) & (phase == PHASE_HEAT))
    spike = int(heat[8])
    force[spike] = 4.0
    # a two-sample spike at the very start of cycle 3's window (edge of the rolling median)
    heat3 = np.flatnonzero((cycle == 3) & (phase == PHASE_HEAT))
    force[heat3[0]] = force[heat3[1]] = 3.5
    res = cycle_maxima(t, temp, force, cycle, phase, controller="C2")
    assert res[0].removed == (spike,)
    assert res[0].f_max_n == pytest.approx(peaks[0])
    assert res[1].removed == ()
    assert set(res[2].removed) == {int(heat3[0]), int(heat3[1])}
    assert res[2].f_max_n == pytest.approx(peaks[2])
    assert removed_by_cycle(res) == {1: (spike,), 3: res[2].removed}


def test_outlier_rule_can_be_switched_off():
    t, temp, force, cycle, phase, _ = c2_series()
    heat = np.flatnonzero((cycle == 1) & (phase == PHASE_HEAT))
    force[heat[8]] = 4.0
    res = cycle_maxima(t, temp, force, cycle, phase, controller="C2", outliers=OutlierRule(enabled=False))
    assert res[0].f_max_n == 4.0 and res[0].removed == ()


def test_outlier_rule_keeps_clean_noisy_and_flat_signals():
    rng = np.random.default_rng(3)
    ramp = np.linspace(0.5, 2.0, 225) + rng.normal(0, 0.01, 225)
    assert not outlier_mask(ramp).any()
    quantised = np.round(np.full(200, 1.5) + rng.normal(0, 0.002, 200), 3)
    assert not outlier_mask(quantised).any()  # MAD ~0 would flag every wiggle without the floor
    plateau = np.full(50, 1.5)
    plateau[10] = 1.52  # within the 0.01 N floor x k
    assert not outlier_mask(plateau).any()
    plateau[20] = 1.9
    assert np.flatnonzero(outlier_mask(plateau)).tolist() == [20]


def c1_series(t_set=150.0):
    """One C1 cycle: temperature ramps to T_SET, holds, cools; a transient force spike early in the window."""
    temp = np.concatenate([np.linspace(30, 155, 40), np.full(30, 150.0), np.linspace(150, 35, 40)])
    n = temp.size
    force = np.linspace(0.5, 1.0, n)
    thr = t_set - 8
    k = int(np.flatnonzero(temp > thr)[0])
    end = k + int(np.flatnonzero(temp[k:] < thr)[0])
    cycle = np.ones(n, dtype=int)
    phase = np.array(["heat"] * 38 + ["hold"] * 32 + ["cool"] * 40)
    return np.arange(n) * DT, temp, force, cycle, phase, k, end


def test_c1_window_drops_first_half_of_the_above_threshold_run():
    t, temp, force, cycle, phase, k, end = c1_series()
    force[k + 1] = 3.0  # transient in the first half: dropped by the window, not the outlier rule
    true_peak_idx = k + (end - k) // 2 + 3
    force[true_peak_idx] = 1.4
    force[end + 2] = 1.6  # after T fell below the threshold: outside
    res = cycle_maxima(
        t, temp, force, cycle, phase, controller="C1", t_set_c=150.0, outliers=OutlierRule(enabled=False)
    )
    (r,) = res
    assert (r.start, r.stop) == (k + (end - k) // 2, end)
    assert r.f_max_n == pytest.approx(1.4)
    assert r.t_at_max_s == pytest.approx(t[true_peak_idx])


def test_c1_cycle_that_never_gets_hot_has_no_window():
    t, temp, force, cycle, phase, *_ = c1_series()
    cycle2 = np.concatenate([cycle, np.full(20, 2)])
    temp2 = np.concatenate([temp, np.full(20, 60.0)])
    res = cycle_maxima(
        np.arange(cycle2.size) * DT,
        temp2,
        np.ones(cycle2.size),
        cycle2,
        np.concatenate([phase, ["heat"] * 20]),
        controller="C1",
        t_set_c=150.0,
    )
    assert res[0].status == "ok"
    assert res[1].status == "no_window" and np.isnan(res[1].f_max_n)
    cycles, f = maxima_arrays(res)
    assert cycles.tolist() == [1] and f.size == 1


def test_c1_window_runs_to_cycle_end_when_temperature_stays_high():
    temp = np.concatenate([np.linspace(30, 150, 20), np.full(20, 150.0)])
    res = cycle_maxima(
        np.arange(40) * DT, temp, np.linspace(0, 1, 40), np.ones(40), ["heat"] * 40, controller="C1", t_set_c=150.0
    )
    k = int(np.flatnonzero(temp > 142)[0])
    assert (res[0].start, res[0].stop) == (k + (40 - k) // 2, 40)


def test_nan_force_is_missing_not_an_outlier():
    t, temp, force, cycle, phase, peaks = c2_series()
    heat1 = np.flatnonzero((cycle == 1) & (phase == PHASE_HEAT))
    force[heat1[5]] = np.nan
    heat2 = np.flatnonzero((cycle == 2) & (phase == PHASE_HEAT))
    force[heat2] = np.nan
    res = cycle_maxima(t, temp, force, cycle, phase, controller="C2")
    assert res[0].status == "ok" and res[0].removed == ()
    assert res[1].status == "no_force" and np.isnan(res[1].f_max_n)


def test_string_and_int_phases_agree():
    t, temp, force, cycle, phase, _ = c2_series()
    names = np.array(["idle", "heat", "hold", "cool"])[phase]
    a = cycle_maxima(t, temp, force, cycle, phase, controller="C2")
    b = cycle_maxima(t, temp, force, cycle, names, controller="C2")
    c = cycle_maxima(t, temp, force, cycle, np.char.encode(names.astype(str)), controller="C2")
    assert [r.f_max_n for r in a] == [r.f_max_n for r in b] == [r.f_max_n for r in c]
    assert as_phase_codes(["HOLD", "cool"]).tolist() == [PHASE_HOLD, PHASE_COOL]
    with pytest.raises(ValueError, match="unknown phase label"):
        as_phase_codes(["heat", "boil"])
    with pytest.raises(ValueError, match="unknown phase code"):
        as_phase_codes([0, 7])


def test_bad_inputs_are_refused():
    t, temp, force, cycle, phase, _ = c2_series()
    with pytest.raises(ValueError, match="decrease"):
        cycle_maxima(t, temp, force, cycle[::-1], phase, controller="C2")
    with pytest.raises(ValueError, match="same length"):
        cycle_maxima(t[:-1], temp, force, cycle, phase, controller="C2")
    with pytest.raises(ValueError, match="C1 windows need t_set_c"):
        cycle_maxima(t, temp, force, cycle, phase, controller="C1")
    with pytest.raises(ValueError, match="controller"):
        cycle_maxima(t, temp, force, cycle, phase, controller="C3")


def test_realistic_heating_window_keeps_its_edge_maximum_and_loses_only_spikes():
    rng = np.random.default_rng(11)
    n = 225  # 45 s at 5 Hz
    t = np.arange(n) * DT
    force = 0.3 + 1.6 / (1 + np.exp(-(t - 8.0) / 1.2)) + 0.05 * t / 45 + rng.normal(0, 0.01, n)
    force[-1] = force[-2] + 0.04  # the true maximum sits on the window's last sample
    spikes = [40, 41, 120, 200]
    force[spikes] = [3.9, 3.8, 0.0, 2.6]  # HX711-style glitches, up and down
    mask = outlier_mask(force)
    assert np.flatnonzero(mask).tolist() == spikes
    kept = np.flatnonzero(~mask)
    assert kept[np.argmax(force[kept])] == n - 1


def plateau_window(n=60, level=1.80, seed=3):
    """One C2 cycle whose heating window holds a flat force with a little noise."""
    rng = np.random.default_rng(seed)
    force = level + rng.normal(0, 0.005, n)
    return (np.arange(n) * DT, np.full(n, 100.0), force, np.ones(n, dtype=int), np.full(n, PHASE_HEAT, dtype=np.int8))


def test_genuine_two_sample_peak_is_kept():
    t, temp, force, cycle, phase = plateau_window()
    force[30:32] = 2.05  # a real 0.4 s peak; the old filter removed it and reported 1.81 N
    (res,) = cycle_maxima(t, temp, force, cycle, phase, controller="C2")
    assert res.f_max_n == pytest.approx(2.05)
    assert res.removed == ()


def test_one_sample_spike_of_the_same_height_is_removed():
    t, temp, force, cycle, phase = plateau_window()
    force[30] = 2.05
    (res,) = cycle_maxima(t, temp, force, cycle, phase, controller="C2")
    assert res.removed == (30,)
    assert res.f_max_n < 1.83


def test_two_sample_glitch_far_beyond_the_force_is_still_removed():
    t, temp, force, cycle, phase = plateau_window()
    force[30:32] = [3.9, 3.8]  # +2 N in 0.4 s and back: a glitch, not the muscle
    force[45:47] = 0.0  # two dropped readings
    (res,) = cycle_maxima(t, temp, force, cycle, phase, controller="C2")
    assert res.removed == (30, 31, 45, 46)
    assert res.f_max_n < 1.83
