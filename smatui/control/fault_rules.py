"""The control loop's fault rules: one small check per rule, applied once a period, in a fixed order.

Every period the loop reads the rig, refreshes one ``PeriodFacts`` with what the rules judge (no object is built
per period), and asks each rule of ``period_rules`` in turn; the first rule that returns a ``FaultRecord`` ends
the run as a fault (heaters off, the record in the session's event log). The order is part of the behaviour:
when two rules hold at once, the earlier one is the fault reported.

    SensorFault         sensor_fault     the thermocouple reports a fault bit, or its reading is no number
    UncommandedHeat     uncommanded_heat any wire heats with its duty at 0 (control/heat_watch.py), or the board
                                         latched UNCOMMANDED_HEAT on a wire: cut the heater supply now
    FirmwareCutoff      firmware_cutoff  the board switched the channel off
    BoardWatchdog       watchdog         the board's link watchdog switched every heater off
    StaleTelemetry      stale_data       no fresh telemetry for ``stale_after_s``
    ReadingIgnoresHeat  tc_detached      the reading does not respond to the heat (sensor_stuck when it is frozen;
                        weak_heating, tc_swapped, tc_reversed when the readings name the cause: control/heat_rise.py)
    NoRiseUnderHeat     tc_detached      without a model (calibration): heat in, no rise (control/heat_rise.py;
                        the same causes named)
    OverTemperature     overtemp         above the loop's limit (the hard limit, or T_SET plus the margin)
    FrozenReading       sensor_stuck     the same reading for ``stuck_after_s`` while heating
    ForceSaturated      force_fault      the load cell at full scale for ``force_saturated_after_s``
    ForceLost           force_fault      no force measured for ``force_lost_after_s`` (when the run needs force)
    LoopStalled         loop_stalled     the host's loop watchdog switched every heater off (real clocks only)

Two more ways a run ends as a fault sit outside the list, where the loop meets them: ``check_channel_count``
(a sample with the wrong number of channels is a lost link) and ``generator_timeout`` (the generator gave up on
a phase). Rules that keep state (how long a condition has lasted) keep it on themselves; after a fault the run
ends, so a rule later in the list never needs to have seen the faulting period.

Compiled with the hot path (smatui/core/hot_path.py): the rules are native classes and the calls native ones.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Final

from ..core.faults import FaultRecord
from ..rig.base import SENSOR_FAULT_BITS, ChannelStatus, LinkLost, RigStatus, Sample
from .generators import GeneratorStep
from .heat_rise import (
    RESPONSE_WEAK_SHARE,
    TC_SWAPPED,
    WEAK_HEATING,
    HeatRiseWatch,
    cause_record,
    name_cause,
    weak_heating_text,
)
from .heat_watch import CUT_SUPPLY, UNCOMMANDED_HEAT, UncommandedHeatWatch
from .loop_watchdog import LoopWatchdog
from .plausibility import ResponseMonitor

# Status bits as plain ints: IntFlag arithmetic costs microseconds, and this runs every period. Final: compiled,
# they are constants in the code instead of a look-up in the module's namespace.
_FIRMWARE_OFF: Final = int(ChannelStatus.OVERTEMP_CUTOFF | ChannelStatus.HEATER_DISABLED)
_WATCHDOG: Final = int(RigStatus.WATCHDOG_TRIPPED)
_STALE: Final = int(RigStatus.STALE)
_SATURATED: Final = int(RigStatus.FORCE_SATURATED)
_FORCE_LOST: Final = int(RigStatus.FORCE_STUCK | RigStatus.FORCE_MISSING)
_SENSOR_FAULT: Final = int(SENSOR_FAULT_BITS)
_UNCOMMANDED: Final = int(ChannelStatus.UNCOMMANDED_HEAT)
_SUPPLY_OFF: Final = int(RigStatus.SUPPLY_OFF)
_NOT_OURS: Final = int(RigStatus.WATCHDOG_TRIPPED | RigStatus.RESET_SEEN)
_INF: Final = math.inf
_NEG_INF: Final = -math.inf

#: The loop's event call, for a rule that warns before it faults: (t_s, kind, message).
Warn = Callable[[float, str, str], None]


class PeriodFacts:
    """What the rules judge in one period, refreshed by the loop with ``observe`` (one object per loop)."""

    def __init__(self, channel: int, period_s: float) -> None:
        self.channel = channel
        self.period_s = period_s
        self.t = 0.0  # the period's time since the run's start (s)
        self.temp = math.nan  # the channel's reading (degC)
        self.finite = False  # the reading is a number
        self.channel_bits = 0  # the channel's status bits
        self.status = 0  # the rig's status bits
        self.k = 0  # the period's number, from 1
        self.last_u = 0.0  # the duty applied in the previous period
        # Since when the reading has not changed (a NaN reading never equals the one before).
        self.unchanged_value = math.nan
        self.unchanged_since = 0.0

    def observe(self, sample: Sample, t: float, temp: float, k: int, last_u: float) -> None:
        self.t = t
        self.temp = temp
        self.finite = _NEG_INF < temp < _INF  # chained comparisons: no call
        self.channel_bits = sample.channel_status[self.channel]
        self.status = sample.status
        self.k = k
        self.last_u = last_u
        if temp != self.unchanged_value:
            self.unchanged_value, self.unchanged_since = temp, t


class FaultRule:
    """One rule of the loop: ``check`` returns the fault that ends the run, or None."""

    def check(self, p: PeriodFacts, sample: Sample) -> FaultRecord | None:
        raise NotImplementedError


class SensorFault(FaultRule):
    """The thermocouple reports a fault bit (open, shorted, missing), or its reading is no number: ``sensor_fault``."""

    def check(self, p: PeriodFacts, sample: Sample) -> FaultRecord | None:
        if p.finite and not p.channel_bits & _SENSOR_FAULT:
            return None
        ch = p.channel
        bits = sample.sensor_fault(ch)  # which bits: asked only when a bit is set or the reading is no number
        if bits:
            return FaultRecord(
                "sensor_fault",
                f"thermocouple on channel {ch} reports {bits!r}",
                "check its connection, then restart the run",
            )
        return None


class UncommandedHeat(FaultRule):
    """A wire heats with its duty at 0, whichever wire, the run's own included (its cool-down, its off phase):
    ``uncommanded_heat``, a MOSFET stuck on; the technician must cut the heater supply. The watch
    (control/heat_watch.py) is fed every period with the duties the loop applied (the run's wire's, 0 for the
    others) and every reading. The board's own latch (UNCOMMANDED_HEAT on any wire) is the same fault; the supply
    cut without it (SUPPLY_OFF after the first period, no watchdog trip) is a ``firmware_cutoff``: nothing heats."""

    def __init__(self, n_wires: int, channel: int) -> None:
        self.watch = UncommandedHeatWatch(n_wires)
        self.channel = channel
        self.duties = [0.0] * n_wires
        self.first: tuple[float, ...] | None = None  # the run's first readings: a swap looks like another wire heating

    def check(self, p: PeriodFacts, sample: Sample) -> FaultRecord | None:
        duties = self.duties
        duties[self.channel] = p.last_u
        temps = sample.temps_c
        if self.first is None:
            self.first = temps
        fault = self.watch.update(p.t, duties, temps)
        if fault is not None:
            return self._swapped_or(fault, temps)
        status = p.status
        if status & _SUPPLY_OFF:
            return self._board_says(p, sample)
        for bits in sample.channel_status:
            if bits & _UNCOMMANDED:
                return self._board_says(p, sample)
        return None

    def _swapped_or(self, fault: FaultRecord, temps: tuple[float, ...]) -> FaultRecord:
        """Another wire "heating" by itself while the run's own reading lost what it had gained is the run's
        thermocouple and that wire's swapped (the heat is the run's own), not a stuck MOSFET: that wire rose more
        than the run's reading since the start, and by SWAPPED_RISE_C at least (control/heat_rise.py)."""
        first = self.first
        ch = self.channel
        if first is None or not any(i != ch for i in self.watch.latched()):
            return fault
        if name_cause(ch, temps, first, True) != TC_SWAPPED:
            return fault
        return cause_record(TC_SWAPPED, ch, temps, first, "another wire's reading rose by the run's heat")

    def _board_says(self, p: PeriodFacts, sample: Sample) -> FaultRecord | None:
        wires = [i for i, bits in enumerate(sample.channel_status) if bits & _UNCOMMANDED]
        if wires:
            temps = ", ".join(f"wire {i + 1} reads {sample.temps_c[i]:.1f} degC" for i in wires)
            return FaultRecord(
                UNCOMMANDED_HEAT, f"the board saw uncommanded heat and cut the heater supply ({temps})", CUT_SUPPLY
            )
        if p.k <= 1 or p.status & _NOT_OURS or p.channel_bits & _FIRMWARE_OFF:
            # The first sample may carry a cut from before the run; a watchdog trip, a reboot or the run's own
            # wire's cut-off is another rule's to report.
            return None
        cut = [i + 1 for i, bits in enumerate(sample.channel_status) if bits & _FIRMWARE_OFF]
        return FaultRecord(
            "firmware_cutoff",
            f"the board cut the heater supply (its master enable is low; wires switched off: {cut or 'none said'})",
            "check the wires and thermocouples, then clear the fault",
        )


class FirmwareCutoff(FaultRule):
    """The board switched the channel off (its over-temperature cut-off, or the heater disabled):
    ``firmware_cutoff``."""

    def check(self, p: PeriodFacts, sample: Sample) -> FaultRecord | None:
        firmware_off = p.channel_bits & _FIRMWARE_OFF
        if not firmware_off:
            return None
        return FaultRecord(
            "firmware_cutoff",
            f"the board switched channel {p.channel} off ({ChannelStatus(firmware_off)!r})",
            "check the wire and thermocouple, then clear the fault",
        )


class BoardWatchdog(FaultRule):
    """The board's link watchdog switched every heater off (commands came too late), after the first period:
    ``watchdog``. The first sample may still carry a trip from before the run."""

    def check(self, p: PeriodFacts, sample: Sample) -> FaultRecord | None:
        if not (p.status & _WATCHDOG and p.k > 1):
            return None
        return FaultRecord(
            "watchdog",
            "the board's link watchdog switched every heater off (commands arrived too late)",
            "check the USB link and host load",
        )


class StaleTelemetry(FaultRule):
    """The rig has flagged its telemetry stale for ``after_s`` in a row: ``stale_data``."""

    def __init__(self, after_s: float) -> None:
        self.after_s = after_s
        self.since: float | None = None  # when the stale flag was first seen, None while it is clear

    def check(self, p: PeriodFacts, sample: Sample) -> FaultRecord | None:
        if not p.status & _STALE:
            self.since = None
            return None
        since = self.since
        if since is None:
            self.since = p.t
        elif p.t - since >= self.after_s:
            return FaultRecord(
                "stale_data",
                f"no fresh telemetry for {self.after_s:.0f} s",
                "check the USB cable and the board",
            )
        return None


class ReadingIgnoresHeat(FaultRule):
    """The reading does not respond to the heat put in (control/plausibility.py's ResponseMonitor): ``tc_detached``,
    the thermocouple has probably come off the wire; ``sensor_stuck`` when the reading has not changed at all
    over the monitor's window."""

    def __init__(self, response: ResponseMonitor) -> None:
        self.response = response
        self.first: tuple[float, ...] | None = None  # the run's first readings, for the cause

    def check(self, p: PeriodFacts, sample: Sample) -> FaultRecord | None:
        response = self.response
        temp = p.temp
        if self.first is None:
            self.first = sample.temps_c
        if not response.detached_now(temp):
            return None
        ch = p.channel
        frozen_s = p.t - p.unchanged_since
        if frozen_s >= response.check.window_steps * p.period_s:
            return FaultRecord(
                "sensor_stuck",
                f"channel {ch} has read exactly {temp:.2f} degC for {frozen_s:.1f} s while heating",
                "check the thermocouple amplifier",
            )
        deficit, heating = response.deficit_c, response.heating_c
        responded = heating - deficit >= RESPONSE_WEAK_SHARE * heating  # the reading followed part of the heat
        cause = name_cause(ch, sample.temps_c, self.first, responded)
        share = f"{100 * (heating - deficit) / heating:.0f} % of " if responded else ""
        why = f"{deficit:.0f} degC below {share}what the model says (bound {response.check.bound_c:.0f} degC)"
        return cause_record(cause, ch, sample.temps_c, self.first, why)


class NoRiseUnderHeat(FaultRule):
    """Without a model (calibration, a run before one exists): heat in must raise the reading
    (control/heat_rise.py's bound). ``tc_detached``, or the cause the readings name."""

    def __init__(self, period_s: float) -> None:
        self.watch = HeatRiseWatch(period_s)
        self.first: tuple[float, ...] | None = None

    def check(self, p: PeriodFacts, sample: Sample) -> FaultRecord | None:
        w = self.watch
        if self.first is None:
            self.first = sample.temps_c
        if not w.update(p.temp, p.last_u):
            return None
        why = f"risen {w.rise_c:.1f} degC, the heat must give at least {w.bound_c:.0f} degC"
        cause = name_cause(p.channel, sample.temps_c, self.first, w.responded)
        return cause_record(cause, p.channel, sample.temps_c, self.first, why)


class OverTemperature(FaultRule):
    """The reading is above ``limit_c`` (the hard limit, or T_SET plus the margin when lower): ``overtemp``."""

    def __init__(self, limit_c: float) -> None:
        self.limit_c = limit_c

    def check(self, p: PeriodFacts, sample: Sample) -> FaultRecord | None:
        temp = p.temp
        if not temp > self.limit_c:
            return None
        return FaultRecord(
            "overtemp",
            f"channel {p.channel} at {temp:.1f} degC, above the {self.limit_c:.0f} degC limit: heaters off",
            "check the model and the thermocouple bond",
            sep="; ",
        )


class FrozenReading(FaultRule):
    """The reading has not changed for ``after_s`` while heating (duty above 5 %): ``sensor_stuck``. A frozen
    sensor would let the wire run away."""

    def __init__(self, after_s: float) -> None:
        self.after_s = after_s

    def check(self, p: PeriodFacts, sample: Sample) -> FaultRecord | None:
        temp = p.temp
        if not (p.t - p.unchanged_since >= self.after_s and temp == p.unchanged_value and p.last_u > 0.05):
            return None
        return FaultRecord(
            "sensor_stuck",
            f"channel {p.channel} has read exactly {temp:.2f} degC for {self.after_s:.0f} s while heating",
            "check the thermocouple amplifier",
        )


class ForceSaturated(FaultRule):
    """The load cell has read full scale for ``after_s``: ``force_fault``. Its first saturated period is a
    ``force_saturated`` event (a warning, the run goes on)."""

    def __init__(self, after_s: float, warn: Warn) -> None:
        self.after_s = after_s
        self.warn = warn
        self.since: float | None = None

    def check(self, p: PeriodFacts, sample: Sample) -> FaultRecord | None:
        if not p.status & _SATURATED:
            self.since = None
            return None
        since = self.since
        if since is None:
            self.since = p.t
            self.warn(p.t, "force_saturated", "load cell at full scale: check the foot and the load-cell zero")
        elif p.t - since >= self.after_s:
            return FaultRecord(
                "force_fault",
                "load cell saturated for over a second",
                "check the foot and the load-cell zero, then restart",
            )
        return None


class ForceLost(FaultRule):
    """The load cell has been stuck or missing, or its force no number, for ``after_s``: ``force_fault``.
    Applied only to a run that measures force (``LoopConfig.force_required``)."""

    def __init__(self, after_s: float) -> None:
        self.after_s = after_s
        self.since: float | None = None

    def check(self, p: PeriodFacts, sample: Sample) -> FaultRecord | None:
        status = p.status
        if not (status & _FORCE_LOST or not _NEG_INF < sample.force_n < _INF):
            self.since = None
            return None
        since = self.since
        if since is None:
            self.since = p.t
        elif p.t - since >= self.after_s:
            stuck = status & RigStatus.FORCE_STUCK
            what = "stuck (its data line reads the same value every time)" if stuck else "not answering"
            return FaultRecord(
                "force_fault",
                f"the load cell has been {what} for {self.after_s:g} s, so no force is being measured",
                "check the HX711's wiring and supply, then restart",
            )
        return None


class LoopStalled(FaultRule):
    """The host's loop watchdog (control/loop_watchdog.py) switched every heater off while the loop stalled:
    ``loop_stalled``. Applied on real clocks, where the loop starts that watchdog."""

    def __init__(self, watchdog: LoopWatchdog) -> None:
        self.watchdog = watchdog

    def check(self, p: PeriodFacts, sample: Sample) -> FaultRecord | None:
        wd = self.watchdog
        if not wd.tripped:
            return None
        return FaultRecord(
            "loop_stalled",
            f"the control loop stalled for {wd.late_by_s:.2f} s and the host switched every heater off",
            "check what else loads the host computer, then restart the run",
        )


def period_rules(
    *,
    stale_after_s: float,
    response: ResponseMonitor | None,
    overtemp_limit_c: float,
    stuck_after_s: float,
    force_saturated_after_s: float,
    warn: Warn,
    force_lost_after_s: float | None,
    n_wires: int = 0,
    channel: int = 0,
    rise_period_s: float | None = None,
) -> list[FaultRule]:
    """The rules of one run, in the order the loop applies them (the module docstring lists them).

    The numbers are the loop's (``LoopConfig``). ``ReadingIgnoresHeat`` only with a response monitor,
    ``NoRiseUnderHeat`` with ``rise_period_s`` (the loop's period, for a run without a response monitor),
    ``ForceLost`` only for a run that needs force (``force_lost_after_s`` not None); the loop appends
    ``LoopStalled`` when it starts its watchdog. ``UncommandedHeat`` watches ``n_wires`` wires (the rig's), the
    run's on ``channel``; 0 wires: the rule is left out (a test of the other rules).
    """
    rules: list[FaultRule] = [SensorFault()]
    if n_wires:
        rules.append(UncommandedHeat(n_wires, channel))
    rules += [FirmwareCutoff(), BoardWatchdog(), StaleTelemetry(stale_after_s)]
    if response is not None:
        rules.append(ReadingIgnoresHeat(response))
    if rise_period_s is not None:
        rules.append(NoRiseUnderHeat(rise_period_s))
    rules.append(OverTemperature(overtemp_limit_c))
    rules.append(FrozenReading(stuck_after_s))
    rules.append(ForceSaturated(force_saturated_after_s, warn))
    if force_lost_after_s is not None:
        rules.append(ForceLost(force_lost_after_s))
    return rules


def check_channel_count(sample: Sample, n_channels: int) -> None:
    """A sample with another number of channels than the run started with: ``LinkLost`` (the run ends as a
    ``lost_link`` fault)."""
    n_temps = len(sample.temps_c)
    if n_temps != n_channels or len(sample.channel_status) != n_channels:
        raise LinkLost(
            f"the rig sent {n_temps} channels, the run started with {n_channels}: "
            "check the board's configuration, then reconnect"
        )


def generator_timeout(step: GeneratorStep, weak_gain: float = math.nan) -> FaultRecord:
    """The generator gave up on a phase (``step.timeout``): ``heat_timeout``, the setpoint was never reached, or
    ``cool_timeout``, the wire never cooled down. A heat timeout with the readings showing only ``weak_gain`` of
    the model's heating (a number: the loop passes it when below its bound) is ``weak_heating``."""
    timeout = step.timeout or ""
    if timeout == "heat_timeout" and weak_gain == weak_gain:
        return FaultRecord(
            WEAK_HEATING,
            f"cycle {step.cycle}: the setpoint was never reached; " + weak_heating_text(-1, 0, weak_gain),
            "restart the run once the heater heats as calibrated",
            sep="; ",
        )
    what = "the setpoint was never reached" if timeout == "heat_timeout" else "the wire never cooled down"
    return FaultRecord(
        timeout,
        f"cycle {step.cycle}: {what}",
        "check the heater, thermocouple and airflow",
        sep="; ",
    )
