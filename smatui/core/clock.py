"""Clocks for the control loop.

Logic never calls ``time.time()``: it asks a clock. ``RealClock`` keeps absolute deadlines so
periods do not drift; ``VirtualClock`` jumps straight to each deadline so a simulation runs as
fast as the CPU allows and is deterministic; ``ScaledClock`` runs N times faster than real time;
``PacedClock`` does too, for the simulated rig, but its time only moves when asked (stall-proof).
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
class FollowsWallWhenIdle(Protocol):
    """A paced clock: while no loop drives it, an idle screen lets its time catch up with the wall clock."""

    def advance_idle(self) -> None: ...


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


class PacedClock:
    """Simulated time run ``speed`` times faster than the wall clock, robust to host stalls.

    Time only moves when asked: ``sleep_until`` waits for the matching wall-clock instant, then sets the
    time to exactly ``t_s``. A host stall (a UI redraw, a garbage collection) therefore delays the
    simulation instead of jumping its time: at 200x a 50 ms stall would otherwise be 10 s of rig time,
    enough to trip the simulated board's 0.5 s link watchdog. When the wall clock is more than
    ``max_lag_s`` (simulated seconds) behind, the pacing restarts from now rather than racing to catch up.
    While no procedure runs, ``advance_idle`` lets simulated time follow the wall clock (wires cool).
    """

    is_virtual = False

    def __init__(self, speed: float, max_lag_s: float = 0.1) -> None:
        if not speed > 0:
            raise ValueError("speed must be positive")
        self.speed = float(speed)
        self.max_lag_s = float(max_lag_s)
        self._now = 0.0
        self._anchor_sim = 0.0
        self._anchor_wall = time.perf_counter()
        self.stalls = 0  # how often the host fell behind by more than max_lag_s (the run went on)

    def now(self) -> float:
        return self._now

    def _wall_now_sim(self) -> float:
        return self._anchor_sim + (time.perf_counter() - self._anchor_wall) * self.speed

    def sleep_until(self, t_s: float) -> None:
        if t_s <= self._now:
            return
        behind_s = self._wall_now_sim() - t_s
        if behind_s > self.max_lag_s:
            self.stalls += 1
            self._anchor_sim, self._anchor_wall = t_s, time.perf_counter()
        else:
            while True:
                remaining = (t_s - self._wall_now_sim()) / self.speed
                if remaining <= 0:
                    break
                time.sleep(remaining - 0.001 if remaining > 0.002 else 0)
        self._now = float(t_s)

    def advance_idle(self) -> None:
        """Idle only (no loop holds the rig): let simulated time catch up with the wall clock."""
        target = self._wall_now_sim()
        if target > self._now:
            self._now = target
        else:  # a run left the pacing behind: resume from here
            self._anchor_sim, self._anchor_wall = self._now, time.perf_counter()


def make_sim_clock(speed) -> VirtualClock | ScaledClock | PacedClock:
    """The simulated rig's clock for a --speed value: None/"max" virtual, 1 real time, else paced."""
    if speed in (None, "max"):
        return VirtualClock()
    speed = float(speed)
    if speed == 1.0:
        return ScaledClock(1.0)  # real time: a stall is a stall, as on the board
    return PacedClock(speed)
