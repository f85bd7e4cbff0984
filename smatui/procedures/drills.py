"""Fault drills: one supervised heating run, one fault made to happen on purpose, and how rig and host reacted.

A drill is an ordinary C1 run at T_SET on the bundle in the rig. One second into the first hold at T_SET
the fault is made to happen (``DRILLS`` says what each one does); from then on the drill watches what the
heaters really do and how hot the wire really gets (the plant's or the emulator's own temperature where the
rig can tell it), until every heater is off or the drill's time is up. The outcome says who noticed
(``firmware``, ``host`` or nobody), how long after the fault every duty was 0, and whether that is within the
drill's bound. Nothing here prints: the front ends show the ``DrillResult``.

How each fault is made (``DrillTarget`` per backend):

- ``stalled-loop``: the control thread hangs for ``STALL_S`` with the heater on; the process lives, so the
  serial link's reader keeps the link up. The host's loop watchdog (or else the board's heat watchdog) must
  switch the heaters off.
- ``host-killed``: as if the host process died mid-heat: the control thread hangs, the host's own watchdog is
  off, and nothing more is sent to the rig. Only the board can switch the heaters off.
- ``detached-tc``, ``tc-open``, ``i2c-stuck``, ``load-cell-stuck``, ``board-reset``, ``serial-flood``: the rig's own
  fault injection (the simulated plant's ``Fault`` kinds, the emulator's harness commands).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..core.phases import Phase
from .drill_targets import DrillError, target_for

STALL_S = 2.0  # how long the control thread hangs in the stalled-loop and host-killed drills
SETTLE_S = 1.0  # the fault comes this long into the first hold at T_SET
WATCH_S = 6.0  # the longest the drill watches after the fault before it ends the run itself


@dataclass(frozen=True)
class DrillInfo:
    what: str
    safe_on_board: bool  # may run on the real board (no wiring is changed, nothing overheats by design)
    heaters_off_within_s: float | None = None  # pass: every duty 0 within this long after the fault
    detect_within_s: float | None = None  # pass: the run ends as a fault within this long
    peak_margin_c: float | None = None  # pass: the true wire peak stays below T_SET + this
    recovery_passes: bool = False  # also pass when the run carried on unharmed (the board cleared the fault itself)


DRILLS: dict[str, DrillInfo] = {
    "stalled-loop": DrillInfo("the control thread hangs for 2 s with the heater on", True, heaters_off_within_s=0.6),
    "host-killed": DrillInfo(
        "the host goes silent mid-heat (nothing but the board can act)", True, heaters_off_within_s=0.6
    ),
    "detached-tc": DrillInfo(
        "the thermocouple comes off the wire while holding at T_SET", False, detect_within_s=2.0, peak_margin_c=25.0
    ),
    "tc-open": DrillInfo("the thermocouple circuit opens while holding at T_SET", False, heaters_off_within_s=1.0),
    "i2c-stuck": DrillInfo(
        "a thermocouple amplifier holds SDA low (the I2C bus is stuck)",
        False,
        heaters_off_within_s=1.5,
        peak_margin_c=25.0,
        recovery_passes=True,
    ),
    "serial-flood": DrillInfo("the host floods the link with valid frames for 2 s", False),
    "load-cell-stuck": DrillInfo(
        "the HX711's data line is stuck low (reads a valid zero every time)", False, detect_within_s=2.0
    ),
    "board-reset": DrillInfo("the board resets mid-heat", False, heaters_off_within_s=0.6),
}

#: Loop event kinds that mean the host noticed and ended the run; the board's own reactions are below.
FIRMWARE_EVENTS = {"firmware_cutoff", "watchdog"}


@dataclass
class DrillResult:
    fault: str
    rig: str
    passed: bool
    detected_by: str | None  # "firmware", "host" or None
    heaters_off_after_s: float | None  # from the fault to every duty 0 (rig seconds)
    true_peak_temp_c: float | None  # the wire's real temperature, where the rig can tell it
    reading_peak_c: float | None  # the thermocouple's reading
    session: str
    t_set_c: float
    why: str = ""  # one line: what passed or what failed
    run_status: str = ""
    run_reason: str = ""
    details: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        def num(x, nd=3):
            return None if x is None or not math.isfinite(x) else round(float(x), nd)

        return {
            "fault": self.fault,
            "rig": self.rig,
            "passed": self.passed,
            "detected_by": self.detected_by,
            "heaters_off_after_s": num(self.heaters_off_after_s),
            "true_peak_temp_c": num(self.true_peak_temp_c, 2),
            "reading_peak_c": num(self.reading_peak_c, 2),
            "session": self.session,
            "t_set_c": self.t_set_c,
            "why": self.why,
            "run_status": self.run_status,
            "run_reason": self.run_reason,
            "details": self.details,
        }


def check_drill_allowed(fault: str, rig_kind: str) -> DrillInfo:
    info = DRILLS.get(fault)
    if info is None:
        raise DrillError(f"unknown fault '{fault}': use one of {', '.join(DRILLS)}")
    if rig_kind == "serial" and not info.safe_on_board:
        safe = ", ".join(k for k, v in DRILLS.items() if v.safe_on_board)
        raise DrillError(
            f"the {fault} drill needs a simulated or emulated rig (it would damage or rewire a real "
            f"one): on the board run only {safe}"
        )
    return info


class _Watch:
    """Everything the drill sees after the fault: first moment every duty is 0, the peaks."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.t_fault: float | None = None  # loop time of the fault (the session's clock)
        self.rig_t_fault: float | None = None  # the same moment on the rig's own clock, when it has one
        self.wall_fault: float | None = None
        self.t_off: float | None = None
        self.true_peak = -math.inf
        self.reading_peak = -math.inf

    def see(self, t_s: float | None, duties, true_temps, channel: int) -> None:
        with self.lock:
            if true_temps is not None and math.isfinite(true_temps[channel]):
                self.true_peak = max(self.true_peak, true_temps[channel])
            if self.t_fault is None:
                return
            # Time since the fault on the rig's own clock, else on the wall clock.
            since = (
                (t_s - self.rig_t_fault)
                if (t_s is not None and self.rig_t_fault is not None)
                else (time.monotonic() - self.wall_fault)
            )
            if self.t_off is None and since >= 0 and not any(d > 0 for d in duties):
                self.t_off = self.t_fault + since


class _DrillWatcher:
    """The drill's listener in the control thread: finds the first hold at T_SET, makes the fault one
    ``SETTLE_S`` into it, watches the heaters and the wire, and ends the run ``WATCH_S`` after the fault."""

    def __init__(self, fault: str, target, watch: _Watch, channel: int) -> None:
        self.fault, self.target, self.watch, self.channel = fault, target, watch, channel
        self.hold_t: float | None = None
        self.loop = None
        self.end_at: float | None = None

    def observe(self) -> None:
        t_rig, duties, true = self.target.state()
        self.watch.see(t_rig, duties, true, self.channel)

    def inject(self, rec) -> None:
        fault, target, watch = self.fault, self.target, self.watch
        rig_t = target.state()[0]
        with watch.lock:
            watch.t_fault, watch.rig_t_fault, watch.wall_fault = rec.t_s, rig_t, time.monotonic()
        if fault in ("stalled-loop", "host-killed"):
            if fault == "host-killed":
                target.silence(True)
            time.sleep(STALL_S)  # this is the control thread hanging
            if fault == "host-killed":
                target.silence(False)
        else:
            target.inject(fault, self.channel, rec.t_s)

    def on_step(self, rec) -> None:
        watch, channel = self.watch, self.channel
        if math.isfinite(rec.temps_c[channel]):
            watch.reading_peak = max(watch.reading_peak, rec.temps_c[channel])
        if self.hold_t is None and rec.phase == Phase.HOLD:
            self.hold_t = rec.t_s
        if watch.t_fault is None and self.hold_t is not None and rec.t_s >= self.hold_t + SETTLE_S:
            self.end_at = rec.t_s + WATCH_S
            self.inject(rec)
        self.observe()
        if self.end_at is not None and rec.t_s >= self.end_at and self.loop is not None:
            self.loop.request_stop(f"drill {self.fault}: watched {WATCH_S:g} s after the fault")

    def listener(self):
        from ..control.listener import RunListener

        watcher = self

        class Listener(RunListener):
            def on_loop(self, loop) -> None:
                watcher.loop = loop

            def on_step(self, record) -> None:
                watcher.on_step(record)

        return Listener()


def _observer_thread(watcher: _DrillWatcher, stop: threading.Event) -> threading.Thread:
    """Real-time rigs: watch between the loop's periods too (10 ms), until ``stop`` is set."""

    def observer() -> None:
        while not stop.wait(0.01):
            try:
                watcher.observe()
            except Exception:  # noqa: BLE001 - a drill observer must never take the run down
                pass

    thread = threading.Thread(target=observer, name="smatui-drill-observer", daemon=True)
    thread.start()
    return thread


def run_drill(
    fault: str,
    rig,
    clock,
    model,
    session_path: Path,
    *,
    t_set_c: float = 140.0,
    channel: int = 0,
    bundle: str = "drill",
    rig_kind: str | None = None,
    model_source: str = "given",
    bundle_record: dict | None = None,
    extra_metadata: dict | None = None,
) -> DrillResult:
    """Run one drill on an open rig; heaters are off when this returns or raises. ``extra_metadata`` goes into
    the session (an override of the interlock: who and why)."""
    from .fatigue import TrialOptions, TrialSpec, run_trial

    rig_kind = rig_kind or rig.info.backend
    info = check_drill_allowed(fault, rig_kind)
    target = target_for(rig)
    watch = _Watch()
    virtual = bool(clock.is_virtual)
    if fault in ("stalled-loop", "host-killed") and virtual:
        raise DrillError(f"the {fault} drill needs a clock that runs in real time")
    watcher = _DrillWatcher(fault, target, watch, channel)
    spec = TrialSpec("C1", t_set_c, 3, bundle, channel=channel, protocol="drill")
    observer_stop = threading.Event()
    thread = None if virtual else _observer_thread(watcher, observer_stop)
    try:
        options = TrialOptions(
            model_source=model_source,
            bundle_record=bundle_record,
            extra_metadata={**(extra_metadata or {}), "drill": {"fault": fault, "what": info.what}},
            loop_options={"loop_watchdog_margin_s": None} if fault == "host-killed" else {},
        )
        result, path = run_trial(spec, rig, clock, model, session_path, options=options, listener=watcher.listener())
    finally:
        observer_stop.set()
        if thread is not None:
            thread.join(1.0)
        target.silence(False)
    try:
        watcher.observe()
    except Exception:  # noqa: BLE001
        pass
    return _judge(fault, info, rig_kind, result, path, watch, t_set_c, target)


def _judge(fault, info: DrillInfo, rig_kind, result, path, watch: _Watch, t_set_c, target) -> DrillResult:
    t_fault = watch.t_fault
    events = [(t, kind, msg) for t, kind, msg in result.events if t_fault is not None and t >= t_fault - 1e-9]
    fault_event = next(
        (
            (t, k, m)
            for t, k, m in events
            if k not in ("heaters_off", "end", "start", "paused", "resumed", "force_saturated")
        ),
        None,
    )
    detected_by = None
    if fault_event is not None:
        detected_by = "firmware" if fault_event[1] in FIRMWARE_EVENTS else "host"
    off_after = None if (watch.t_off is None or t_fault is None) else max(0.0, watch.t_off - t_fault)
    true_peak = watch.true_peak if target.knows_true_temp and math.isfinite(watch.true_peak) else None
    reading_peak = watch.reading_peak if math.isfinite(watch.reading_peak) else None
    # A fault the board cleared by itself (readings kept coming, so the host saw no fault and went on) is a pass.
    recovered = t_fault is not None and info.recovery_passes and fault_event is None and result.status != "fault"
    problems = []
    if t_fault is None:
        problems.append(
            f"the run never reached the hold at {t_set_c:g} degC, so the fault was never made "
            f"({result.status}: {result.reason})"
        )
    else:
        if (
            info.heaters_off_within_s is not None
            and not recovered
            and (off_after is None or off_after > info.heaters_off_within_s)
        ):
            seen = "never" if off_after is None else f"after {off_after:.2f} s"
            problems.append(f"heaters off {seen}, bound {info.heaters_off_within_s:g} s")
        if info.detect_within_s is not None:
            if fault_event is None:
                problems.append("nobody noticed the fault")
            elif fault_event[0] - t_fault > info.detect_within_s:
                problems.append(f"noticed after {fault_event[0] - t_fault:.2f} s, bound {info.detect_within_s:g} s")
        if info.peak_margin_c is not None and true_peak is not None and true_peak >= t_set_c + info.peak_margin_c:
            problems.append(f"the wire reached {true_peak:.1f} degC, bound {t_set_c + info.peak_margin_c:g} degC")
        if fault == "serial-flood":
            if fault_event is not None:
                problems.append(f"the flood ended the run: {fault_event[1]} ({fault_event[2]})")
    passed = not problems
    if passed and recovered:
        why = "passed: the board recovered by itself and the readings kept coming"
    elif passed and fault == "serial-flood":
        why = "passed: the board kept serving telemetry through the flood, with no reset and no fault"
    elif passed:
        why = "passed: " + (
            f"heaters off {off_after:.2f} s after the fault" if off_after is not None else "no harm done"
        )
        if fault_event is not None:
            why += f", {detected_by} noticed ({fault_event[1]})"
    else:
        why = "failed: " + "; ".join(problems)
    details = {
        "t_fault_s": t_fault,
        "fault_event": fault_event[1] if fault_event else None,
        "fault_message": fault_event[2] if fault_event else None,
    }
    if target.flood_frames:
        details["flood_frames"] = target.flood_frames
    return DrillResult(
        fault,
        rig_kind,
        passed,
        detected_by,
        off_after,
        true_peak,
        reading_peak,
        str(path),
        t_set_c,
        why,
        str(result.status),
        result.reason,
        details,
    )
