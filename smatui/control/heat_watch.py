"""Uncommanded heating, judged from what each wire's thermocouple says, not from what was commanded.

A MOSFET that fails short (or a gate driver stuck high) heats its wire whatever duty the host sends. Showing
"heaters off" because the host asked for 0 would then be a lie. This watch looks at every wire, the run's own
and the others: a wire whose commanded duty has been 0 for ``settle_s`` must not warm up by more than
``rise_c`` over the lowest reading it has had since. The firmware keeps the same rule on the board
(firmware/PROTOCOL.md, "Uncommanded heat"); the host's is the second, independent net, and the one that can tell
the technician what to do.

The bounds
----------
- ``settle_s`` (4 s): after the duty goes to 0 the reading may still rise while heat already delivered reaches the
  thermocouple (its lag, and the input dead time of the lab's wires, up to about 2.5 s). After that a wire with no
  power only cools, exponentially towards the room (time constants 13-31 s), so any rise is heat from somewhere.
- ``rise_c`` (4 degC): the readings' noise is a few tenths of a degC (MCP9600 steps of 1/16 degC, the simulated
  rig's noise 0.1-0.25 degC sd); a running minimum sits at most about 3 sd below the mean and a single reading at
  most 3 sd above it, so noise alone spans under 1.5 degC. A wire at full power gains tens of degC a second, so
  4 degC is crossed within a period or two of a real fault.
- ``track_c_per_s`` (0.5 degC a minute): the reference follows a warming room. Heat from a switched-on wire
  arrives within its time constant, far faster than a room warms.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from ..core.faults import FaultRecord

UNCOMMANDED_HEAT = "uncommanded_heat"
CUT_SUPPLY = "cut the heater supply now (switch the heater power supply off or unplug it): its MOSFET may be stuck on"


@dataclass(frozen=True)
class HeatWatchBounds:
    settle_s: float = 4.0
    rise_c: float = 4.0
    track_c_per_s: float = 0.5 / 60.0

    def __post_init__(self) -> None:
        for name in ("settle_s", "rise_c", "track_c_per_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"heat watch {name} must be a finite number >= 0, not {value!r}")


class _WireWatch:
    def __init__(self, t_s: float) -> None:
        self.off_since_s = t_s
        self.armed = False
        self.ref_c = math.nan
        self.ref_t_s = t_s
        self.rise_c = 0.0  # the last reading above the reference (armed watches only)
        self.latched_rise_c = math.nan


class UncommandedHeatWatch:
    """Feed it every period with the duties the host commanded and the temperatures read, for every wire.

    ``update`` returns a ``FaultRecord`` the first time a wire heats with its duty at 0 (once per wire until
    ``release``); ``heating_with_duty_0`` says which wires are doing it now, for screens that show the heater
    state as measured next to what was commanded.
    """

    def __init__(self, n_wires: int, t_s: float = 0.0, bounds: HeatWatchBounds = HeatWatchBounds()) -> None:
        self.bounds = bounds
        # The bounds as plain floats: update runs every period for every wire.
        self._settle_s, self._rise_c, self._track = bounds.settle_s, bounds.rise_c, bounds.track_c_per_s
        self._wires = [_WireWatch(t_s) for _ in range(n_wires)]

    def update(self, t_s: float, duties: Sequence[float], temps_c: Sequence[float]) -> FaultRecord | None:
        fault = None
        settle, bound, track = self._settle_s, self._rise_c, self._track
        wires = self._wires
        for i in range(min(len(wires), len(duties), len(temps_c))):
            w = wires[i]
            if not (duties[i] == 0.0):  # a duty that is not exactly 0 (NaN included) heats on purpose
                w.off_since_s, w.armed, w.rise_c = t_s, False, 0.0
                continue
            temp = temps_c[i]
            # No number to judge by, or already reported (latched_rise_c is a number once latched, else NaN).
            if not (-math.inf < temp < math.inf) or w.latched_rise_c == w.latched_rise_c:
                continue
            if not w.armed:
                if t_s - w.off_since_s >= settle:
                    w.armed, w.ref_c, w.ref_t_s = True, temp, t_s
                continue
            ref = w.ref_c
            if temp < ref:
                ref = temp
            else:  # the reference follows a warming room, slowly
                dt = t_s - w.ref_t_s
                up = ref + track * (dt if dt > 0.0 else 0.0)
                ref = temp if temp < up else up
            w.ref_c, w.ref_t_s = ref, t_s
            rise = w.rise_c = temp - ref
            if rise > bound:
                record = self._latch(i, w, t_s, temp, rise)
                if fault is None:
                    fault = record
        return fault

    def _latch(self, i: int, w: _WireWatch, t_s: float, temp: float, rise: float) -> FaultRecord:
        w.latched_rise_c = rise
        return FaultRecord(
            UNCOMMANDED_HEAT,
            f"wire {i + 1} heating with duty 0: {temp:.1f} degC, {rise:.1f} degC above its {w.ref_c:.1f} degC "
            f"with no heat commanded for {t_s - w.off_since_s:.0f} s",
            CUT_SUPPLY,
        )

    def heating_with_duty_0(self) -> list[bool]:
        """Per wire: its uncommanded heat is latched, or it is warming by more than half the bound with duty 0."""
        half = self.bounds.rise_c / 2
        return [not math.isnan(w.latched_rise_c) or (w.armed and w.rise_c > half) for w in self._wires]

    def latched(self) -> list[int]:
        """The wires (0-based) whose uncommanded heat has been reported and not released."""
        return [i for i, w in enumerate(self._wires) if not math.isnan(w.latched_rise_c)]

    def back_near_reference(self, i: int, temp_c: float) -> bool:
        """Whether wire ``i`` is back within half the bound of where it was before it heated by itself."""
        w = self._wires[i]
        return math.isfinite(temp_c) and math.isfinite(w.ref_c) and temp_c - w.ref_c <= self.bounds.rise_c / 2

    def release(self, i: int, t_s: float) -> None:
        """The operator's acknowledgement for wire ``i``: watch it afresh after the settle time."""
        self._wires[i] = _WireWatch(t_s)
