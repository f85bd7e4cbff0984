"""The board's uncommanded-heat watch, for the simulated rig: the firmware's rule (firmware/core/sma_core.c,
``watch_uncommanded``; firmware/PROTOCOL.md, "Uncommanded heat") in degC instead of 1/16 degC.

A wire whose applied duty has been 0 for ``SETTLE_S`` is watched: a reading more than ``RISE_C`` above the lowest
reading since latches it (the reference follows a warming room by 1/16 degC every ``TRACK_S`` at most). A latch
is released only by CLEAR_FAULT with its flag, once the wire is back within half the rise of its reference.
The host's own watch, an independent net, is smatui/control/heat_watch.py.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

SETTLE_S = 4.0
RISE_C = 5.0
TRACK_S = 7.5
TRACK_STEP_C = 1.0 / 16.0


class BoardHeatWatch:
    def __init__(self, n_wires: int, t_s: float) -> None:
        self.since = [t_s] * n_wires  # duty 0 since (unarmed), or the reference's last change (armed)
        self.armed = [False] * n_wires
        self.ref = [math.nan] * n_wires
        self.latched = [False] * n_wires

    def update(self, t_s: float, duties: Sequence[float], temps: Sequence[float]) -> bool:
        """One pass of the board's loop; True when a wire has just latched."""
        new = False
        for w, (duty, t) in enumerate(zip(duties, temps)):
            if duty != 0.0:
                self.armed[w], self.since[w] = False, t_s
                continue
            if not math.isfinite(t) or self.latched[w]:
                continue
            if not self.armed[w]:
                if t_s - self.since[w] >= SETTLE_S:
                    self.armed[w], self.ref[w], self.since[w] = True, t, t_s
                continue
            if t < self.ref[w]:
                self.ref[w], self.since[w] = t, t_s
            elif t > self.ref[w] and t_s - self.since[w] >= TRACK_S:
                self.ref[w] += TRACK_STEP_C
                self.since[w] = t_s
            if t - self.ref[w] > RISE_C:
                self.latched[w] = new = True
        return new

    def release(self, t_s: float, temps: Sequence[float]) -> None:
        """CLEAR_FAULT with its flag: the latches of the wires back within half the rise of their reference."""
        for w, t in enumerate(temps):
            if self.latched[w] and math.isfinite(t) and t <= self.ref[w] + RISE_C / 2:
                self.latched[w], self.armed[w], self.since[w] = False, False, t_s
