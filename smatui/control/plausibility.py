"""Does the reading respond to the heat we put in? A thermocouple that lies is caught from physics.

A thermocouple that comes off its wire reads room temperature plus noise, which no status bit of the
MCP9600 shows; the supervisor would then command full duty into a wire nobody measures. The calibrated
thermal model ``T[k+1] = a1*T[k] + a2*u[k] + a3`` says how the reading must respond to the duties that
were applied. Over a sliding window of ``window_steps`` periods the monitor runs the model freely from the
reading at the window's start with the applied duties and compares its prediction with the reading at
the window's end. The *deficit* (prediction minus reading) stays small while the thermocouple is on the
wire; it grows by several degC per period when heat goes in and the reading does not rise.

The bound
---------
The deficit is a free-run prediction error over ``window_steps`` periods, so it is bounded by the model's
free-run error plus what the sensor adds (thermocouple lag, and an 18-bit MCP9600 repeating each reading
for two periods, which hides up to two periods of rise). The bound is therefore::

    bound_c = max(MIN_BOUND_C, BOUND_PER_RMSE * free_run_rmse_c)

with ``free_run_rmse_c`` the held-out free-run error measured by the calibration (``DEFAULT_FREE_RUN_RMSE_C``
when the model carries none, e.g. the rig's nominal model). Measured on the simulated rig with its nominal
model (C1 and C2 at 100-230 degC, 5-step windows): the deficit never exceeded 5.1 degC; a detached
thermocouple while heating gives a deficit above 30 degC within five periods. A fault needs
``consecutive`` windows in a row over the bound *and* enough predicted heating in the window
(``min_heating_c``), so a reading that merely cools faster than the model thinks, with the heater off,
is not called a detached thermocouple.

The same numbers make a model-drift watchdog: ``CycleModelError`` keeps the one-step prediction error of
every cycle, which the loop stores with the cycle and the TUI shows.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from operator import mul
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the model only needs a1, a2, a3 and dt_s here
    from ..core.model import ThermalModel

MIN_BOUND_C = 12.0  # degC: above the 5 degC seen in normal runs plus two periods of a stale 18-bit reading
BOUND_PER_RMSE = 4.0  # bound as a multiple of the model's held-out free-run RMSE
DEFAULT_FREE_RUN_RMSE_C = 3.0  # degC, for models that carry no measured error (nominal or paper model)


@dataclass(frozen=True)
class ResponseCheck:
    """How the reading's response is judged (see the module docstring for the choice of numbers)."""

    window_steps: int = 5  # 1 s at the 0.2 s period
    bound_c: float = MIN_BOUND_C
    min_heating_c: float = 6.0  # predicted rise from the heater alone within the window
    consecutive: int = 2

    @classmethod
    def for_model(cls, model: ThermalModel, free_run_rmse_c: float | None = None, **overrides) -> ResponseCheck:
        rmse = free_run_rmse_c
        if rmse is None or not math.isfinite(rmse) or rmse <= 0:
            rmse = DEFAULT_FREE_RUN_RMSE_C
        window = max(3, round(1.0 / model.dt_s))  # about one second of periods
        return cls(window_steps=window, bound_c=max(MIN_BOUND_C, BOUND_PER_RMSE * rmse), **overrides)


@dataclass(frozen=True, slots=True)
class ResponseVerdict:
    deficit_c: float  # model prediction minus reading at the end of the window (nan until the window is full)
    heating_c: float  # the part of the prediction that the heater's duty contributed
    detached: bool  # True once the fault condition has held for ``consecutive`` windows


class ResponseMonitor:
    """Sliding-window comparison of the reading with the model's free run.

    Each period: ``observe(temp_c)`` with the new reading (returns the verdict on it), then ``applied(duty)``
    with the duty that acts until the next reading.
    """

    def __init__(self, model: ThermalModel, check: ResponseCheck) -> None:
        self.model = model
        self.check = check
        # Read every period: the check's numbers as one tuple (it is frozen).
        m, c = model, check
        self._consts = (c.window_steps, c.bound_c, c.min_heating_c, c.consecutive)
        # The free run over the window in closed form: a1^W * (first reading) + the heaters' part + the
        # ambient's part, with the weights of each duty and the ambient's sum computed once.
        w = c.window_steps
        self._a1_pow_w = m.a1**w
        self._heat_weights = tuple(m.a2 * m.a1 ** (w - 1 - k) for k in range(w))  # oldest duty first
        self._ambient_c = sum(m.a3 * m.a1**j for j in range(w))
        self._temps: deque[float] = deque(maxlen=check.window_steps + 1)
        self._duties: deque[float] = deque(maxlen=check.window_steps)
        self._over = 0
        self._awaiting_duty = False
        self.max_deficit_c = -math.inf
        self.deficit_c = math.nan  # of the latest reading (nan until the window is full)
        self.heating_c = math.nan

    def reset(self) -> None:
        """Forget the window (after a sensor glitch the history means nothing)."""
        self._temps.clear()
        self._duties.clear()
        self._over = 0
        self._awaiting_duty = False

    def observe(self, temp_c: float) -> ResponseVerdict:
        detached = self.detached_now(temp_c)
        return ResponseVerdict(self.deficit_c, self.heating_c, detached)

    def detached_now(self, temp_c: float) -> bool:
        """``observe`` for the control loop, without building a verdict: the fault condition on the new reading
        (its ``deficit_c`` and ``heating_c`` are kept on the monitor)."""
        if not math.isfinite(temp_c):
            self.reset()
            self.deficit_c = self.heating_c = math.nan
            return False
        if self._awaiting_duty:  # a period went by with no duty recorded: the window no longer adds up
            self.reset()
        temps = self._temps
        temps.append(temp_c)
        self._awaiting_duty = True
        # The judgement, inline (once a period): the model run freely over the window from its first reading.
        window_steps, bound_c, min_heating_c, consecutive = self._consts
        if len(temps) <= window_steps:
            self.deficit_c = self.heating_c = math.nan
            return False
        duties = self._duties
        # A window with the heaters off (most of every cool-down) adds no heat: no sum to take.
        heating = sum(map(mul, self._heat_weights, duties)) if any(duties) else 0.0
        deficit = self._a1_pow_w * temps[0] + self._ambient_c + heating - temp_c
        if deficit > self.max_deficit_c:
            self.max_deficit_c = deficit
        if deficit > bound_c and heating >= min_heating_c:
            self._over += 1
        else:
            self._over = 0
        self.deficit_c, self.heating_c = deficit, heating
        return self._over >= consecutive

    def applied(self, duty: float) -> None:
        if self._awaiting_duty:
            self._duties.append(duty)
            self._awaiting_duty = False

    def update(self, temp_c: float, duty: float) -> ResponseVerdict:
        """``observe`` then ``applied`` in one call (for offline use on recorded runs)."""
        verdict = self.observe(temp_c)
        self.applied(duty)
        return verdict


class CycleModelError:
    """One-step prediction error of the model over a cycle: the model-drift record kept per cycle."""

    def __init__(self, model: ThermalModel) -> None:
        self.model = model
        self._coefficients = (model.a1, model.a2, model.a3)  # the (frozen) model's, read once a period
        # The previous period's reading and duty; NaN: none to predict from. Two floats, not a tuple a period.
        self._prev_temp = math.nan
        self._prev_duty = 0.0
        self._sq = 0.0
        self._n = 0
        self._max_abs = 0.0
        # The heater's share: sum of error * the model's heating term, and of that term squared (heating periods).
        self._eh = 0.0
        self._hh = 0.0

    def update(self, temp_c: float, duty: float) -> None:
        # Once a period: the finiteness test made once, the model read once.
        if math.isfinite(temp_c):
            prev = self._prev_temp
            if prev == prev:  # not NaN: there is a previous reading
                a1, a2, a3 = self._coefficients
                err = a1 * prev + a2 * self._prev_duty + a3 - temp_c
                self._sq += err * err
                self._n += 1
                if abs(err) > self._max_abs:
                    self._max_abs = abs(err)
                if self._prev_duty > 0.05:
                    heat = a2 * self._prev_duty
                    self._eh += err * heat
                    self._hh += heat * heat
            self._prev_temp, self._prev_duty = temp_c, duty
        else:
            self._prev_temp = math.nan

    def take(self) -> tuple[float, float]:
        """(RMS, max |error|) in degC since the last call; NaN when there was nothing to compare."""
        out = (math.sqrt(self._sq / self._n), self._max_abs) if self._n else (math.nan, math.nan)
        self._sq, self._n, self._max_abs = 0.0, 0, 0.0
        return out

    def heating_gain(self) -> float:
        """How much of the model's heating the readings showed since the last ``take_gain`` (least squares of the
        one-step error on the model's heating term: 1 as modelled, 0.5 for half the heat); NaN without heating."""
        return 1.0 - self._eh / self._hh if self._hh > 0.0 else math.nan

    def take_gain(self) -> float:
        gain = self.heating_gain()
        self._eh = self._hh = 0.0
        return gain
