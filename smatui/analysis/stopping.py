"""End-of-test rule: stop a fatigue trial once its long-life force F_inf is known.

Commercial fatigue testers stop on a force drop; here the quantity that matters is F_inf, the plateau of the
decay fit (``analysis.fits``). The rule, checked every ``check_every`` cycles from ``min_cycles`` on:

* the decay fit of the cycles so far converges and its 95 % interval of F_inf is at most ``max_width_n`` wide;
* the same holds, with the same model (single or double), at each of the previous ``stable_checks`` checks;
* none of those earlier estimates lies further than ``drift_share`` of the current half-width from the
  current F_inf: the estimate has stopped moving as cycles were added;
* the force itself has stopped falling: over the last ``trend_cycles`` cycles the least-squares slope of
  F_max is not negative by more than two standard errors (unless ``flat_force`` is False: the rule of a
  trial run on past its plan, ``extension_rule``).

Why these guards: on a double-exponential decay the first 25-40 cycles are fitted well by a single
exponential whose interval is narrow and wrong (it takes the slow decay for the plateau), and with C1's
short hot time the slow decay can fool the fit up to cycle 60. A fixed minimum, a model that must stay the
same, an estimate that must stay put over 20 cycles and a force that must have stopped falling guard
against those false plateaus. On 21 simulated 100-cycle trials (both generators, 100-230 degC) the rule
stopped 4 of them at 75-85 cycles, each with the full trial's F_inf inside its interval, and let the rest
run: this plant's slow decay rarely settles sooner (tests/analysis/test_stopping.py, planted and simulated).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class StopRule:
    min_cycles: int = 50  # never stop before this many completed cycles
    check_every: int = 5  # cycles between checks (a fit costs 20-40 ms)
    max_width_n: float = 0.03  # widest acceptable 95 % interval of F_inf
    stable_checks: int = 4  # earlier checks that must agree (4 x 5 = the last 20 cycles)
    drift_share: float = 1.0  # earlier F_inf within this share of the current half-width
    trend_cycles: int = 20  # the force must have stopped falling over this many last cycles
    flat_force: bool = True  # False: no such test (the extension's rule leaves it to the fit's own settled test)

    def __post_init__(self) -> None:
        if self.min_cycles < 10 or self.check_every < 1 or self.stable_checks < 1 or self.trend_cycles < 5:
            raise ValueError(
                "stop rule: min_cycles >= 10, check_every >= 1, stable_checks >= 1 and trend_cycles >= 5 are needed"
            )
        if not self.max_width_n > 0 or not self.drift_share > 0:
            raise ValueError("stop rule: max_width_n and drift_share must be positive")

    def to_dict(self) -> dict:
        return {
            "min_cycles": self.min_cycles,
            "check_every": self.check_every,
            "max_width_n": self.max_width_n,
            "stable_checks": self.stable_checks,
            "drift_share": self.drift_share,
            "trend_cycles": self.trend_cycles,
            "flat_force": self.flat_force,
        }


# A trial run on past its plan needs its interval no narrower than this: the curve weighs every trial with the
# bundle-to-bundle scatter (maxlife.BUNDLE_SCATTER_N, +-0.078 N at 95 %), beside which +-0.05 N adds little.
EXTENSION_MAX_WIDTH_N = 0.10


def extension_rule(plan_cycles: int) -> StopRule:
    """The end-of-test rule of a trial an adaptive campaign runs on past its plan because its decay had not
    settled: it stops at the first check (every 5 cycles) where the decay fit is settled (the report's own
    test, which already asks that the decay still to come be at most 2 % of F_inf and the last third not
    drift from the fit) at this check and the one before, with the same model and the two estimates within
    the current half-width; the interval may be up to ``EXTENSION_MAX_WIDTH_N`` wide. The default rule's other
    guards (20 cycles of agreement, F_max no longer falling) keep a trial's first 25-60 cycles from stopping
    on a false plateau; past the plan's cycles the question is only whether the report can use the trial,
    and a C1 trial at 120 degC still loses force measurably at cycle 90 while its fit has settled."""
    return StopRule(
        min_cycles=max(10, int(plan_cycles)),
        check_every=5,
        max_width_n=EXTENSION_MAX_WIDTH_N,
        stable_checks=1,
        drift_share=1.0,
        trend_cycles=20,
        flat_force=False,
    )


@dataclass(frozen=True)
class Check:
    cycles: int
    ok: bool
    model: str | None
    f_inf_n: float
    ci_n: tuple[float, float] | None

    @property
    def width_n(self) -> float:
        return self.ci_n[1] - self.ci_n[0] if self.ci_n else math.inf


@dataclass(frozen=True)
class Settled:
    """The trial's answer is known after ``cycles`` cycles (the trial's cycle number, over all its pieces)."""

    cycles: int
    f_inf_n: float
    ci_n: tuple[float, float]
    model: str

    def message(self, cycle_offset: int = 0) -> str:
        """The ``settled`` event's text; ``cycle_offset``: the trial's cycles before this session (a resumed piece)."""
        head = (
            f"F_inf settled at {self.f_inf_n:.3f} N [{self.ci_n[0]:.3f}, {self.ci_n[1]:.3f}] after {self.cycles} cycles"
        )
        if cycle_offset:
            return f"{head} of the trial, {self.cycles - cycle_offset} of them in this session ({self.model} decay)"
        return f"{head} ({self.model} decay)"


@dataclass(frozen=True)
class StopHistory:
    """The trial's cycles before this session, for a resumed piece: the rule goes on from them.

    ``cycles`` are the trial's cycle numbers (``cycle_offset`` of the session that goes on is the last of them
    when every earlier piece was found), ``f_max_n`` each cycle's maximum force (NaN: no valid maximum).
    """

    cycle_offset: int
    cycles: tuple[int, ...] = ()
    f_max_n: tuple[float, ...] = ()
    note: str = ""  # what the history holds, for the session's event log


@dataclass
class SettleTracker:
    """Feed it each completed cycle's maximum force; it says when the rule is met.

    Cycles are numbered by the trial (a resumed piece adds its ``cycle_offset``): the minimum, the checks' schedule
    and the settled cycle all count the trial's cycles. ``prime`` starts it from the trial's earlier cycles.
    """

    rule: StopRule = field(default_factory=StopRule)
    cycles: list[int] = field(default_factory=list)
    f_max_n: list[float] = field(default_factory=list)
    checks: list[Check] = field(default_factory=list)
    settled: Settled | None = None
    next_check: int = 0  # the trial cycle at (or after) which the next check falls; 0: the rule's first

    def __post_init__(self) -> None:
        if not self.next_check:
            self.next_check = self._first_check()

    def add(self, cycle: int, f_max_n: float) -> Settled | None:
        cycle = int(cycle)
        self.cycles.append(cycle)
        self.f_max_n.append(float(f_max_n))
        if self.settled is not None or cycle < self.next_check:
            return self.settled
        self.next_check = self._after(cycle)
        check = self._check(len(self.cycles))
        self.checks.append(check)
        if (
            cycle >= self.rule.min_cycles
            and self._agrees(check, self.checks[-1 - self.rule.stable_checks : -1])
            and not (
                self.rule.flat_force
                and still_falling(self.cycles[-self.rule.trend_cycles :], self.f_max_n[-self.rule.trend_cycles :])
            )
        ):
            self.settled = Settled(cycle, check.f_inf_n, check.ci_n, check.model)
        return self.settled

    def prime(self, cycles, f_max_n) -> None:
        """Start from the trial's earlier cycles (a resumed piece's history), before any cycle is added.

        The checks they would have had are rebuilt, only the last ``stable_checks`` of them (all that a later
        decision compares with: a long history costs at most that many fits); none of them decides a stop, so
        a history that had already settled stops at the next check of the cycles that follow.
        """
        c = [int(x) for x in np.asarray(cycles).tolist()]
        f = [float(x) for x in np.asarray(f_max_n, dtype=float).tolist()]
        if len(c) != len(f):
            raise ValueError("stop history: cycles and f_max_n must have the same length")
        if not c:
            return
        if (self.cycles and c[0] <= self.cycles[-1]) or any(b <= a for a, b in zip(c, c[1:])):
            raise ValueError("stop history: its cycles must rise and come before the cycles already added")
        due, at = self.next_check, []
        for i, cycle in enumerate(c):
            if cycle >= due:
                at.append(i)
                due = self._after(cycle)
        base = len(self.cycles)
        self.cycles.extend(c)
        self.f_max_n.extend(f)
        self.checks.extend(self._check(base + i + 1) for i in at[-self.rule.stable_checks :])
        self.next_check = due

    def _check(self, n: int) -> Check:
        """The decay fit of the first ``n`` cycles fed, as the check at the last of them."""
        from .fits import fit_decay  # scipy loads when a rule first checks, not when a run starts

        fit = fit_decay(self.cycles[:n], self.f_max_n[:n])
        return Check(
            self.cycles[n - 1],
            fit.ok,
            fit.model,
            fit.f_inf_n if fit.ok else math.nan,
            fit.f_inf_ci_n if fit.ok else None,
        )

    def _first_check(self) -> int:
        # Earlier checks only serve as the history the first real check compares with.
        return max(10, self.rule.min_cycles - self.rule.stable_checks * self.rule.check_every)

    def _after(self, cycle: int) -> int:
        """The first scheduled check after trial cycle ``cycle`` (checks fall on first + k * check_every)."""
        first, every = self._first_check(), self.rule.check_every
        return first + ((cycle - first) // every + 1) * every if cycle >= first else first

    def _agrees(self, now: Check, before: list[Check]) -> bool:
        r = self.rule
        if not now.ok or now.width_n > r.max_width_n or len(before) < r.stable_checks:
            return False
        reach = r.drift_share * now.width_n / 2.0
        return all(
            c.ok and c.model == now.model and c.width_n <= r.max_width_n and abs(c.f_inf_n - now.f_inf_n) <= reach
            for c in before
        )


def still_falling(cycles, f_max_n) -> bool:
    """True when the least-squares slope of F_max over these cycles is negative by more than 2 standard errors."""
    v = np.asarray(cycles, dtype=float)
    y = np.asarray(f_max_n, dtype=float)
    ok = np.isfinite(v) & np.isfinite(y)
    v, y = v[ok], y[ok]
    if v.size < 5:
        return True  # too few cycles to tell
    vc = v - v.mean()
    sxx = float(vc @ vc)
    slope = float(vc @ (y - y.mean())) / sxx
    resid = y - y.mean() - slope * vc
    se = math.sqrt(float(resid @ resid) / (v.size - 2) / sxx)
    return slope + 2.0 * se < 0.0


def settle_cycle(cycles, f_max_n, rule: StopRule = StopRule()) -> Settled | None:
    """Where the rule would have stopped a finished trial (None: it would have run every cycle)."""
    tracker = SettleTracker(rule)
    for c, f in zip(np.asarray(cycles).tolist(), np.asarray(f_max_n, dtype=float).tolist()):
        if tracker.add(c, f) is not None:
            return tracker.settled
    return None
