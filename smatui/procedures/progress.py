"""Time left in a run, from the cycles already run (the plan is only a first guess).

Shared by the TUI's run panel and the CLI's progress lines. Rig time is the loop's clock; on a
simulated rig running faster than real time the wall-clock time left follows from the rate observed
so far (a paced rig can fall behind its nominal speed, a virtual one has none).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass
class RunProgress:
    cycles_total: int
    planned_cycle_s: float
    wall: Callable[[], float] = time.monotonic
    cycle_s: list[float] = field(default_factory=list)  # each completed cycle's duration, pauses left out
    last_cycle_end_s: float = 0.0
    _wall0: float | None = None
    _t0_s: float = 0.0
    _rate: float = math.nan  # rig seconds per wall second, measured

    @property
    def cycles_done(self) -> int:
        return len(self.cycle_s)

    def per_cycle_s(self) -> float:
        if self.cycle_s:
            return sum(self.cycle_s) / len(self.cycle_s)
        return self.planned_cycle_s

    def observe(self, t_s: float) -> None:
        """A control step at rig time ``t_s``: keeps the rig-to-wall rate up to date."""
        now = self.wall()
        if self._wall0 is None:
            self._wall0, self._t0_s = now, t_s
        elif now > self._wall0:
            self._rate = (t_s - self._t0_s) / (now - self._wall0)

    def cycle_done(self, t_start_s: float, t_end_s: float) -> None:
        self.cycle_s.append(max(0.0, t_end_s - t_start_s))
        self.last_cycle_end_s = t_end_s

    def time_left_s(self, t_s: float, paused: bool = False) -> float:
        """Rig seconds left. Paused: the current cycle starts afresh on resume, so nothing counts down."""
        remaining = self.cycles_total - self.cycles_done
        if remaining <= 0:
            return 0.0
        per = self.per_cycle_s()
        into = 0.0 if paused else min(max(0.0, t_s - self.last_cycle_end_s), per)
        return remaining * per - into

    def wall_left_s(self, t_s: float, paused: bool = False) -> float:
        """Wall-clock seconds left at the rate seen so far (nan until there is a rate)."""
        if not (self._rate > 0):
            return math.nan
        return self.time_left_s(t_s, paused) / self._rate

    @property
    def rate(self) -> float:
        return self._rate
