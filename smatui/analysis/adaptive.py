"""Choosing a campaign's next T_SET from the trials so far: bisection on the knee of F_inf against T_SET.

The answer a campaign is after is the maximum-life temperature T*, the lowest T_SET from which hotter trials
no longer gain long-life force (``maxlife.inflection_temperature``: gain beyond max(tolerance, the 95 %
uncertainty of the difference)). T* is always a tested temperature; the true onset lies between T* and the
hottest tested temperature below it: that bracket is what a next trial can narrow. The rule (docs/campaigns.md):

1. Seed: trials at ``seeds_c`` (default 100, 140 and 180 degC, inside the safe range), in that order.
2. Then, from the points (T_SET, F_inf, half-width) of the settled trials:
   * F_inf still rising at the hottest seed: next at hottest + ``step_c``, up to the safe maximum;
   * T* found: the bracket is (hottest tested T below T*, T*], or (safe minimum, T*] when T* is the lowest
     tested; the next trial goes to its midpoint, rounded to 1 degC;
   * done when the bracket is at most ``target_width_c`` wide (or its midpoint is already tested).
3. A campaign also ends when its trial budget is spent.

Each trial halves the bracket, so from 40 degC seed spacing two more trials place T* within 10 degC: five
trials, against the paper grid's fourteen.
"""

from __future__ import annotations

from dataclasses import dataclass

from .maxlife import LongLifePoint, inflection_temperature


@dataclass(frozen=True)
class AdaptiveRule:
    seeds_c: tuple[float, ...] = (100.0, 140.0, 180.0)
    safe_min_c: float = 90.0
    safe_max_c: float = 230.0
    target_width_c: float = 10.0
    step_c: float = 30.0
    max_trials: int = 6

    def __post_init__(self) -> None:
        if not self.safe_min_c < self.safe_max_c:
            raise ValueError("adaptive rule: the safe range needs safe_min_c < safe_max_c")
        if any(not self.safe_min_c <= t <= self.safe_max_c for t in self.seeds_c) or not self.seeds_c:
            raise ValueError(
                f"adaptive rule: seed temperatures {self.seeds_c} must lie in the safe range "
                f"{self.safe_min_c:g}-{self.safe_max_c:g} degC"
            )
        if not self.target_width_c > 0 or self.max_trials < len(self.seeds_c):
            raise ValueError("adaptive rule: target_width_c must be positive and max_trials at least the seeds")

    def to_dict(self) -> dict:
        return {
            "seeds_c": list(self.seeds_c),
            "safe_min_c": self.safe_min_c,
            "safe_max_c": self.safe_max_c,
            "target_width_c": self.target_width_c,
            "step_c": self.step_c,
            "max_trials": self.max_trials,
        }


@dataclass(frozen=True)
class Choice:
    t_set_c: float | None  # None: stop
    why: str
    bracket_c: tuple[float, float] | None = None  # where the onset lies, given the trials so far


def bracket(points: tuple[LongLifePoint, ...], rule: AdaptiveRule) -> tuple[str, tuple[float, float] | None]:
    """('ok', (lo, hi]) around the onset, ('still_rising', None) or ('too_few', None)."""
    lim = inflection_temperature(points)
    if lim.status == "still_rising":
        return "still_rising", None
    if lim.status != "ok":
        return "too_few", None
    below = [p.t_set_c for p in points if p.t_set_c < lim.t_c]
    return "ok", (max(below) if below else rule.safe_min_c, lim.t_c)


def next_temperature(tested_c: list[float], points: tuple[LongLifePoint, ...], rule: AdaptiveRule) -> Choice:
    """The next T_SET by the module's rule. ``tested_c``: every T_SET run so far (settled or not)."""
    tested = {round(t, 1) for t in tested_c}
    for seed in rule.seeds_c:
        if round(seed, 1) not in tested:
            return Choice(seed, f"seed temperature {seed:g} degC")
    status, br = bracket(points, rule)
    spent = len(tested_c) >= rule.max_trials
    budget = Choice(None, f"trial budget of {rule.max_trials} spent", br)
    if status == "still_rising":
        hottest = max(p.t_set_c for p in points)
        if hottest >= rule.safe_max_c:
            return Choice(None, f"F_inf still rises at the safe maximum {rule.safe_max_c:g} degC: no answer below it")
        if spent:
            return budget
        t = min(rule.safe_max_c, hottest + rule.step_c)
        return Choice(t, f"F_inf still rises at {hottest:g} degC: test hotter")
    if status != "ok":
        return Choice(None, "too few settled trials to place the knee: repeat the failed trials")
    lo, hi = br
    if hi - lo <= rule.target_width_c:
        return Choice(None, f"the knee lies in ({lo:g}, {hi:g}] degC, within {rule.target_width_c:g} degC", br)
    if spent:
        return budget
    mid = float(round((lo + hi) / 2.0))
    if round(mid, 1) in tested:
        return Choice(None, f"the knee lies in ({lo:g}, {hi:g}] degC and its midpoint is already tested", br)
    return Choice(mid, f"bisect the knee's bracket ({lo:g}, {hi:g}] degC", br)
