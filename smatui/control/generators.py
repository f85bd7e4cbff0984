"""Input generators: the nominal duty u_hat for every control period, as small state machines.

C1 (temperature setpoint, the paper's Algorithm 1): heat at u_hat until |T - T_SET| < band, hold there for
``hold_s`` under the supervisor, then u_hat = 0 until T < T_cool; that ends the cycle. T_cool is the paper's
``t_cool_c`` (35 degC), raised to the measured room plus ``room_margin_c`` when the room is that warm
(``room_c``, measured by ``control.room`` before the run): a wire cannot cool below its room.
C2 (fixed time, Algorithm 2): u_hat for ``heat_s``, then 0 for ``cool_s``.
RandomPWM: the calibration excitation, piecewise-constant random duties with its own safety limit.

Each ``step(t_s, temp_c)`` returns a GeneratorStep with the cycle number (1-based) and the phase. A setpoint
that is never reached or a cool-down that never ends produces a timeout event and ends the run.
"""

from __future__ import annotations

import random
from dataclasses import asdict, dataclass, replace
from typing import Protocol, runtime_checkable

from ..core.phases import Phase


@dataclass(frozen=True, slots=True)
class GeneratorStep:
    u_hat: float
    cycle: int
    phase: Phase
    completed_cycle: int | None = None  # a cycle that ended just before this step (this step starts the next)
    done: bool = False  # every cycle is finished (or a timeout ended the run): apply no heat
    timeout: str | None = None  # "heat_timeout" or "cool_timeout" when a phase took too long


@runtime_checkable
class InputGenerator(Protocol):
    """What the control loop asks of a generator: C1Generator, C2Generator and RandomPWMGenerator have it, and so
    does a wrapper around one (procedures/early_stop.py's StoppableGenerator)."""

    @property
    def name(self) -> str:
        """The controller's name ("C1", "C2", "RANDOM"): the run's start event, and which force window applies."""
        ...

    def step(self, t_s: float, temp_c: float) -> GeneratorStep:
        """The nominal duty, cycle and phase for the period at ``t_s`` with the reading ``temp_c``."""
        ...

    def restart_cycle(self) -> None:
        """Start the current cycle afresh at the next step (after a pause or a held heat)."""
        ...


@dataclass(frozen=True)
class C1Params:
    duty: float = 0.5
    band_c: float = 8.0
    hold_s: float = 20.0
    t_cool_c: float = 35.0
    heat_timeout_s: float = 300.0
    cool_timeout_s: float = 900.0
    room_c: float | None = None  # the room measured before the run (None: not measured, t_cool_c as it is)
    room_margin_c: float = 3.0  # the cool-down target is never below room_c + this (see control/room.py)

    def cool_target_c(self) -> float:
        """The temperature below which a cool-down ends: max(t_cool_c, room_c + room_margin_c)."""
        if self.room_c is None:
            return self.t_cool_c
        return max(self.t_cool_c, self.room_c + self.room_margin_c)


@dataclass(frozen=True)
class C2Params:
    duty: float = 0.5
    heat_s: float = 45.0
    cool_s: float = 65.0


@dataclass(frozen=True)
class RandomPWMParams:
    duration_s: float = 600.0
    duty_min: float = 0.0
    duty_max: float = 0.6
    switch_min_s: float = 1.0
    switch_max_s: float = 8.0
    temp_limit_c: float = 110.0  # conservative: the wire is not yet characterised; the ceiling the run holds
    limit_hysteresis_c: float = 5.0
    # Heating is cut when the temperature, rising at its current rate, would pass the limit within this time:
    # the thermocouple lags the wire, so cutting only once the limit is read overshoots it by several degC.
    limit_lookahead_s: float = 1.0


class _SteadySteps:
    """The plain steps of one cycle (no cycle end, no timeout), built once per cycle instead of once per period.

    GeneratorStep is frozen, so handing the same object out again is safe.
    """

    __slots__ = ("cycle", "heat", "hold", "cool")

    def __init__(self, duty: float, cycle: int) -> None:
        self.cycle = cycle
        self.heat = GeneratorStep(duty, cycle, Phase.HEAT)
        self.hold = GeneratorStep(duty, cycle, Phase.HOLD)
        self.cool = GeneratorStep(0.0, cycle, Phase.COOL)


class _CycleCounter:
    def __init__(self, cycles: int) -> None:
        if cycles < 1:
            raise ValueError(f"cycles must be at least 1 (got {cycles})")
        self.total = int(cycles)
        self.cycle = 1


class C1Generator:
    name = "C1"

    def __init__(self, t_set_c: float, cycles: int, params: C1Params = C1Params()) -> None:
        self.t_set_c = float(t_set_c)
        self.params = params
        self.t_cool_target_c = params.cool_target_c()  # the effective cool-down target of every cycle
        self._count = _CycleCounter(cycles)
        self._phase = Phase.HEAT
        self._phase_start: float | None = None
        self._steady = _SteadySteps(params.duty, self._count.cycle)

    @property
    def cycles_total(self) -> int:
        return self._count.total

    def set_room(self, room_c: float | None) -> None:
        """The room measured at the start of the run (control/room.py): the cool-down target becomes
        max(t_cool_c, room_c + room_margin_c). Called before the first cool-down."""
        self.params = replace(self.params, room_c=room_c)
        self.t_cool_target_c = self.params.cool_target_c()

    def expected_cycle_s(self) -> float:
        """Rough cycle duration for planning (heat-up and cool-down depend on the wire)."""
        return self.params.hold_s + 15.0 + 25.0 + 0.2 * self.t_set_c

    def step(self, t_s: float, temp_c: float) -> GeneratorStep:
        p = self.params
        if self._phase_start is None:
            self._phase_start = t_s
        elapsed = t_s - self._phase_start
        cycle = self._count.cycle
        steady = self._steady
        if steady.cycle != cycle:
            steady = self._steady = _SteadySteps(p.duty, cycle)
        if self._phase is Phase.HEAT:
            if abs(temp_c - self.t_set_c) < p.band_c:
                self._enter(Phase.HOLD, t_s)
                return steady.hold
            if elapsed > p.heat_timeout_s:
                return GeneratorStep(0.0, cycle, Phase.HEAT, done=True, timeout="heat_timeout")
            return steady.heat
        if self._phase is Phase.HOLD:
            if elapsed >= p.hold_s:
                self._enter(Phase.COOL, t_s)
                return self._cool_step(t_s, temp_c, 0.0)
            return steady.hold
        return self._cool_step(t_s, temp_c, elapsed)

    def _cool_step(self, t_s: float, temp_c: float, elapsed: float) -> GeneratorStep:
        p = self.params
        cycle = self._count.cycle
        if temp_c < self.t_cool_target_c:
            if cycle >= self._count.total:
                return GeneratorStep(0.0, cycle, Phase.COOL, completed_cycle=cycle, done=True)
            self._count.cycle += 1
            self._enter(Phase.HEAT, t_s)
            return GeneratorStep(p.duty, cycle + 1, Phase.HEAT, completed_cycle=cycle)
        if elapsed > p.cool_timeout_s:
            return GeneratorStep(0.0, cycle, Phase.COOL, done=True, timeout="cool_timeout")
        steady = self._steady
        return steady.cool if steady.cycle == cycle else GeneratorStep(0.0, cycle, Phase.COOL)

    def restart_cycle(self) -> None:
        """Start the current cycle afresh at the next step (after a pause between cycles)."""
        self._phase = Phase.HEAT
        self._phase_start = None

    def _enter(self, phase: Phase, t_s: float) -> None:
        self._phase = phase
        self._phase_start = t_s

    def to_dict(self) -> dict:
        return {"controller": self.name, "t_set_c": self.t_set_c, "cycles": self._count.total, **asdict(self.params)}


class C2Generator:
    name = "C2"

    def __init__(self, t_set_c: float, cycles: int, params: C2Params = C2Params()) -> None:
        self.t_set_c = float(t_set_c)
        self.params = params
        self._count = _CycleCounter(cycles)
        self._cycle_start: float | None = None
        self._steady = _SteadySteps(params.duty, self._count.cycle)
        # Phase ends with a microsecond of slack, so float rounding of t_s never adds a step to a phase.
        self._heat_end_s = params.heat_s - 1e-6
        self._cool_end_s = params.heat_s + params.cool_s - 1e-6

    @property
    def cycles_total(self) -> int:
        return self._count.total

    def expected_cycle_s(self) -> float:
        return self.params.heat_s + self.params.cool_s

    def restart_cycle(self) -> None:
        """Start the current cycle afresh at the next step (after a pause between cycles)."""
        self._cycle_start = None

    def step(self, t_s: float, temp_c: float) -> GeneratorStep:
        p = self.params
        if self._cycle_start is None:
            self._cycle_start = t_s
        elapsed = t_s - self._cycle_start
        cycle = self._count.cycle
        steady = self._steady
        if steady.cycle != cycle:
            steady = self._steady = _SteadySteps(p.duty, cycle)
        if elapsed < self._heat_end_s:
            return steady.heat
        if elapsed < self._cool_end_s:
            return steady.cool
        if cycle >= self._count.total:
            return GeneratorStep(0.0, cycle, Phase.COOL, completed_cycle=cycle, done=True)
        self._count.cycle += 1
        self._cycle_start = t_s
        return GeneratorStep(p.duty, cycle + 1, Phase.HEAT, completed_cycle=cycle)

    def to_dict(self) -> dict:
        return {"controller": self.name, "t_set_c": self.t_set_c, "cycles": self._count.total, **asdict(self.params)}


class RandomPWMGenerator:
    """Piecewise-constant random duty for calibration; u_hat = 0 above a conservative temperature limit."""

    name = "RANDOM"

    def __init__(self, params: RandomPWMParams = RandomPWMParams(), seed: int = 0) -> None:
        if params.duration_s <= 0:
            raise ValueError("calibration duration must be positive")
        if not 0.0 <= params.duty_min <= params.duty_max <= 1.0:
            raise ValueError("calibration duty range must satisfy 0 <= duty_min <= duty_max <= 1")
        if not 0 < params.switch_min_s <= params.switch_max_s:
            raise ValueError("calibration switching times must satisfy 0 < switch_min_s <= switch_max_s")
        if not params.limit_lookahead_s >= 0:
            raise ValueError("calibration limit look-ahead must be 0 s or more")
        self.params = params
        self.seed = seed
        self._rng = random.Random(seed)
        self._t0: float | None = None
        self._next_switch = 0.0
        self._duty = 0.0
        self._over_limit = False
        self._last: tuple[float, float] | None = None  # (t_s, temp_c) of the previous step, for the rise rate

    cycles_total = 1

    def restart_cycle(self) -> None:
        """Calibration runs are not paused between cycles; nothing to restart."""

    def expected_cycle_s(self) -> float:
        return self.params.duration_s

    def step(self, t_s: float, temp_c: float) -> GeneratorStep:
        p = self.params
        if self._t0 is None:
            self._t0 = t_s
        elapsed = t_s - self._t0
        if elapsed >= p.duration_s - 1e-6:
            return GeneratorStep(0.0, 1, Phase.COOL, completed_cycle=1, done=True)
        if elapsed >= self._next_switch:
            self._duty = self._rng.uniform(p.duty_min, p.duty_max)
            self._next_switch = elapsed + self._rng.uniform(p.switch_min_s, p.switch_max_s)
        rate = 0.0
        if self._last is not None and t_s > self._last[0]:
            rate = max(0.0, (temp_c - self._last[1]) / (t_s - self._last[0]))
        self._last = (t_s, temp_c)
        if temp_c + rate * p.limit_lookahead_s > p.temp_limit_c:
            self._over_limit = True
        elif temp_c < p.temp_limit_c - p.limit_hysteresis_c:
            self._over_limit = False
        u = 0.0 if self._over_limit else self._duty
        return GeneratorStep(u, 1, Phase.HEAT if u > 0 else Phase.COOL)

    def to_dict(self) -> dict:
        return {"controller": self.name, "seed": self.seed, **asdict(self.params)}


CONTROLLERS = ("C1", "C2")


def make_generator(controller: str, t_set_c: float, cycles: int, **params):
    """C1 or C2 with the paper's defaults, overridden by ``params``."""
    if controller == "C1":
        return C1Generator(t_set_c, cycles, C1Params(**params))
    if controller == "C2":
        return C2Generator(t_set_c, cycles, C2Params(**params))
    raise ValueError(f"unknown controller '{controller}': use C1 or C2")
