"""The host watches its own control loop: a stalled loop gets every heater switched off by another thread.

The board's link watchdog (500 ms without a SET_DUTY) is the last line; this is the one before it, and the
only one on a rig whose firmware cannot be trusted to have it. The loop calls ``feed()`` once a period.
A plain thread checks, in wall-clock time, that the feeds keep coming; when one is later than one period
plus ``margin_s`` it calls ``rig.all_off()`` (which every backend must allow from any thread and which
never raises) and remembers why, so the loop, if it ever wakes up, ends the run as a fault.

Wall-clock time, because a stalled thread stops its own clock's callers too: on a scaled simulated clock
the period in wall time is ``period_s / speed``. A virtual clock has no wall-time period (time moves only
when the loop does), so the loop does not start this watchdog there.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

DEFAULT_MARGIN_S = 0.2  # wall seconds beyond one period: with the 0.2 s period, heaters off 0.4 s after the last feed


class LoopWatchdog:
    def __init__(
        self,
        all_off: Callable[[], None],
        period_wall_s: float,
        margin_s: float = DEFAULT_MARGIN_S,
        on_trip: Callable[[float], None] | None = None,
        now: Callable[[], float] = time.monotonic,
    ) -> None:
        if not period_wall_s > 0 or not margin_s > 0:
            raise ValueError("the loop watchdog needs a positive period and margin")
        self._all_off = all_off
        self._on_trip = on_trip
        self._now = now
        self.limit_s = period_wall_s + margin_s
        self._poll_s = min(0.02, self.limit_s / 5)
        self._last_feed = now()
        self._stop = threading.Event()
        self._tripped = threading.Event()
        self.late_by_s = 0.0  # how long after the last feed the heaters were switched off
        self._thread = threading.Thread(target=self._watch, name="smatui-loop-watchdog", daemon=True)

    def start(self) -> LoopWatchdog:
        self._last_feed = self._now()
        self._thread.start()
        return self

    def feed(self) -> None:
        self._last_feed = self._now()

    @property
    def tripped(self) -> bool:
        return self._tripped.is_set()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(1.0)

    def _watch(self) -> None:
        while not self._stop.wait(self._poll_s):
            silent = self._now() - self._last_feed
            if silent > self.limit_s and not self._tripped.is_set():
                try:
                    self._all_off()
                finally:
                    self.late_by_s = silent
                    self._tripped.set()
                    if self._on_trip is not None:
                        self._on_trip(silent)
