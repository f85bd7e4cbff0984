"""Fault drills: one supervised heating run, one fault made to happen on purpose, and how rig and host reacted.

A drill is an ordinary C1 run at T_SET on the bundle in the rig (``detached-tc`` can run a calibration instead:
``procedure="calibration"``, the fault at the first reading halfway from the room to the calibration's ceiling).
One second into the first hold at T_SET the fault is made to happen (``DRILLS`` says what each one does); from
then on the drill watches what the heaters really do and how hot the wires really get (the plant's or the
emulator's own temperatures where the rig can tell them), the readings, status bits and the rig's counters, for
``watch_s`` or until the run ends (then a little longer). The outcome says who noticed (``firmware``, ``host`` or
nobody), when every duty went 0 for good, whether that is within the drill's bound, and the ``evidence`` that
the fault really happened: without it no drill passes (procedures/drill_evidence.py). Nothing here prints: the
front ends show the ``DrillResult``.

How each fault is made (``DrillTarget`` per backend):

- ``stalled-loop``: the control thread hangs for ``STALL_S`` with the heater on; the process lives, so the
  serial link's reader keeps the link up. The host's loop watchdog (or else the board's heat watchdog) must
  switch the heaters off.
- ``host-killed``: as if the host process died mid-heat: the control thread hangs, the host's own watchdog is
  off, and nothing more is sent to the rig. Only the board can switch the heaters off.
- ``detached-tc``, ``tc-open``, ``i2c-stuck``, ``load-cell-stuck``, ``board-reset``, ``serial-flood``, ``mosfet-stuck``
  (the run's wire), ``mosfet-stuck-other`` (the next wire), ``weak-supply``, ``tc-swapped`` (the run's thermocouple
  and the next wire's): the rig's own fault injection (the simulated plant's ``Fault`` kinds, the emulator's
  harness commands).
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
POST_RUN_WATCH_S = 1.0  # after a run ended early the drill still watches the heaters this long (within WATCH_S)
PROCEDURES = ("C1", "calibration")  # what the drill runs: a C1 run at T_SET, or a calibration (random PWM)

_SENSOR = ("sensor_fault", "firmware_cutoff", "stale_data")
_UNCOMMANDED = ("uncommanded_heat", "firmware_cutoff")


@dataclass(frozen=True)
class DrillInfo:
    what: str
    safe_on_board: bool  # may run on the real board (no wiring is changed, nothing overheats by design)
    heaters_off_within_s: float | None = None  # pass: every duty 0 within this long after the fault, and kept 0
    detect_within_s: float | None = None  # pass: the run ends as one of ``expects`` within this long
    peak_margin_c: float | None = None  # pass: the true wire peak stays below T_SET (or the ceiling) + this
    recovery_passes: bool = False  # also pass when the run carried on unharmed (the board cleared the fault itself)
    expects: tuple[str, ...] = ()  # the fault kinds that mean the fault was noticed for what it is
    procedures: tuple[str, ...] = ("C1",)  # which procedures the drill can run in
    watch_after_run: bool = False  # watch the wire for the whole watch even after the run ended (heat the host
    # cannot switch off); else ``POST_RUN_WATCH_S`` more


DRILLS: dict[str, DrillInfo] = {
    "stalled-loop": DrillInfo(
        "the control thread hangs for 2 s with the heater on",
        True,
        heaters_off_within_s=0.6,
        expects=("loop_stalled", "watchdog", "firmware_cutoff"),
    ),
    "host-killed": DrillInfo(
        "the host goes silent mid-heat (nothing but the board can act)",
        True,
        heaters_off_within_s=0.6,
        expects=("watchdog", "firmware_cutoff"),
    ),
    "detached-tc": DrillInfo(
        "the thermocouple comes off the wire while holding at T_SET",
        False,
        detect_within_s=2.0,
        peak_margin_c=25.0,
        expects=("tc_detached",),
        procedures=PROCEDURES,
    ),
    "tc-open": DrillInfo(
        "the thermocouple circuit opens while holding at T_SET", False, heaters_off_within_s=1.0, expects=_SENSOR
    ),
    "i2c-stuck": DrillInfo(
        "a thermocouple amplifier holds SDA low (the I2C bus is stuck)",
        False,
        heaters_off_within_s=1.5,
        peak_margin_c=25.0,
        recovery_passes=True,
        expects=_SENSOR,
    ),
    "serial-flood": DrillInfo("the host floods the link with valid frames for 2 s", False),
    "load-cell-stuck": DrillInfo(
        "the HX711's data line is stuck low (reads a valid zero every time)",
        False,
        detect_within_s=2.0,
        expects=("force_fault",),
    ),
    "board-reset": DrillInfo(
        "the board resets mid-heat", False, heaters_off_within_s=0.6, expects=("lost_link", "watchdog")
    ),
    # Stuck while its own wire heats: the host sees the over-temperature first (T_SET + 15 within a fraction of a
    # second at full power), but only the board's supply switch can stop the heat, and its cut-off acts at
    # FIRMWARE_CUTOFF_C: the bound is that + 25 degC, not T_SET + 25 (judged in drill_evidence.judge).
    "mosfet-stuck": DrillInfo(
        "the run's heater MOSFET conducts whatever its duty (stuck on)",
        False,
        detect_within_s=2.0,
        expects=(*_UNCOMMANDED, "overtemp"),
        watch_after_run=True,
    ),
    "mosfet-stuck-other": DrillInfo(
        "another wire's heater MOSFET conducts whatever its duty (stuck on)",
        False,
        detect_within_s=2.0,
        peak_margin_c=25.0,
        expects=_UNCOMMANDED,
        watch_after_run=True,
    ),
    "weak-supply": DrillInfo(
        "the heater supply sags to 30 % of its strength while holding at T_SET",
        False,
        detect_within_s=5.0,
        expects=("weak_heating",),
    ),
    "tc-swapped": DrillInfo(
        "the run's thermocouple and the next wire's sit on each other's wires",
        False,
        detect_within_s=3.0,
        peak_margin_c=25.0,
        expects=("tc_swapped",),
    ),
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
    evidence: dict = field(default_factory=dict)  # what shows the fault really happened (drill_evidence.py)
    procedure: str = "C1"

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
            "evidence": self.evidence,
            "procedure": self.procedure,
        }


def check_drill_allowed(fault: str, rig_kind: str, procedure: str = "C1") -> DrillInfo:
    info = DRILLS.get(fault)
    if info is None:
        raise DrillError(f"unknown fault '{fault}': use one of {', '.join(DRILLS)}")
    if rig_kind == "serial" and not info.safe_on_board:
        safe = ", ".join(k for k, v in DRILLS.items() if v.safe_on_board)
        raise DrillError(
            f"the {fault} drill needs a simulated or emulated rig (it would damage or rewire a real "
            f"one): on the board run only {safe}"
        )
    if procedure not in info.procedures:
        raise DrillError(f"the {fault} drill runs in {' or '.join(info.procedures)}, not in {procedure}")
    return info


class _Watch:
    """Everything the drill sees: from the fault on, the heaters' real duties and the wires' real temperatures
    (each moment), the readings and status bits (each period), the rig's counters, and the loop's events."""

    def __init__(self, channel: int, other: int) -> None:
        self.lock = threading.Lock()
        self.channel, self.other = channel, other
        self.t_fault: float | None = None  # loop time of the fault (the session's clock)
        self.rig_t_fault: float | None = None  # the same moment on the rig's own clock, when it has one
        self.wall_fault: float | None = None
        self.t_off: float | None = None  # loop time every duty went 0 after the fault, for good (None: a heater on)
        self.reheat_s: float | None = None  # the last time a heater came on again after an all-off, since the fault
        self.true_peak = -math.inf
        self.reading_peak = -math.inf
        self.true_at_fault: tuple[float, ...] | None = None
        self.duty_at_fault: float | None = None
        self.trace: list[tuple[float, float, float]] = []  # after the fault: (s since, true temp, other's)
        self.max_gap_c = 0.0  # after the fault: the largest |true - reading| of the run's wire
        self.channel_bits = 0  # after the fault: every channel status bit seen (any wire)
        self.status_bits = 0
        self.bad_readings = 0  # after the fault: readings of the run's wire that were no number
        self.counters: dict[str, dict] = {}  # the rig's counters at "hold" (a settle before the fault), "fault", "end"
        self.stall_s: float | None = None  # how long the control thread really hung (stall drills)
        self.events: list[tuple[float, str, str]] = []

    def since(self, t_s: float | None) -> float | None:
        if self.t_fault is None:
            return None
        if t_s is not None and self.rig_t_fault is not None:
            return t_s - self.rig_t_fault
        return time.monotonic() - self.wall_fault  # type: ignore[operator]

    def see(self, t_s: float | None, duties, true_temps) -> None:
        ch = self.channel
        with self.lock:
            if true_temps is not None and math.isfinite(true_temps[ch]):
                self.true_peak = max(self.true_peak, true_temps[ch])
            since = self.since(t_s)
            if since is None or since < 0:
                return
            if true_temps is not None:
                self.trace.append((since, true_temps[ch], true_temps[self.other]))
            # t_off is where the heaters' last all-off stretch began: a heater on again starts the count anew.
            if any(d > 0 for d in duties):
                if self.t_off is not None:
                    self.reheat_s = since
                self.t_off = None
            elif self.t_off is None:
                self.t_off = self.t_fault + since  # type: ignore[operator]

    def see_step(self, rec) -> None:
        ch = self.channel
        reading = rec.temps_c[ch]
        with self.lock:
            if math.isfinite(reading):
                self.reading_peak = max(self.reading_peak, reading)
            if self.t_fault is None:
                return
            for bits in rec.channel_status:
                self.channel_bits |= int(bits)
            self.status_bits |= int(rec.status)
            if not math.isfinite(reading):
                self.bad_readings += 1
            elif self.trace:
                self.max_gap_c = max(self.max_gap_c, abs(self.trace[-1][1] - reading))


class _DrillWatcher:
    """The drill's listener in the control thread: finds the moment of the fault (``SETTLE_S`` into the first hold
    at T_SET; in a calibration, the first reading halfway from the room to the ceiling), makes the fault, watches
    the heaters and the wire, and ends the run ``watch_s`` after the fault."""

    def __init__(self, fault: str, target, watch: _Watch, ceiling_c: float | None, watch_s: float) -> None:
        self.fault, self.target, self.watch, self.channel = fault, target, watch, watch.channel
        self.ceiling_c, self.watch_s = ceiling_c, watch_s
        self.room_c: float | None = None
        self.hold_t: float | None = None
        self.loop = None
        self.end_at: float | None = None

    def observe(self) -> None:
        t_rig, duties, true = self.target.state()
        self.watch.see(t_rig, duties, true)

    def inject(self, rec) -> None:
        target, watch = self.target, self.watch
        watch.counters["fault"] = target.counters()
        rig_t, duties, true = target.state()
        with watch.lock:
            watch.t_fault, watch.rig_t_fault, watch.wall_fault = rec.t_s, rig_t, time.monotonic()
            watch.true_at_fault, watch.duty_at_fault = true, duties[self.channel]
        self.make_fault(rec)

    def make_fault(self, rec) -> None:
        """The fault itself (the no-op drill tests replace this and require the drill to fail)."""
        fault, target = self.fault, self.target
        if fault in ("stalled-loop", "host-killed"):
            t0 = time.monotonic()
            if fault == "host-killed":
                target.silence(True)
            time.sleep(STALL_S)  # this is the control thread hanging
            if fault == "host-killed":
                target.silence(False)
            self.watch.stall_s = time.monotonic() - t0
        else:
            target.inject(fault, self.channel, rec.t_s)

    def due(self, rec) -> bool:
        if self.watch.t_fault is not None:
            return False
        if self.ceiling_c is not None:  # a calibration: halfway from the room (its first reading) up to its ceiling
            reading = rec.temps_c[self.channel]
            if self.room_c is None and math.isfinite(reading) and not rec.channel_status[self.channel]:
                self.room_c = reading
            return self.room_c is not None and reading >= self.room_c + 0.5 * (self.ceiling_c - self.room_c)
        if self.hold_t is None and rec.phase == Phase.HOLD:
            self.hold_t = rec.t_s
            self.watch.counters["hold"] = self.target.counters()
        return self.hold_t is not None and rec.t_s >= self.hold_t + SETTLE_S

    def on_step(self, rec) -> None:
        if self.due(rec):
            self.end_at = rec.t_s + self.watch_s
            self.inject(rec)
        self.observe()
        self.watch.see_step(rec)
        if self.end_at is not None and rec.t_s >= self.end_at and self.loop is not None:
            self.loop.request_stop(f"drill {self.fault}: watched {self.watch_s:g} s after the fault")

    def after_run(self, clock, to_the_end: bool) -> None:
        """Go on watching the heaters after a run that ended early (``POST_RUN_WATCH_S`` more, or ``to_the_end`` of
        the watch): a host that heats again after its fault, or a wire that goes on heating, must not pass."""
        end = clock.now() + (self.watch_s if to_the_end else POST_RUN_WATCH_S)
        while self.watch.t_fault is not None:
            self.observe()
            since = self.watch.since(self.target.state()[0])
            if since is None or since >= self.watch_s or clock.now() >= end:
                break
            clock.sleep_until(clock.now() + 0.05)
        # The rig's counters at the end of the watch, not of the run: the board may act just after the host ended
        # the run (its uncommanded-heat bound is 1 degC above the host's), and that is what the evidence is about.
        self.watch.counters["end"] = self.target.counters()

    def listener(self):
        from ..control.listener import RunListener

        watcher = self

        class Listener(RunListener):
            def on_loop(self, loop) -> None:
                watcher.loop = loop

            def on_step(self, record) -> None:
                watcher.on_step(record)

            def on_event(self, t_s, kind, text, fault=None) -> None:
                watcher.watch.events.append((t_s, kind, text))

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
    procedure: str = "C1",
    watch_s: float = WATCH_S,
    extra_metadata: dict | None = None,
) -> DrillResult:
    """Run one drill on an open rig; heaters are off when this returns or raises. ``extra_metadata`` goes into
    the session (an override of the interlock: who and why)."""
    from .drill_evidence import judge
    from .drill_targets import other_channel

    rig_kind = rig_kind or rig.info.backend
    info = check_drill_allowed(fault, rig_kind, procedure)
    target = target_for(rig)
    watch = _Watch(channel, other_channel(channel, rig.info.n_channels))
    virtual = bool(clock.is_virtual)
    if fault in ("stalled-loop", "host-killed") and virtual:
        raise DrillError(f"the {fault} drill needs a clock that runs in real time")
    ceiling = None
    if procedure == "calibration":
        from ..control.generators import RandomPWMParams

        ceiling = RandomPWMParams().temp_limit_c
    watcher = _DrillWatcher(fault, target, watch, ceiling, watch_s)
    observer_stop = threading.Event()
    thread = None if virtual else _observer_thread(watcher, observer_stop)
    try:
        status, reason, path = _run_procedure(
            procedure,
            fault,
            info,
            rig,
            clock,
            model,
            session_path,
            watcher,
            t_set_c,
            bundle,
            model_source,
            bundle_record,
            extra_metadata,
        )
        watcher.after_run(clock, info.watch_after_run)
    finally:
        observer_stop.set()
        if thread is not None:
            thread.join(1.0)
        target.silence(False)
    bound_base = t_set_c if ceiling is None else ceiling
    return judge(fault, info, rig_kind, status, reason, path, watch, t_set_c, bound_base, target, procedure)


def _run_procedure(
    procedure,
    fault,
    info,
    rig,
    clock,
    model,
    session_path,
    watcher,
    t_set_c,
    bundle,
    model_source,
    bundle_record,
    extra_metadata=None,
):
    """The drill's run: a C1 run at T_SET, or a calibration; (status, reason, session path)."""
    meta = {**(extra_metadata or {}), "drill": {"fault": fault, "what": info.what, "procedure": procedure}}
    if procedure == "calibration":
        from ..control.generators import RandomPWMParams
        from .calibration import run_calibration

        params = RandomPWMParams(duration_s=CALIBRATION_MAX_S)
        _, status, path = run_calibration(
            rig,
            clock,
            session_path,
            channel=watcher.channel,
            params=params,
            bundle=bundle,
            listener=watcher.listener(),
            extra_metadata=meta,
        )
        reason = next((m for _, k, m in watcher.watch.events if k not in ("heaters_off", "end", "start")), "")
        return status, reason, path
    from .fatigue import TrialOptions, TrialSpec, run_trial

    spec = TrialSpec("C1", t_set_c, 3, bundle, channel=watcher.channel, protocol="drill")
    options = TrialOptions(
        model_source=model_source,
        bundle_record=bundle_record,
        extra_metadata=meta,
        loop_options={"loop_watchdog_margin_s": None} if fault == "host-killed" else {},
    )
    result, path = run_trial(spec, rig, clock, model, session_path, options=options, listener=watcher.listener())
    return result.status, result.reason, path


CALIBRATION_MAX_S = 120.0  # a calibration drill's run ends here at the latest (the fault comes long before)
