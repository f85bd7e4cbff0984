"""Hot-swap rig checks: what the rig itself can verify about a freshly fitted bundle.

Plain functions (no Textual): the TUI's checklist and any script call the same code. Each returns a
``CheckResult`` whose ``detail`` says what was measured and whose ``what_to_do`` says how to fix a
failure, in one sentence each. Every function leaves every heater off on every way out.

* ``check_thermocouples``: each wire's thermocouple reads a plausible, steady room temperature, level with
  the rig's other thermocouples (a wire still cooling after a run is told to wait, not to check its bond).
* ``check_load_cell``: the load cell reads zero (within a tolerance) and does not wander.
* ``check_heat_pulse``: a short, supervised heat pulse on one wire must warm that wire's own thermocouple
  and not the others' (catches swapped heater/thermocouple wiring and open heater circuits); the force
  seen during the pulse is reported.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..core.clock import Clock
from ..rig.base import Rig, RigStatus, Sample

PERIOD_S = 0.2


@dataclass(frozen=True)
class CheckResult:
    step: str  # e.g. "thermocouple ch0", "load cell", "heat pulse ch1"
    ok: bool
    detail: str  # what was measured, one line
    what_to_do: str = ""  # empty when ok
    data: dict = field(default_factory=dict)

    def to_record(self, at: str) -> dict:
        """The form stored in the bundle registry's ``checks`` list."""
        return {
            "step": self.step,
            "ok": self.ok,
            "detail": self.detail,
            "what_to_do": self.what_to_do,
            "data": self.data,
            "at": at,
        }


@dataclass(frozen=True)
class CheckParams:
    tc_duration_s: float = 5.0
    room_min_c: float = 10.0
    room_max_c: float = 40.0
    tc_steady_c: float = 1.0  # peak-to-peak over the window
    tc_level_c: float = 3.0  # largest difference from the other thermocouples' median reading
    tc_cooling_c_per_s: float = 0.03  # a reading falling at least this fast is a wire still cooling
    lc_duration_s: float = 3.0
    lc_zero_tol_n: float = 0.10
    lc_steady_n: float = 0.08  # standard deviation of the readings once glitches are set aside
    lc_spike_n: float = 0.2  # a reading this far from the median (and 6 SD) is a glitch
    pulse_duty: float = 0.3
    pulse_s: float = 3.0
    pulse_observe_s: float = 2.0  # keep reading after the pulse: the thermocouple lags the wire
    pulse_max_c: float = 80.0  # the pulse stops early above this (the wire is not yet characterised)
    pulse_min_rise_c: float = 5.0
    pulse_other_max_rise_c: float = 2.0


def _fault_text(bits) -> str:
    names = {
        "TC_OPEN": "an open thermocouple",
        "TC_SHORT": "a shorted thermocouple",
        "SENSOR_MISSING": "no amplifier answering",
        "STALE": "a stale reading",
    }
    return " and ".join(names.get(b.name, b.name) for b in type(bits) if b in bits and b.value) or str(bits)


def _collect(
    rig: Rig,
    clock: Clock,
    duration_s: float,
    on_sample: Callable[[Sample], None] | None = None,
    stop: Callable[[], bool] | None = None,
) -> list[Sample]:
    """Samples every period for ``duration_s`` with every heater off."""
    out: list[Sample] = []
    t0 = clock.now()
    k = 0
    while True:
        k += 1
        if k * PERIOD_S > duration_s + 1e-9 or (stop is not None and stop()):
            return out
        clock.sleep_until(t0 + k * PERIOD_S)
        s = rig.read_sample()
        out.append(s)
        if on_sample is not None:
            on_sample(s)


def check_thermocouples(
    rig: Rig, clock: Clock, channels: Sequence[int], params: CheckParams = CheckParams(), on_sample=None, stop=None
) -> list[CheckResult]:
    """One result per channel: no fault flag, a room temperature, steady (heaters off throughout)."""
    try:
        rig.all_off()
        samples = _collect(rig, clock, params.tc_duration_s, on_sample, stop)
    finally:
        rig.all_off()
    return [_check_thermocouple(samples, ch, params) for ch in channels]


def _check_thermocouple(samples: list[Sample], ch: int, params: CheckParams) -> CheckResult:
    """One channel's result over the samples read with every heater off."""
    step = f"thermocouple ch{ch}"
    faults = [s.sensor_fault(ch) for s in samples if s.sensor_fault(ch)]
    temps = [s.temps_c[ch] for s in samples if math.isfinite(s.temps_c[ch])]
    if not samples:
        return CheckResult(step, False, "no samples were read", "check the rig connection, then retry")
    if faults or not temps:
        return CheckResult(
            step,
            False,
            f"channel {ch} reports {_fault_text(faults[0])}" if faults else f"channel {ch} gives no reading",
            f"check that thermocouple ch{ch} is plugged into its amplifier and not broken, then retry",
            {"fault_samples": len(faults), "samples": len(samples)},
        )
    mean = statistics.fmean(temps)
    ptp = max(temps) - min(temps)
    rate = _slope_c_per_s(samples, ch)
    reference = _reference_c(samples, ch, params)
    data = {
        "mean_c": round(mean, 3),
        "ptp_c": round(ptp, 3),
        "samples": len(temps),
        "rate_c_per_s": round(rate, 4),
        "reference_c": None if reference is None else round(reference, 3),
    }
    return _thermocouple_verdict(step, ch, mean, ptp, rate, reference, params, data)


def _thermocouple_verdict(
    step: str, ch: int, mean: float, ptp: float, rate: float, reference: float | None, params: CheckParams, data: dict
) -> CheckResult:
    """In order: still cooling, not a room temperature, not steady, not level with the others; else ok."""
    others = f" (the other thermocouples read {reference:.1f} degC)" if reference is not None else ""
    warm = mean > (reference if reference is not None else params.room_max_c) + params.tc_level_c
    if rate <= -params.tc_cooling_c_per_s and (warm or ptp > params.tc_steady_c):
        return CheckResult(
            step,
            False,
            f"still cooling: {mean:.1f} degC and falling {-rate:.2f} degC/s{others}",
            "wait a minute or two for the wire to reach room temperature, then retry",
            data,
        )
    if not params.room_min_c <= mean <= params.room_max_c:
        return CheckResult(
            step,
            False,
            f"reads {mean:.1f} degC, not a room temperature ({params.room_min_c:g}-{params.room_max_c:g})",
            f"let the wire cool, and check thermocouple ch{ch}'s type (K) and polarity, then retry",
            data,
        )
    if ptp > params.tc_steady_c:
        return CheckResult(
            step,
            False,
            f"reading wanders by {ptp:.2f} degC in {params.tc_duration_s:g} s (limit {params.tc_steady_c:g})",
            f"check thermocouple ch{ch}'s bond and its connector for a loose contact, then retry",
            data,
        )
    if reference is not None and abs(mean - reference) > params.tc_level_c:
        return CheckResult(
            step,
            False,
            f"reads {mean:.1f} degC, {mean - reference:+.1f} degC from the others{others}",
            f"check thermocouple ch{ch}'s type (K), polarity and bond, and that no heat source is near it, then retry",
            data,
        )
    return CheckResult(
        step,
        True,
        f"{mean:.1f} degC, steady within {ptp:.2f} degC"
        + (f", level with the others ({mean - reference:+.1f} degC)" if reference is not None else ""),
        "",
        data,
    )


def _slope_c_per_s(samples: list[Sample], ch: int) -> float:
    """Least-squares slope of one channel's reading over the window (0 when it cannot be told)."""
    pts = [(s.t_s, s.temps_c[ch]) for s in samples if math.isfinite(s.temps_c[ch])]
    if len(pts) < 3 or pts[-1][0] <= pts[0][0]:
        return 0.0
    t, y = np.array(pts).T
    return float(np.polyfit(t, y, 1)[0])


def _reference_c(samples: list[Sample], ch: int, params: CheckParams) -> float | None:
    """The median of the other channels' mean readings that are room temperatures: the room as the rig
    sees it (a wire that is itself warm or faulty is no reference)."""
    n = len(samples[0].temps_c) if samples else 0
    means = []
    for other in range(n):
        if other == ch:
            continue
        vals = [s.temps_c[other] for s in samples if math.isfinite(s.temps_c[other])]
        if vals and params.room_min_c <= statistics.fmean(vals) <= params.room_max_c:
            means.append(statistics.fmean(vals))
    return statistics.median(means) if means else None


def check_load_cell(
    rig: Rig, clock: Clock, params: CheckParams = CheckParams(), on_sample=None, stop=None
) -> CheckResult:
    """The load cell reads zero and is steady, with every heater off."""
    step = "load cell"
    try:
        rig.all_off()
        samples = _collect(rig, clock, params.lc_duration_s, on_sample, stop)
    finally:
        rig.all_off()
    if not samples:
        return CheckResult(step, False, "no samples were read", "check the rig connection, then retry")
    flagged = [s for s in samples if s.status & (RigStatus.FORCE_SATURATED | RigStatus.FORCE_MISSING)]
    if flagged:
        what = "saturated" if flagged[0].status & RigStatus.FORCE_SATURATED else "not answering"
        return CheckResult(
            step,
            False,
            f"load cell {what} in {len(flagged)} of {len(samples)} samples",
            "check the load-cell cable and that the foot is not pressing hard on the plate, then retry",
            {"flagged_samples": len(flagged)},
        )
    forces = [s.force_n for s in samples]
    # Robust statistics: one electrical glitch (load cells have them) must not fail a good cell, so the zero is
    # the median and the steadiness 1.4826 x MAD; isolated spikes are counted, and more than one fails.
    centre = statistics.median(forces)
    mad_sd = 1.4826 * statistics.median(abs(f - centre) for f in forces)
    inliers = [f for f in forces if abs(f - centre) <= max(params.lc_spike_n, 6.0 * mad_sd)]
    spikes = len(forces) - len(inliers)
    zero = statistics.fmean(inliers)
    sd = statistics.pstdev(inliers)
    data = {"zero_n": round(zero, 4), "sd_n": round(sd, 4), "spikes": spikes, "samples": len(forces)}
    # Steadiness first: the zero of a wandering reading means nothing.
    if spikes > 1:
        return CheckResult(
            step,
            False,
            f"reading wanders: {spikes} glitches in {len(forces)} samples",
            "check the load-cell cable and its shield and that nothing touches the plate, then retry",
            data,
        )
    if sd > params.lc_steady_n:
        return CheckResult(
            step,
            False,
            f"reading wanders (SD {sd:.3f} N, limit {params.lc_steady_n:g} N)",
            "check that nothing touches the force plate and the cable is seated, then retry",
            data,
        )
    if abs(zero) > params.lc_zero_tol_n:
        return CheckResult(
            step,
            False,
            f"reads {zero:+.3f} N with no heating (limit +-{params.lc_zero_tol_n:g} N)",
            "tare the load cell (zero it with the foot just touching), then retry",
            data,
        )
    note = ", 1 glitch ignored" if spikes else ""
    return CheckResult(step, True, f"zero {zero:+.3f} N, steady (SD {sd:.3f} N{note})", "", data)


def check_heat_pulse(
    rig: Rig, clock: Clock, channel: int, params: CheckParams = CheckParams(), on_sample=None, stop=None
) -> CheckResult:
    """Heat one wire briefly; only its own thermocouple may warm. Reports the rises and the force."""
    step = f"heat pulse ch{channel}"
    n = rig.info.n_channels
    base, samples, stopped_early = _pulse(rig, clock, channel, n, params, on_sample, stop)
    baseline = list(base.temps_c)
    if not samples:
        return CheckResult(step, False, "no samples were read", "check the rig connection, then retry")
    if any(s.sensor_fault(channel) for s in samples) or not math.isfinite(baseline[channel]):
        return CheckResult(
            step,
            False,
            f"thermocouple ch{channel} faulted during the pulse",
            f"check thermocouple ch{channel}'s connection, then retry",
        )
    rises = []
    for ch in range(n):
        vals = [s.temps_c[ch] for s in samples if math.isfinite(s.temps_c[ch])]
        rises.append(max(vals) - baseline[ch] if vals and math.isfinite(baseline[ch]) else math.nan)
    f0 = base.force_n
    peak_force = max(s.force_n for s in samples)
    data = {
        "rise_c": [None if not math.isfinite(r) else round(r, 2) for r in rises],
        "peak_force_n": round(peak_force, 4),
        "force_rise_n": round(peak_force - f0, 4),
        "duty": params.pulse_duty,
        "stopped_early": stopped_early,
    }
    return _pulse_verdict(step, channel, rises, peak_force, params, data)


def _pulse(
    rig: Rig, clock: Clock, channel: int, n: int, params: CheckParams, on_sample, stop
) -> tuple[Sample, list[Sample], str]:
    """The pulse itself: the reading before it, every period's reading, and why heating stopped early ("" if it
    did not). Heating stops at a sensor fault or above ``pulse_max_c``; every heater is off on every way out."""
    samples: list[Sample] = []
    stopped_early = ""
    try:
        rig.all_off()
        base = rig.read_sample()
        t0 = clock.now()
        k = 0
        heating = True
        while True:
            k += 1
            t = k * PERIOD_S
            if t > params.pulse_s + params.pulse_observe_s + 1e-9 or (stop is not None and stop()):
                break
            clock.sleep_until(t0 + t)
            s = rig.read_sample()
            samples.append(s)
            if on_sample is not None:
                on_sample(s)
            own = s.temps_c[channel]
            if heating and (s.sensor_fault(channel) or own > params.pulse_max_c):
                stopped_early = "sensor fault" if s.sensor_fault(channel) else f"{own:.0f} degC reached"
                heating = False
            if heating and t >= params.pulse_s - 1e-9:
                heating = False
            duties = [0.0] * n
            if heating:
                duties[channel] = params.pulse_duty
            rig.set_duties(duties)  # sent every period: the board's watchdog expects it
    finally:
        rig.all_off()
    return base, samples, stopped_early


def _pulse_verdict(
    step: str, channel: int, rises: list[float], peak_force: float, params: CheckParams, data: dict
) -> CheckResult:
    """Only the pulsed wire's thermocouple may warm, by at least ``pulse_min_rise_c``."""
    own = rises[channel]
    others = [(ch, r) for ch, r in enumerate(rises) if ch != channel and math.isfinite(r)]
    warmed = [ch for ch, r in others if r > max(params.pulse_other_max_rise_c, 0.25 * max(own, 0.0))]
    force_txt = f"force peak {peak_force:+.3f} N"
    if own < params.pulse_min_rise_c:
        if warmed:
            return CheckResult(
                step,
                False,
                f"heating ch{channel} warmed ch{', ch'.join(map(str, warmed))} instead (+{own:.1f} degC on "
                f"ch{channel})",
                f"heater ch{channel} and thermocouple ch{channel} are on different wires: swap the connections so "
                "each wire's "
                "heater and thermocouple share a channel, then retry",
                data,
            )
        return CheckResult(
            step,
            False,
            f"ch{channel} warmed only {own:+.1f} degC (at least {params.pulse_min_rise_c:g} expected); {force_txt}",
            f"check the crimps of wire ch{channel} and its ground return at the tip (open heater circuit), and that "
            "its "
            "thermocouple is bonded to it, then retry",
            data,
        )
    if warmed:
        return CheckResult(
            step,
            False,
            f"heating ch{channel} also warmed ch{', ch'.join(map(str, warmed))}",
            "two wires share a heater or their thermocouples are swapped: check the bundle's wiring, then retry",
            data,
        )
    return CheckResult(
        step,
        True,
        f"ch{channel} +{own:.1f} degC, others within {max((r for _, r in others), default=0.0):+.1f} degC; {force_txt}",
        "",
        data,
    )


def run_all_checks(
    rig: Rig,
    clock: Clock,
    channels: Sequence[int],
    params: CheckParams = CheckParams(),
    on_result: Callable[[CheckResult], None] | None = None,
    on_sample=None,
    stop=None,
) -> list[CheckResult]:
    """Thermocouples, then the load cell, then one pulse per wire; stops at the first failed group."""
    results: list[CheckResult] = []

    def emit(rs):
        for r in rs:
            results.append(r)
            if on_result is not None:
                on_result(r)
        return all(r.ok for r in rs)

    if not emit(check_thermocouples(rig, clock, channels, params, on_sample, stop)):
        return results
    if not emit([check_load_cell(rig, clock, params, on_sample, stop)]):
        return results
    for ch in channels:
        if not emit([check_heat_pulse(rig, clock, ch, params, on_sample, stop)]):
            break
    return results
