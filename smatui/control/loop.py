"""The supervised control loop: one period at a time, read -> generator -> supervisor -> duty -> record.

The TUI and the CLI drive the same object. It keeps absolute deadlines on its clock (no drift; lateness
is recorded per sample), protects the wire on the host side (temperature far above T_SET, sensor fault,
stuck reading, lost link: the run ends as a fault; each rule is a small check of control/fault_rules.py,
applied in a fixed order), and on every way out (completion, abort, exception, signal) turns every heater
off in ``finally`` before the session is closed.
"""

from __future__ import annotations

import gc
import math
from dataclasses import asdict, dataclass

from mypy_extensions import mypyc_attr

from ..core.clock import Clock, HasSpeed
from ..core.faults import FaultRecord
from ..core.limits import DEFAULT_HARD_LIMIT_C, FIRMWARE_CUTOFF_C
from ..core.phases import Phase
from ..core.status import RunStatus
from ..core.windows import paper_window
from ..rig.base import LinkLost, Rig, RigError, Sample
from ..rig.capabilities import applied_duties
from ..store.session import SessionWriteError, SessionWriter
from .fault_rules import FaultRule, LoopStalled, PeriodFacts, check_channel_count, generator_timeout, period_rules
from .generators import GeneratorStep, InputGenerator
from .heat_rise import WEAK_GAIN, weak_heating_text
from .listener import RunListener
from .loop_watchdog import DEFAULT_MARGIN_S, LoopWatchdog
from .plausibility import CycleModelError, ResponseCheck, ResponseMonitor
from .realtime import prepare_process, raise_thread_priority, restore_thread_priority
from .records import CycleSummary, RunResult, StepRecord
from .supervisor import Supervisor


@dataclass(frozen=True)
class LoopConfig:
    channel: int = 0
    period_s: float = 0.2
    t_set_c: float | None = None  # None for calibration (no supervisor)
    overtemp_margin_c: float = 15.0  # fault when the wire reads this far above T_SET
    hard_limit_c: float = DEFAULT_HARD_LIMIT_C  # fault above this whatever T_SET is
    stuck_after_s: float = 10.0  # heating with a reading that never changes for this long is a sensor fault
    force_saturated_after_s: float = 1.0
    force_required: bool = True  # a run that measures force faults when the load cell gives none for a while
    force_lost_after_s: float = 1.0  # HX711 stuck or missing for this long (a 10 Hz module settles in 0.4 s)
    stale_after_s: float = 1.0
    realtime: bool = True  # on a real clock: GC frozen, SCHED_FIFO where allowed (see control/realtime.py)
    # A thread switches every heater off when a period is late by more than this (wall seconds; real clocks only).
    loop_watchdog_margin_s: float | None = DEFAULT_MARGIN_S
    check_response: bool = True  # fault when the reading does not respond to the heat (see control/plausibility.py)
    # Without a response monitor (no model, as in calibration): heat in must raise the reading (control/heat_rise.py).
    check_rise: bool = True
    # A cycle whose hold's highest reading stays this far below T_SET is flagged (CycleSummary.hold_below_set).
    hold_reach_c: float = 2.0
    # A cycle whose readings show less than this share of the model's heating warns ``weak_heating`` (once a run),
    # and a setpoint never reached is reported as weak heating (control/heat_rise.py).
    weak_gain: float = WEAK_GAIN
    free_run_rmse_c: float | None = None  # the model's measured free-run error, which sets the response bound
    keep_lateness: bool = False  # keep every period's lateness in RunResult (benchmarks)


class _CycleBuffer:
    """Samples of the current cycle, for its summary (bounded: one cycle at a time).

    One (t, temp, force, phase) row per period, split into columns once at the cycle's end: one append per
    period instead of four.
    """

    def __init__(self) -> None:
        self.rows: list[tuple[float, float, float, int]] = []
        self.limited = 0

    def add(self, t: float, temp: float, force: float, phase: int, limited: bool) -> None:
        self.rows.append((t, temp, force, phase))
        self.limited += limited

    def columns(self) -> tuple[list[float], list[float], list[float], list[int]]:
        """(t, temp, force, phase) of the cycle so far."""
        if not self.rows:
            return [], [], [], []
        t, temp, force, phase = (list(col) for col in zip(*self.rows))
        return t, temp, force, phase


# Compiled with the hot path (smatui/core/hot_path.py), and still open to subclasses.
@mypyc_attr(allow_interpreted_subclasses=True)
class ControlLoop:
    def __init__(
        self,
        rig: Rig,
        clock: Clock,
        generator: InputGenerator,
        supervisor: Supervisor | None,
        config: LoopConfig = LoopConfig(),
        writer=None,
        listener: RunListener | None = None,
    ) -> None:
        self.rig = rig
        self.clock = clock
        self.generator = generator
        self.supervisor = supervisor
        self.config = config
        self.writer = writer
        self.listener = listener if listener is not None else RunListener()
        self.n_channels = rig.info.n_channels
        if not 0 <= config.channel < self.n_channels:
            raise RigError(f"channel {config.channel} does not exist: this rig has channels 0-{self.n_channels - 1}")
        limit = config.hard_limit_c
        if not (math.isfinite(limit) and limit <= FIRMWARE_CUTOFF_C):
            # NaN would switch the guard off (every comparison is False); above the cut-off it guards nothing.
            raise RigError(
                f"hard limit {limit} degC is not a temperature up to the firmware cut-off ({FIRMWARE_CUTOFF_C:g} degC)"
            )
        if config.t_set_c is not None:
            limit = min(limit, config.t_set_c + config.overtemp_margin_c)
        self.overtemp_limit_c = limit
        # Read every period: kept as plain attributes (a frozen dataclass' field is a slower lookup chain).
        self._ch = config.channel
        self._period_s = config.period_s
        self._keep_lateness = config.keep_lateness
        # Requests from other threads (or a signal handler) are plain flags, read once a period: setting an
        # attribute is atomic, and nobody waits on them (an Event's is_set() is a call every period).
        self._stop_requested = False
        self._stop_reason = "aborted by operator"
        self._pause_requested = False
        self._paused = False
        self._hold_requested = False  # the operator's heat-off key: heaters off at once, the run waits
        self._held = False
        self._result = RunResult(RunStatus.RUNNING, "", 0, 0, -math.inf)
        self._cycle_buf = _CycleBuffer()
        self._cycle_start_t = 0.0
        self._t0 = 0.0
        self._k = 0
        self._cycle = 1
        self._last_u = 0.0
        model = supervisor.model if supervisor is not None else None
        self._response = (
            ResponseMonitor(model, ResponseCheck.for_model(model, config.free_run_rmse_c))
            if model is not None and config.check_response
            else None
        )
        self._model_error = CycleModelError(model) if model is not None else None
        self._weak_warned = False
        self._watchdog: LoopWatchdog | None = None
        # The fault rules (control/fault_rules.py), applied in this order every period; run() adds the stall rule.
        self._facts = PeriodFacts(config.channel, config.period_s)
        self._rules: list[FaultRule] = period_rules(
            stale_after_s=config.stale_after_s,
            response=self._response,
            overtemp_limit_c=self.overtemp_limit_c,
            stuck_after_s=config.stuck_after_s,
            force_saturated_after_s=config.force_saturated_after_s,
            warn=self._event,
            force_lost_after_s=config.force_lost_after_s if config.force_required else None,
            n_wires=self.n_channels,
            channel=config.channel,
            rise_period_s=config.period_s if self._response is None and config.check_rise else None,
        )
        # A session writer's row buffer takes each period's row directly (a compiled call, see store/rows.py);
        # any other writer gets append_sample.
        self._sample_rows = writer.sample_rows if isinstance(writer, SessionWriter) else None

    @property
    def listener(self) -> RunListener:
        return self._listener

    @listener.setter
    def listener(self, listener: RunListener) -> None:
        self._listener = listener
        # A listener that does nothing with steps gets no StepRecord built for it (every period counts).
        self._wants_steps = listener.wants_steps()

    # --- control from other threads -----------------------------------------------------------------
    def request_stop(self, reason: str = "aborted by operator") -> None:
        """End the run at the next period (heaters off). Safe from any thread or a signal handler."""
        self._stop_reason = reason
        self._stop_requested = True

    def request_pause(self) -> None:
        """Pause at the end of the current cycle (heaters off while paused)."""
        self._pause_requested = True

    def hold_heat(self) -> None:
        """Every heater off from now on, without ending the run (the operator's heat-off key). Safe from any
        thread. The run waits with the heaters off until ``release_heat`` (the interrupted cycle then starts
        again, so no cycle mixes two heatings) or a stop."""
        self._hold_requested = True

    def release_heat(self) -> None:
        self._hold_requested = False

    @property
    def heat_held(self) -> bool:
        return self._hold_requested

    def resume(self) -> None:
        self._pause_requested = False

    @property
    def paused(self) -> bool:
        return self._paused

    @property
    def result(self) -> RunResult:
        return self._result

    # --- running ------------------------------------------------------------------------------------
    def run(self) -> RunResult:
        res = self._result
        self.listener.on_loop(self)
        realtime = not self.clock.is_virtual and self.config.realtime
        priority = "virtual clock"
        if realtime:
            prepare_process()
            priority = raise_thread_priority()
        if not self.clock.is_virtual and self.config.loop_watchdog_margin_s:
            speed = (self.clock.speed if isinstance(self.clock, HasSpeed) else 1.0) or 1.0
            self._watchdog = LoopWatchdog(
                self.rig.all_off, self.config.period_s / speed, self.config.loop_watchdog_margin_s
            ).start()
            self._rules.append(LoopStalled(self._watchdog))
        self._t0 = self.clock.now()
        self._cycle_start_t = 0.0
        # On a virtual clock the run is pure computation, and the collector's passes over the rows it keeps
        # (nothing in a period makes a reference cycle) cost a few per cent of it: paused for the run.
        pause_gc = self.clock.is_virtual and gc.isenabled()
        if pause_gc:
            gc.disable()
        try:
            try:
                self._event(0.0, "start", f"{self.generator.name} on channel {self.config.channel}; {priority}")
            except SessionWriteError as exc:
                self._finish(RunStatus.FAULT, str(exc))
                return res
            return self._run(res)
        finally:
            if pause_gc:
                gc.enable()
            if self._watchdog is not None:
                self._watchdog.stop()
            if realtime:
                restore_thread_priority()

    def _run(self, res: RunResult) -> RunResult:
        status, reason = RunStatus.FAULT, "run ended unexpectedly"
        try:
            while True:
                if self._stop_requested:
                    status, reason = RunStatus.ABORTED, self._stop_reason
                    break
                outcome = self._step()
                if outcome is not None:
                    status, reason = outcome
                    break
        except LinkLost as exc:
            status, reason = RunStatus.FAULT, f"link lost: {exc}"
            self._fault(self._now(), FaultRecord.from_message("lost_link", str(exc)))
        except SessionWriteError as exc:
            # The record can no longer be kept: a run that is not recorded must not go on heating.
            self._safe_off()
            status, reason = RunStatus.FAULT, str(exc)
            self._event(self._now(), "disk_full" if exc.disk_full else "write_failed", str(exc))
        except BaseException as exc:  # KeyboardInterrupt included: heaters go off below, then re-raise
            status, reason = (
                (RunStatus.ABORTED, "interrupted (Ctrl+C)")
                if isinstance(exc, KeyboardInterrupt)
                else (
                    RunStatus.FAULT,
                    f"{type(exc).__name__}: {exc}",
                )
            )
            self._finish(status, reason)
            raise
        self._finish(status, reason)
        return res

    def _finish(self, status: RunStatus, reason: str) -> None:
        res = self._result
        try:
            self.rig.all_off()
        finally:
            res.status, res.reason = status, reason
            res.duration_s = self._now()
            applied = applied_duties(self.rig)
            duties_text = f"; duties {list(applied)}" if applied is not None else ""
            self._event(res.duration_s, "heaters_off", "all heaters off" + duties_text)
            try:
                self.listener.on_finish()  # after every heater is off, before the session closes
            finally:
                self._event(res.duration_s, "end", f"{status}: {reason}")
                if self.writer is not None:
                    try:
                        self.writer.close(status.value)
                    except SessionWriteError as exc:  # the end of the record failed: the run is not complete
                        if res.status == RunStatus.COMPLETED:
                            res.status, res.reason = RunStatus.FAULT, str(exc)

    def _now(self) -> float:
        return self.clock.now() - self._t0

    def _event(self, t_s: float, kind: str, message: str, fault: FaultRecord | None = None) -> None:
        self._result.events.append((t_s, kind, message))
        if self.writer is not None and not self.writer.closed:
            try:
                self.writer.event(t_s, kind, message)
            except SessionWriteError:
                if kind not in ("disk_full", "write_failed", "heaters_off", "end"):
                    raise
        self.listener.on_event(t_s, kind, message, fault)

    def _fault(self, t_s: float, fault: FaultRecord) -> None:
        self._event(t_s, fault.kind, fault.text, fault)

    def _step(self) -> tuple[RunStatus, str] | None:
        # Hot path: once a period. Locals for what is used twice; no objects built that nobody reads.
        ch = self._ch
        self._k += 1
        t0 = self._t0
        deadline = t0 + self._k * self._period_s
        clock = self.clock
        clock.sleep_until(deadline)
        now = clock.now()
        lateness = now - deadline
        t = deadline - t0
        sample = self.rig.read_sample()
        n = self.n_channels
        check_channel_count(sample, n)
        temp = sample.temps_c[ch]
        wd = self._watchdog
        if wd is not None:
            wd.feed()

        fault = self._check_sample(sample, t, temp)
        if fault is not None:
            self._safe_off()
            self._record(sample, t, 0.0, 0.0, False, self._cycle, Phase.IDLE, lateness)
            self._fault(t, fault)
            return RunStatus.FAULT, fault.text

        if self._hold_requested:
            if not self._held:
                self._held = True
                self.generator.restart_cycle()
                self._cycle_buf = _CycleBuffer()  # the interrupted cycle is run again from its start
                self._event(t, "heat_held", f"every heater off by the operator in cycle {self._cycle}")
        elif self._held:
            self._held = False
            self._event(t, "heat_released", f"heating again: cycle {self._cycle} starts over")
        if self._paused and not self._pause_requested:
            self._paused = False
            self._event(t, "resumed", f"cycle {self._cycle}")
        if self._paused or self._held:
            step = GeneratorStep(0.0, self._cycle, Phase.IDLE)
        else:
            step = self.generator.step(t, temp)
        if step.completed_cycle is not None:
            completed = step.completed_cycle
            self._end_cycle(completed, t)
            if not step.done and self._pause_requested:
                self._paused = True
                self.generator.restart_cycle()
                step = GeneratorStep(0.0, step.cycle, Phase.IDLE)
                self._event(t, "paused", f"after cycle {completed}")
        self._cycle = step.cycle

        if step.done or step.timeout:
            self._safe_off()
            self._record(sample, t, 0.0, 0.0, False, step.cycle, step.phase, lateness)
            if step.timeout:
                gain = self._model_error.heating_gain() if self._model_error is not None else math.nan
                timeout = generator_timeout(step, gain if gain < self.config.weak_gain else math.nan)
                self._fault(t, timeout)
                return RunStatus.FAULT, f"{timeout.kind} in cycle {step.cycle}"
            return RunStatus.COMPLETED, f"{self._result.cycles_completed} cycles"

        if self.supervisor is not None:
            u, limited = self.supervisor.duty(temp, step.u_hat)
        else:
            u, limited = max(0.0, min(1.0, step.u_hat)), False
        duties = [0.0] * n
        duties[ch] = u
        self.rig.set_duties(duties)
        if self._response is not None:
            self._response.applied(u)
        if wd is not None:
            wd.feed()
        self._record(sample, t, step.u_hat, u, limited, step.cycle, step.phase, lateness)
        return None

    def _check_sample(self, sample: Sample, t: float, temp: float) -> FaultRecord | None:
        """The first fault of this period by the rules of control/fault_rules.py, in their order; None: none."""
        facts = self._facts
        facts.observe(sample, t, temp, self._k, self._last_u)
        for rule in self._rules:
            fault = rule.check(facts, sample)
            if fault is not None:
                return fault
        return None

    def _safe_off(self) -> None:
        self.rig.all_off()
        self._last_u = 0.0

    def _record(
        self, sample: Sample, t: float, u_hat: float, u: float, limited: bool, cycle: int, phase, lateness: float
    ) -> None:
        temps, force = sample.temps_c, sample.force_n
        temp = temps[self._ch]
        phase = int(phase)
        res = self._result
        res.samples += 1
        if temp > res.max_temp_c:
            res.max_temp_c = temp
        if self._keep_lateness:
            res.lateness_s.append(lateness)
        self._last_u = u
        if self._model_error is not None:
            self._model_error.update(temp, u)
        if not (self._paused or self._held):
            buf = self._cycle_buf
            buf.rows.append((t, temp, force, phase))  # _CycleBuffer.add, inlined: once a period
            buf.limited += limited
        writer = self.writer
        if writer is not None:
            # The session's row: append_sample's arguments, in its order.
            flags, status, seq = sample.channel_status, sample.status, sample.seq
            row = (t, temps, force, u_hat, u, limited, cycle, phase, lateness, flags, status, seq)
            rows = self._sample_rows
            if rows is None:
                writer.append_sample(*row)
            elif rows.add(row):  # the session writer's own append_sample, without the call into its Python
                writer.flush()
        if self._wants_steps:
            self.listener.on_step(
                StepRecord(
                    t,
                    temps,
                    force,
                    u_hat,
                    u,
                    limited,
                    cycle,
                    phase,
                    lateness,
                    sample.channel_status,
                    sample.status,
                    sample.seq,
                )
            )

    def _end_cycle(self, cycle: int, t_end: float) -> None:
        buf = self._cycle_buf
        buf_t, buf_temp, buf_force, buf_phase = buf.columns()
        controller = self.generator.name
        start, end = paper_window(controller, self.config.t_set_c, buf_temp, buf_phase)
        if end > start:
            i_max = max(range(start, end), key=buf_force.__getitem__)
            f_max, t_f_max = buf_force[i_max], buf_t[i_max]
            w0, w1 = buf_t[start], buf_t[end - 1]
        else:
            f_max = t_f_max = w0 = w1 = math.nan
        model_rmse, model_max = self._model_error.take() if self._model_error is not None else (math.nan, math.nan)
        hold_max, short = self._hold_verdict(buf_temp, buf_phase)
        gain = self._model_error.take_gain() if self._model_error is not None else math.nan
        summary = CycleSummary(
            cycle=cycle,
            t_start_s=buf_t[0] if buf_t else t_end,
            t_end_s=t_end,
            max_temp_c=max(buf_temp) if buf_temp else math.nan,
            f_max_n=f_max,
            t_f_max_s=t_f_max,
            window_start_s=w0,
            window_end_s=w1,
            n_samples=len(buf_t),
            limited_fraction=buf.limited / len(buf_t) if buf_t else 0.0,
            model_rmse_c=model_rmse,
            model_max_err_c=model_max,
            hold_max_c=hold_max,
            hold_below_set=short,
            heating_gain=gain,
        )
        if gain < self.config.weak_gain and not self._weak_warned:
            self._weak_warned = True
            self._event(t_end, "weak_heating", weak_heating_text(self._ch, cycle, gain))
        if short:
            self._result.holds_below_set += 1
            t_set = self.config.t_set_c or 0.0
            self._event(
                t_end,
                "hold_below_set",
                f"cycle {cycle}: the hold peaked at {hold_max:.1f} degC, {t_set - hold_max:.1f} degC short of T_SET "
                f"{t_set:g} degC; check the heater supply and its connection, or recalibrate the wire",
            )
        self._result.cycles.append(summary)
        self._result.cycles_completed += 1
        if self.writer is not None:
            self.writer.add_cycle(**asdict(summary))  # a compiled dataclass has no __dict__
        self.listener.on_cycle(summary)
        self._cycle_buf = _CycleBuffer()

    def _hold_verdict(self, temps: list[float], phases: list[int]) -> tuple[float, bool]:
        """(the hold's highest reading, whether it stayed ``hold_reach_c`` short of T_SET) of a cycle: C1's HOLD
        phase, or the heating of a cycle that has none (C2). (NaN, False) without a T_SET or a reading."""
        t_set = self.config.t_set_c
        if t_set is None:
            return math.nan, False
        hold, heat = int(Phase.HOLD), int(Phase.HEAT)
        vals = [t for t, ph in zip(temps, phases) if ph == hold and t == t]
        if not vals:
            vals = [t for t, ph in zip(temps, phases) if ph == heat and t == t]
        if not vals:
            return math.nan, False
        top = max(vals)
        return top, top < t_set - self.config.hold_reach_c
