"""After a run: the uncommanded-heat alarm, repeated while a wire is hot, and the latches' release.

A run that ends as ``uncommanded_heat`` has switched every heater off, but a MOSFET stuck on keeps heating its
wire: only the technician cutting the heater supply (or the board's master enable) stops it. The CLI and the TUI
say so at once and keep saying it, reading the rig, until every wire is back near the room
(``NEAR_ROOM_C``). A run that ends as ``overtemp`` is watched for ``CONFIRM_S`` more: a wire that keeps heating
with every duty at 0 is the same fault (the finding of a MOSFET stuck on the run's own wire).

The board's over-temperature and uncommanded-heat latches are released only on the operator's acknowledgement
and only when every wire reads near the room (``release_latches``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from ..core.faults import FaultRecord
from ..core.limits import FIRMWARE_CUTOFF_C
from ..rig.base import ChannelStatus, RigError, Sample
from ..rig.capabilities import ClearsFaults
from .heat_watch import CUT_SUPPLY, UNCOMMANDED_HEAT, UncommandedHeatWatch

NEAR_ROOM_C = 5.0  # a wire within this of the room is cool again
REPEAT_S = 2.0  # the alarm again every this many seconds
GIVE_UP_S = 600.0  # stop watching after 10 minutes (the alarm's last line says so)
CONFIRM_S = 6.0  # after an overtemp: the watch's settle time and a margin
POLL_S = 0.2
ROOM_CEILING_C = 45.0  # no room is warmer (control/room.py's ROOM_MAX_C)

_BOARD_CUT = int(ChannelStatus.UNCOMMANDED_HEAT | ChannelStatus.OVERTEMP_CUTOFF)

ALARM = f"ALARM: uncommanded heat: {CUT_SUPPLY}"


def uncommanded_fault(events: Sequence[tuple[float, str, str]]) -> str | None:
    """The message of a run's ``uncommanded_heat`` event, None when it had none."""
    return next((message for _, kind, message in events if kind == UNCOMMANDED_HEAT), None)


def room_of(temps_c: Sequence[float], room_c: float | None = None) -> float:
    """The room: as measured before the run, else the coolest wire's reading (capped at ``ROOM_CEILING_C``)."""
    if room_c is not None and math.isfinite(room_c):
        return room_c
    finite = [t for t in temps_c if math.isfinite(t)]
    return min([*finite, ROOM_CEILING_C])


def hot_wires(temps_c: Sequence[float], room_c: float) -> list[int]:
    """The wires (0-based) that read more than ``NEAR_ROOM_C`` above the room (a wire with no reading is not judged)."""
    return [i for i, t in enumerate(temps_c) if math.isfinite(t) and t > room_c + NEAR_ROOM_C]


def confirm_after_overtemp(rig, clock, period_s: float = POLL_S, watch_s: float = CONFIRM_S) -> FaultRecord | None:
    """After an ``overtemp`` with every heater off: a wire that keeps heating is uncommanded heat (None: none).

    It keeps heating when the watch sees it rise after the settle time, or when it reaches the board's cut-off
    (the host switched it off far below), or when the board latched uncommanded heat or its cut-off on it."""
    try:
        n = len(rig.read_sample().temps_c)
        watch = UncommandedHeatWatch(n, clock.now())
        zeros = [0.0] * n
        end = clock.now() + watch_s
        while clock.now() < end:
            clock.sleep_until(clock.now() + period_s)
            s = rig.read_sample()
            fault = watch.update(clock.now(), zeros, s.temps_c) or _board_evidence(s)
            if fault is not None:
                return fault
    except RigError:
        return None
    return None


def _board_evidence(sample: Sample) -> FaultRecord | None:
    for i, (temp, bits) in enumerate(zip(sample.temps_c, sample.channel_status)):
        if bits & _BOARD_CUT or temp >= FIRMWARE_CUTOFF_C:
            return FaultRecord(
                UNCOMMANDED_HEAT,
                f"wire {i + 1} heating with duty 0: it went on to {temp:.1f} degC after every heater was switched "
                f"off ({ChannelStatus(bits & _BOARD_CUT)!r})",
                CUT_SUPPLY,
            )
    return None


def alarm_until_cool(
    rig,
    clock,
    say: Callable[[str], None],
    room_c: float | None = None,
    repeat_s: float = REPEAT_S,
    give_up_s: float = GIVE_UP_S,
    poll_s: float = POLL_S,
) -> str:
    """Say ``ALARM`` now and every ``repeat_s`` while a wire reads hot; returns "cool", "gave_up", "unreadable"
    (the rig no longer answers) or "interrupted" (Ctrl+C)."""
    say(ALARM)
    t0 = last = clock.now()
    try:
        while True:
            try:
                temps = rig.read_sample().temps_c
            except RigError as exc:
                say(f"ALARM: the rig no longer answers ({exc}): {CUT_SUPPLY}")
                return "unreadable"
            room = room_of(temps, room_c)
            hot = hot_wires(temps, room)
            if not hot:
                say(f"every wire is back near the room ({room:.1f} degC); keep the heater supply off until it is fixed")
                return "cool"
            now = clock.now()
            if now - t0 >= give_up_s:
                say(f"ALARM: still hot after {give_up_s / 60:.0f} min, watching no longer: {CUT_SUPPLY}")
                return "gave_up"
            if now - last >= repeat_s:
                last = now
                state = ", ".join(f"wire {i + 1} {temps[i]:.1f} degC" for i in hot)
                say(f"{ALARM} ({state}; room {room:.1f} degC)")
            clock.sleep_until(clock.now() + poll_s)
    except KeyboardInterrupt:
        say(f"ALARM: watching stopped (Ctrl+C): {CUT_SUPPLY}")
        return "interrupted"


def release_latches(rig) -> str | None:
    """The operator's acknowledgement: release the board's temperature latches when every wire reads near the
    room. Returns None when released, else the one-line refusal."""
    try:
        temps = rig.read_sample().temps_c
    except RigError as exc:
        return f"cannot release the latches: {exc}"
    room = room_of(temps)
    hot = hot_wires(temps, room)
    if hot:
        state = ", ".join(f"wire {i + 1} at {temps[i]:.1f} degC" for i in hot)
        return f"not released: {state}, more than {NEAR_ROOM_C:g} degC above the room ({room:.1f} degC): let it cool"
    if not isinstance(rig, ClearsFaults):
        return "this rig keeps no latches to release"
    rig.clear_faults(release_temperature_latches=True)
    return None
