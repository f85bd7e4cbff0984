"""What shows a drill's fault really happened, and the verdict (procedures/drills.py runs the drill).

A drill passes only on evidence: a reaction to a fault that never happened proves nothing. Each drill names
what it needs (``EVIDENCE``), measured by the drill itself, never taken from the injection's word:

- ``stalled-loop``, ``host-killed``: ``stall_s``, how long the control thread really hung (at least 90 % of STALL_S);
- ``detached-tc``, ``tc-swapped``: ``reading_gap_c``, how far the reading left the wire's true temperature (20 degC);
- ``tc-open``: ``bad_readings`` (readings that were no number) or the TC_OPEN bit;
- ``i2c-stuck``: the SENSOR_MISSING bit, or ``i2c_recoveries`` (the emulator's SDA releases): a board that "recovered by
  itself" passes only with at least one recovery counted;
- ``load-cell-stuck``: the FORCE_STUCK or FORCE_MISSING bit;
- ``board-reset``: ``reboots``, the rig's own count of board resets (or the RESET_SEEN bit);
- ``serial-flood``: ``flood_frames`` sent (at least 1000), ``frames_received`` by the board (at least as many), the
  telemetry rate during the flood kept to 80 % of the rate before it, and no reboot;
- ``mosfet-stuck``, ``mosfet-stuck-other``: ``true_rise_c``, the stuck wire's true rise after the fault (5 degC), and
  that it stopped: over the watch's last second it rose less than 0.5 degC/s (``end_slope_c_per_s``);
- ``weak-supply``: ``true_drop_c``, how far the wire fell below its temperature at the fault (3 degC).

Besides: heaters that must go off must stay off for the rest of the watch: ``heaters_off_after_s`` is where their
last all-off stretch began (a heater on again starts the count anew; ``reheat_after_s`` is when one last came on
again), and ``detect_within_s`` counts only the drill's expected fault kinds.
"""

from __future__ import annotations

import math

from ..core.limits import FIRMWARE_CUTOFF_C
from ..rig.base import ChannelStatus, RigStatus
from .drills import FIRMWARE_EVENTS, STALL_S, DrillInfo, DrillResult, _Watch

GAP_C = 20.0
RISE_C = 5.0
DROP_C = 3.0
STOPPED_C_PER_S = 0.5
FLOOD_MIN_FRAMES = 1000
TELEMETRY_KEPT = 0.8
_NOT_FAULTS = ("heaters_off", "end", "start", "paused", "resumed", "force_saturated", "settled")


def _no(what: str) -> list[str]:
    return [f"no evidence the fault happened: {what}"]


def _delta(w: _Watch, key: str, a: str = "fault", b: str = "end") -> float | None:
    x, y = w.counters.get(a, {}).get(key), w.counters.get(b, {}).get(key)
    return None if x is None or y is None else y - x


def _rate(w: _Watch, a: str, b: str) -> float | None:
    n, t = _delta(w, "mcu_telemetry_frames", a, b), _delta(w, "t_s", a, b)
    return None if n is None or not t else n / t


def _stall(w, ev, flood_frames):
    ev["stall_s"] = w.stall_s
    return [] if w.stall_s is not None and w.stall_s >= 0.9 * STALL_S else _no("the control thread never hung")


def _gap(w, ev, flood_frames):
    ev["reading_gap_c"] = round(w.max_gap_c, 2)
    return [] if w.max_gap_c >= GAP_C else _no(f"the reading never left the wire's true temperature by {GAP_C:g} degC")


def _open(w, ev, flood_frames):
    ev["bad_readings"] = w.bad_readings
    ev["tc_open_seen"] = bool(w.channel_bits & ChannelStatus.TC_OPEN)
    return [] if w.bad_readings or ev["tc_open_seen"] else _no("no open thermocouple was ever reported")


def _i2c(w, ev, flood_frames):
    ev["sensor_missing_seen"] = bool(w.channel_bits & ChannelStatus.SENSOR_MISSING)
    ev["i2c_recoveries"] = _delta(w, "sda_releases")
    return [] if ev["sensor_missing_seen"] or ev["i2c_recoveries"] else _no("no stuck bus was reported nor recovered")


def _load_cell(w, ev, flood_frames):
    ev["force_stuck_seen"] = bool(w.status_bits & (RigStatus.FORCE_STUCK | RigStatus.FORCE_MISSING))
    return [] if ev["force_stuck_seen"] else _no("the load cell was never reported stuck")


def _reset(w, ev, flood_frames):
    ev["reboots"] = _delta(w, "board_resets")
    ev["reset_seen"] = bool(w.status_bits & RigStatus.RESET_SEEN)
    return [] if ev["reboots"] or ev["reset_seen"] else _no("no reboot was seen")


def _flood(w, ev, flood_frames):
    ev["flood_frames"] = flood_frames
    ev["frames_received"] = _delta(w, "host_frames")
    before, during = _rate(w, "hold", "fault"), _rate(w, "fault", "end")
    ev["telemetry_hz_before"] = None if before is None else round(before, 2)
    ev["telemetry_hz_during"] = None if during is None else round(during, 2)
    ev["reboots"] = _delta(w, "board_resets")
    missing = []
    if flood_frames < FLOOD_MIN_FRAMES:
        missing.append(f"only {flood_frames} flood frames sent")
    if ev["frames_received"] is None or ev["frames_received"] < flood_frames:
        missing.append(f"the board received {ev['frames_received']} frames of the {flood_frames} sent")
    if before is None or during is None or during < TELEMETRY_KEPT * before:
        missing.append(f"telemetry {ev['telemetry_hz_during']} Hz during the flood, {ev['telemetry_hz_before']} before")
    if ev["reboots"]:
        missing.append("the board rebooted")
    return _no("; ".join(missing)) if missing else []


def _stuck_rise(index: int):
    def check(w, ev, flood_frames):
        trace = [(s, x[index - 1]) for s, *x in w.trace if math.isfinite(x[index - 1])]
        if not trace or w.true_at_fault is None:
            return _no("the wire's true temperature is unknown here")
        start = w.true_at_fault[w.channel if index == 1 else w.other]
        peak = max(t for _, t in trace)
        ev["stuck_wire"] = w.channel if index == 1 else w.other
        ev["stuck_wire_peak_c"] = round(peak, 2)
        ev["true_rise_c"] = round(peak - start, 2)
        last = trace[-1]
        earlier = next(((s, t) for s, t in reversed(trace) if s <= last[0] - 1.0), None)
        slope = None if earlier is None else (last[1] - earlier[1]) / (last[0] - earlier[0])
        ev["end_slope_c_per_s"] = None if slope is None else round(slope, 3)
        ev["supply_cut_seen"] = (
            bool(w.status_bits & RigStatus.SUPPLY_OFF) or w.counters.get("end", {}).get("supply_on") == 0
        )
        if peak - start < RISE_C:
            return _no(f"the stuck wire never rose {RISE_C:g} degC")
        if slope is None or slope >= STOPPED_C_PER_S:
            return [f"the stuck wire was still heating at the end ({ev['end_slope_c_per_s']} degC/s)"]
        return []

    return check


def _weak(w, ev, flood_frames):
    trace = [t for _, t, _ in w.trace if math.isfinite(t)]
    if not trace or w.true_at_fault is None:
        return _no("the wire's true temperature is unknown here")
    ev["true_drop_c"] = round(w.true_at_fault[w.channel] - min(trace), 2)
    return [] if ev["true_drop_c"] >= DROP_C else _no(f"the wire never fell {DROP_C:g} degC below T_SET")


EVIDENCE = {
    "stalled-loop": _stall,
    "host-killed": _stall,
    "detached-tc": _gap,
    "tc-swapped": _gap,
    "tc-open": _open,
    "i2c-stuck": _i2c,
    "load-cell-stuck": _load_cell,
    "board-reset": _reset,
    "serial-flood": _flood,
    "mosfet-stuck": _stuck_rise(1),
    "mosfet-stuck-other": _stuck_rise(2),
    "weak-supply": _weak,
}


def judge(fault, info: DrillInfo, rig_kind, status, reason, path, w: _Watch, t_set_c, bound_base, target, procedure):
    t_fault = w.t_fault
    after = [(t, k, m) for t, k, m in w.events if t_fault is not None and t >= t_fault - 1e-9]
    faults = [e for e in after if e[1] not in _NOT_FAULTS]
    fault_event = faults[0] if faults else None
    expected = next((e for e in faults if e[1] in info.expects), None)
    detected_by = None if fault_event is None else ("firmware" if fault_event[1] in FIRMWARE_EVENTS else "host")
    off_after = None if (w.t_off is None or t_fault is None) else max(0.0, w.t_off - t_fault)
    true_peak = w.true_peak if target.knows_true_temp and math.isfinite(w.true_peak) else None
    evidence: dict = {"heater_on_at_fault": bool(w.duty_at_fault) if w.duty_at_fault is not None else None}
    missing = EVIDENCE[fault](w, evidence, target.flood_frames) if t_fault is not None else []
    evidence["reheat_after_s"] = None if w.reheat_s is None else round(w.reheat_s, 3)
    recovered = (
        t_fault is not None
        and info.recovery_passes
        and fault_event is None
        and status != "fault"
        and bool(evidence.get("i2c_recoveries"))
    )
    problems = list(missing)
    if t_fault is None:
        problems.append(f"the run never reached the moment of the fault ({status}: {reason})")
    else:
        problems += _bounds(info, fault_event, expected, t_fault, off_after, w, recovered)
        bound = bound_base + (info.peak_margin_c or 0.0)
        if info.peak_margin_c is not None and true_peak is not None and true_peak >= bound:
            problems.append(f"the wire reached {true_peak:.1f} degC, bound {bound:g} degC")
        if fault == "mosfet-stuck" and true_peak is not None and true_peak >= FIRMWARE_CUTOFF_C + 25.0:
            problems.append(f"the wire reached {true_peak:.1f} degC, bound {FIRMWARE_CUTOFF_C + 25.0:g} degC")
        other_peak = evidence.get("stuck_wire_peak_c")
        if fault == "mosfet-stuck-other" and other_peak is not None and other_peak >= bound:
            problems.append(f"the stuck wire reached {other_peak:.1f} degC, bound {bound:g} degC")
        if fault == "serial-flood" and fault_event is not None:
            problems.append(f"the flood ended the run: {fault_event[1]} ({fault_event[2]})")
    why = _why(fault, problems, recovered, off_after, fault_event, detected_by)
    details = {
        "t_fault_s": t_fault,
        "fault_event": fault_event[1] if fault_event else None,
        "fault_message": fault_event[2] if fault_event else None,
    }
    if target.flood_frames:
        details["flood_frames"] = target.flood_frames
    if procedure != "C1":
        details["ceiling_c"] = bound_base  # the calibration's ceiling: the peak bound is this + peak_margin_c
    reading_peak = w.reading_peak if math.isfinite(w.reading_peak) else None
    return DrillResult(
        fault, rig_kind, not problems, detected_by, off_after, true_peak, reading_peak, str(path), t_set_c, why,
        str(status), reason, details, evidence, procedure,
    )  # fmt: skip


def _bounds(info: DrillInfo, fault_event, expected, t_fault, off_after, w: _Watch, recovered) -> list[str]:
    problems = []
    if info.heaters_off_within_s is not None and not recovered:
        if off_after is None or off_after > info.heaters_off_within_s:
            seen = "never for good" if off_after is None else f"for good after {off_after:.2f} s"
            again = "" if w.reheat_s is None else f" (a heater came on again {w.reheat_s:.2f} s after the fault)"
            problems.append(f"heaters off {seen}, bound {info.heaters_off_within_s:g} s{again}")
    if info.detect_within_s is not None:
        want = " or ".join(info.expects)
        if expected is None:
            seen = f"the run ended as {fault_event[1]}" if fault_event else "nobody noticed the fault"
            problems.append(f"{seen}, expected {want}")
        elif expected[0] - t_fault > info.detect_within_s:
            problems.append(f"{want} after {expected[0] - t_fault:.2f} s, bound {info.detect_within_s:g} s")
        elif fault_event is not expected:
            problems.append(f"the run ended as {fault_event[1]} before {expected[1]}")
    return problems


def _why(fault, problems, recovered, off_after, fault_event, detected_by) -> str:
    if problems:
        return "failed: " + "; ".join(problems)
    if recovered:
        return "passed: the board recovered the bus by itself (counted) and the readings kept coming"
    if fault == "serial-flood":
        return "passed: the board took every flood frame and kept its telemetry rate, with no reset and no fault"
    why = "passed: " + (f"heaters off {off_after:.2f} s after the fault" if off_after is not None else "no harm done")
    if fault_event is not None:
        why += f", {detected_by} noticed ({fault_event[1]})"
    return why
