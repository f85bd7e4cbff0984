"""The room temperature, measured at the start of a run: what C1's cool-down can reach.

A C1 cycle ends when the wire reads below its cool-down target, the paper's 35 degC. A wire cools towards
its room and never below it, so in a room at 35 degC or warmer (the emulator's T_amb is 35.16 degC, a summer
lab) that target is never reached and the run ends with "Wire did not cool down". The target is therefore
never below the measured room plus ``ROOM_MARGIN_C`` (``C1Params.cool_target_c``).

The measurement: the wires' readings in the run's first period, before any heat (every heater is off
between runs; the loop applies the first duty after that reading), so it costs no reading of its own and
the run is what it was without it. The room is the coolest wire that reads: at rest a wire can only read
above its room (heat left from an earlier run, a neighbour's heat), never below it, so the coolest wire is
the best estimate; the driven wire alone would take a wire still warm from the last run for a warm room,
and back-to-back runs would raise the target each time. Wires with a sensor fault are left out; with no
usable reading (a board just connected flags its first frames stale) the next periods' readings are taken,
without the driven wire, which is heating by then, for up to 2 s; then the room is unknown (None) and the
target stays at ``t_cool_c``. One reading's noise (SD 0.05-0.1 degC) puts the coolest of four about one SD
low: nothing against the margin.

The margin, 3 degC: the wire approaches the room exponentially, with a time constant of 13-31 s on the
rigs, so reaching room + m from T_SET takes tau * ln((T_SET - room) / m). Each halving of the margin costs
tau * ln 2 (9-21 s) more per cycle, and the last degrees are the slowest, where the reading's noise (SD
0.05-0.1 degC, 1/16 degC steps) and a room that drifts by a degree over a long run matter most. At room
+ 3 degC the wire still cools by 0.1-0.23 degC/s, a clear crossing well above the noise and the drift; from
240 degC in a 35 degC room that is 4.2 tau (55-131 s, far inside the 900 s cool-down timeout). In a room
below 32 degC nothing changes: the paper's 35 degC is the target.

Every rig gets it from the run's set-up (``procedures.fatigue.run_trial``), with the same code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..rig.base import SENSOR_FAULT_BITS
from .generators import C1Generator
from .listener import ForwardingListener, RunListener
from .records import StepRecord

ROOM_MARGIN_C = 3.0  # the cool-down target is at least the room plus this (see above)
ROOM_MAX_C = 45.0  # no lab is warmer: above it the coolest wire is still warm, and the room estimate is capped
ROOM_MIN_C = -20.0  # below it a reading is not a room (a misreading amplifier): left out
ROOM_WAIT_PERIODS = 10  # periods (2 s) to wait for a usable reading; then the room is unknown (the target 35 degC)
_SENSOR_FAULT = int(SENSOR_FAULT_BITS)


@dataclass(frozen=True)
class RoomReading:
    room_c: float | None  # the coolest wire's reading (capped at ROOM_MAX_C), None when unknown
    measured_c: float | None  # the same before the cap
    per_wire_c: tuple[float | None, ...]  # every wire's reading (None: no usable reading)

    def to_dict(self) -> dict:
        return {
            "room_c": _round(self.room_c),
            "measured_c": _round(self.measured_c),
            "per_wire_c": [_round(v) for v in self.per_wire_c],
            "margin_c": ROOM_MARGIN_C,
            "rule": "coolest wire at the first usable period (the driven wire only in the first, before any heat)",
        }


def _round(value: float | None) -> float | None:
    return None if value is None else round(value, 3)


def room_from_readings(temps_c, channel_status=()) -> RoomReading:
    """The room from one reading of every wire at rest (see the module's text)."""
    per_wire: list[float | None] = []
    for ch, t in enumerate(temps_c):
        bits = channel_status[ch] if ch < len(channel_status) else 0
        usable = not bits & _SENSOR_FAULT and math.isfinite(t) and t >= ROOM_MIN_C
        per_wire.append(float(t) if usable else None)
    known = [v for v in per_wire if v is not None]
    measured = min(known) if known else None
    room = None if measured is None else min(measured, ROOM_MAX_C)
    return RoomReading(room, measured, tuple(per_wire))


class RoomWatch(ForwardingListener):
    """Takes the room from the run's first period and hands it to the C1 generator (its cool-down target).

    The target matters first when the first cool-down starts, after the heat-up and the hold, long after the
    first period. The loop builds a StepRecord per period only for a listener that wants them, so once the
    room is taken the loop (``attach``) is handed the inner listener again: the rest of the run costs nothing.
    """

    def __init__(self, generator, inner: RunListener | None = None, channel: int = 0) -> None:
        super().__init__(inner)
        self.generator = generator  # a C1Generator (set_room), or any other generator (the room is only kept)
        self.channel = channel  # the driven wire: after the first period it has been heated
        self.room: RoomReading | None = None
        self._periods = 0
        self._loop = None

    def attach(self, loop) -> None:
        """The loop whose listener this is (``ControlLoop.listener``), to hand it the inner one afterwards."""
        self._loop = loop

    def wants_steps(self) -> bool:
        return True

    def on_step(self, record: StepRecord) -> None:
        if self.room is None:
            self._take(record)
        self.inner.on_step(record)

    def _take(self, record: StepRecord) -> None:
        self._periods += 1
        temps, status = record.temps_c, record.channel_status
        if self._periods > 1 and self.channel < len(temps):
            # The driven wire has been heated since the first period: only the others still read the room.
            temps = tuple(math.nan if ch == self.channel else t for ch, t in enumerate(temps))
        room = room_from_readings(temps, status)
        if room.room_c is None and self._periods < ROOM_WAIT_PERIODS:
            return  # e.g. a board just connected: its first frames are flagged stale; wait for a usable one
        self.room = room
        if isinstance(self.generator, C1Generator):
            self.generator.set_room(room.room_c)
        if self._loop is not None:
            self._loop.listener = self.inner
