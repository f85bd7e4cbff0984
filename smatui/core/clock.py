"""Clocks for the control loop.

Logic never calls ``time.time()``: it asks a clock. ``RealClock`` keeps absolute deadlines so
periods do not drift; ``VirtualClock`` jumps straight to each deadline so a simulation runs as
fast as the CPU allows and is deterministic; ``ScaledClock`` runs N times faster than real time.
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable


class Clock(Protocol):
    def now(self) -> float:
        """Seconds since the clock started."""
        ...

    def sleep_until(self, t_s: float) -> None:
        """Return when ``now() >= t_s`` (immediately if already past)."""
        ...

    @property
    def is_virtual(self) -> bool: ...


@runtime_checkable
class AdvancesTime(Protocol):
    """A clock whose time the caller moves on (the virtual clock): an idle screen advances it to keep it going."""

    def advance(self, dt_s: float) -> None: ...


@runtime_checkable
class HasSpeed(Protocol):
    """A wall clock running ``speed`` times real time (1.0 for the real clock)."""

    speed: float


class VirtualClock:
    """Time that only moves when the loop asks it to."""

    is_virtual = True

    def __init__(self, start_s: float = 0.0) -> None:
        self._now = float(start_s)

    def now(self) -> float:
        return self._now

    def sleep_until(self, t_s: float) -> None:
        if t_s > self._now:
            self._now = float(t_s)

    def advance(self, dt_s: float) -> None:
        self._now += dt_s


class ScaledClock:
    """Wall-clock time multiplied by ``speed`` (1.0 is real time)."""

    is_virtual = False

    def __init__(self, speed: float = 1.0) -> None:
        if not speed > 0:
            raise ValueError("speed must be positive")
        self.speed = float(speed)
        self._t0 = time.perf_counter()

    def now(self) -> float:
        return (time.perf_counter() - self._t0) * self.speed

    def sleep_until(self, t_s: float) -> None:
        # Sleep most of the way, then spin briefly: time.sleep alone overshoots by ~0.1-1 ms.
        while True:
            remaining = (t_s - self.now()) / self.speed
            if remaining <= 0:
                return
            if remaining > 0.002:
                time.sleep(remaining - 0.001)
            else:
                time.sleep(0)


class RealClock(ScaledClock):
    """Wall-clock time, for rigs that exist in the real world."""

    def __init__(self) -> None:
        super().__init__(1.0)
