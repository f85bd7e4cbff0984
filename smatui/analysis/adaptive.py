"""Choosing a campaign's next T_SET from the trials so far, until the recommended temperature is known.

The answer a campaign is after is the report's recommended maximum-life temperature with its 95 % interval
(``analysis.report``, rule ``curve``: one curve of F_inf against T_SET, which needs at least
``maxlife_curve.MIN_TRIALS`` settled trials at ``MIN_TEMPS`` temperatures). The rule (docs/campaigns.md):

1. Seed: trials at ``seeds_c`` (default 100, 115, 130, 145 and 160 degC, inside the safe range), in that
   order. The report's curve needs five settled trials before it has an interval to narrow, so the first
   five are a space-filling design over the range where the paper found the long-life force to level off,
   evenly spaced, not chosen one by one: single trials differ from bundle to bundle by about
   ``BUNDLE_SCATTER_N``, which is as much as the rise between neighbouring temperatures, so bisecting on
   them misplaced the knee (on the simulated plant, seeds 100, 130, 160 degC and two bisections met the
   issue's goal in 8 of 10 bundle draws; the even five met it in 30 of 30, docs/campaigns.md).
2. Done when the report recommends a temperature whose 95 % interval is at most ``target_width_c`` wide.
3. Otherwise, while the trial budget ``max_trials`` lasts:
   a. the report recommends a temperature, but its interval is too wide: the next trial goes to the middle
      of the widest stretch of the interval that no trial has tested (a point there pins the curve where
      the answer is read off it);
   b. no recommendation yet (too few settled trials, a curve that still rises...): the knee is bracketed
      with every trial whose decay fit converged, settled or not (``maxlife.inflection_temperature``, the
      paper's per-trial comparison; a rough F_inf is good enough to choose where to look):
      * F_inf still rising at the hottest trial, by more than the bundle-to-bundle scatter
        (``rise_is_real``), or the report's curve still rising: next at hottest + ``step_c``, up to the
        safe maximum; a smaller step at the top only means the knee lies below the hottest trial;
      * knee found: the bracket is (hottest tested T below T*, T*] (or (safe minimum, T*]), and the next
        trial goes to its middle;
      * a bracket already tested to ``min_spacing_c``, or no bracket: the widest untested stretch of the
        tested range (more settled trials at more temperatures are what the curve lacks).
   Temperatures are rounded to 1 degC, and never closer than ``min_spacing_c`` to a tested one.
4. The campaign ends with no answer when the budget is spent, or when no temperature is left to test.

Before any of that, a trial that has just run its planned cycles without its decay settling (fit status
'unfinished' or 'imprecise') runs on with the same bundle, once, for up to ``max_extension_share`` more
cycles (``extension_cycles``), under its own end-of-test rule (``stopping.extension_rule``) that ends it
once the fit settles: a few more cycles of a bundle already on the rig cost far less than a fresh trial,
and an unsettled trial gives the curve nothing. This is the first thing checked after a trial, so on a real
rig the bundle has not been swapped.

On the simulated plant the five seeds alone usually give the answer within its target
(benchmarks/campaign_savings.py); the rest of the rule is for a wire whose curve does not level off there.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..core import limits
from .maxlife import BUNDLE_SCATTER_N, LongLifePoint, gains, inflection_temperature, tolerance_n

# Each number of the rule and its range in core.limits.
_RULE_LIMITS = {
    "safe_min_c": "t_set_c",
    "safe_max_c": "t_set_c",
    "target_width_c": "span_c",
    "step_c": "span_c",
    "min_spacing_c": "span_c",
    "max_trials": "trials",
    "max_extension_share": "extension_share",
}


@dataclass(frozen=True)
class AdaptiveRule:
    # A space-filling start over the rise and the start of the plateau (see the module docstring).
    seeds_c: tuple[float, ...] = (100.0, 115.0, 130.0, 145.0, 160.0)
    safe_min_c: float = 90.0
    safe_max_c: float = 230.0
    target_width_c: float = 25.0  # the recommended temperature's 95 % interval: as narrow as the paper grid gives
    step_c: float = 30.0
    max_trials: int = 6
    min_spacing_c: float = 5.0  # a new trial at least this far from every tested T_SET
    max_extension_share: float = 0.5  # an unsettled trial may run on by up to this share of the planned cycles

    def __post_init__(self) -> None:
        # Each number against the one table of ranges (a hand-edited plan comes through here); LimitError is a
        # ValueError, so a bad plan reads as unreadable with the reason.
        checked = {
            "seeds_c": tuple(limits.check("t_set_c", t, "adaptive rule: a seed temperature") for t in self.seeds_c)
        }
        for name, limit in _RULE_LIMITS.items():
            checked[name] = limits.check(limit, getattr(self, name), f"adaptive rule: {name}")
        for name, value in checked.items():  # frozen: the checked numbers replace what was given ("5" -> 5.0)
            object.__setattr__(self, name, value)
        if not self.safe_min_c < self.safe_max_c:
            raise ValueError("adaptive rule: the safe range needs safe_min_c < safe_max_c")
        if any(not self.safe_min_c <= t <= self.safe_max_c for t in self.seeds_c) or not self.seeds_c:
            raise ValueError(
                f"adaptive rule: seed temperatures {self.seeds_c} must lie in the safe range "
                f"{self.safe_min_c:g}-{self.safe_max_c:g} degC"
            )
        if self.max_trials < len(self.seeds_c):
            raise ValueError("adaptive rule: max_trials must be at least the number of seed temperatures")
        if not self.min_spacing_c < self.safe_max_c - self.safe_min_c:
            raise ValueError("adaptive rule: min_spacing_c must be smaller than the safe range")

    def to_dict(self) -> dict:
        return {
            "seeds_c": list(self.seeds_c),
            "safe_min_c": self.safe_min_c,
            "safe_max_c": self.safe_max_c,
            "target_width_c": self.target_width_c,
            "step_c": self.step_c,
            "max_trials": self.max_trials,
            "min_spacing_c": self.min_spacing_c,
            "max_extension_share": self.max_extension_share,
        }


@dataclass(frozen=True)
class Answer:
    """What the report says so far: the recommended temperature and its 95 % interval, or why there is none."""

    recommended_c: float | None
    ci_c: tuple[float, float] | None
    message: str = ""
    status: str = ""  # the curve rule's status ('ok', 'still_rising', 'too_few_trials', ...), '' when unknown

    @property
    def width_c(self) -> float | None:
        return None if self.ci_c is None else self.ci_c[1] - self.ci_c[0]


NO_ANSWER = Answer(None, None, "no finished trial yet")


@dataclass(frozen=True)
class Choice:
    t_set_c: float | None  # None: stop
    why: str
    bracket_c: tuple[float, float] | None = None  # where the answer lies, given the trials so far
    done: bool = False  # True: stopped because the answer is known (not for lack of budget or room)


def extension_cycles(cycles_done: int, planned_cycles: int, plan_cycles: int, rule: AdaptiveRule) -> int | None:
    """The most cycles a trial that ended unsettled may run to, or None (not extendable).

    Only a trial that ran its plan's cycles and was not extended before. It runs on under the extension's
    end-of-test rule (``stopping.extension_rule``), which ends it as soon as its decay fit settles, so this is
    a ceiling, not a target. The decay fit's own estimate of the cycles still needed is not used: it
    extrapolates the slow term it cannot yet pin, and on the simulated plant it asked for 50-150 more cycles
    where 5-25 settled the fit (docs/campaigns.md)."""
    if rule.max_extension_share <= 0 or planned_cycles != plan_cycles or cycles_done < plan_cycles:
        return None
    total = int(plan_cycles * (1.0 + rule.max_extension_share))
    return total if total > cycles_done else None


def rise_is_real(lower: LongLifePoint, upper: LongLifePoint, points: tuple[LongLifePoint, ...]) -> bool:
    """True when ``upper`` gains on ``lower`` by more than the paper rule's tolerance and than the two trials'
    intervals with the bundle-to-bundle scatter added: fresh bundles at one temperature differ by about
    ``BUNDLE_SCATTER_N``, which a single trial's interval does not hold."""
    return gains(lower, upper, tolerance_n(points), 1.96 * BUNDLE_SCATTER_N)


def bracket(points: tuple[LongLifePoint, ...], rule: AdaptiveRule) -> tuple[str, tuple[float, float] | None]:
    """('ok', (lo, hi]) around the knee, ('still_rising', None) or ('too_few', None).

    The paper's per-trial comparison (``maxlife.inflection_temperature``) places the knee. Whether F_inf still
    rises at the hottest trial, which sends the next one hotter, is asked once more with the bundle scatter
    (``rise_is_real``): a smaller step at the top is no sign of a rise. On the simulated plant 160 degC read
    0.05-0.07 N above 130 degC in 2 of 10 bundle draws, and the trial then sent to 190 degC told the curve
    nothing about the knee at 122 degC. The knee is then looked for below the hottest trial.
    """
    pts = tuple(sorted(points, key=lambda p: p.t_set_c))
    lim = inflection_temperature(pts)
    if lim.status == "still_rising" and len(pts) >= 3 and not rise_is_real(pts[-2], pts[-1], pts):
        pts = pts[:-1]
        lim = inflection_temperature(pts)
        if lim.status == "still_rising":  # on the plateau by the second hottest, within the scatter
            return "ok", (pts[-2].t_set_c, pts[-1].t_set_c)
    if lim.status == "still_rising":
        return "still_rising", None
    if lim.status != "ok":
        return "too_few", None
    below = [p.t_set_c for p in pts if p.t_set_c < lim.t_c]
    return "ok", (max(below) if below else rule.safe_min_c, lim.t_c)


def widest_gap(lo: float, hi: float, tested: set[float], rule: AdaptiveRule) -> float | None:
    """The middle of the widest stretch of [lo, hi] (inside the safe range) that no trial has tested, at least
    ``min_spacing_c`` from every tested T_SET; None when there is no such stretch. Untested ends may be chosen."""
    lo, hi = max(lo, rule.safe_min_c), min(hi, rule.safe_max_c)
    if hi < lo:
        return None
    edges = sorted({lo, hi, *(t for t in tested if lo < t < hi)})
    stretches = [(b - a, float(round((a + b) / 2.0))) for a, b in zip(edges, edges[1:])] or [(0.0, float(round(lo)))]
    for _width, mid in sorted(stretches, reverse=True):
        if all(abs(mid - t) >= rule.min_spacing_c for t in tested):
            return mid
    return None


def next_temperature(
    tested_c: list[float],
    points: tuple[LongLifePoint, ...],
    rule: AdaptiveRule,
    answer: Answer = NO_ANSWER,
) -> Choice:
    """The next T_SET by the module's rule.

    ``tested_c``: every T_SET run so far (settled or not); ``points``: (T_SET, F_inf, half-width) of the trials
    whose decay fit converged, settled or not; ``answer``: the report's recommendation so far.
    """
    tested = {round(t, 1) for t in tested_c}
    for seed in rule.seeds_c:
        if round(seed, 1) not in tested:
            return Choice(seed, f"seed temperature {seed:g} degC")
    if answer.recommended_c is not None and answer.width_c is not None and answer.width_c <= rule.target_width_c:
        lo, hi = answer.ci_c
        return Choice(
            None,
            f"the recommended temperature {answer.recommended_c:g} degC [{lo:g}, {hi:g}] is known to within "
            f"{rule.target_width_c:g} degC",
            answer.ci_c,
            done=True,
        )
    if len(tested_c) >= rule.max_trials:
        what = (
            f"its interval [{answer.ci_c[0]:g}, {answer.ci_c[1]:g}] degC is still wider than "
            f"{rule.target_width_c:g} degC"
            if answer.recommended_c is not None and answer.ci_c
            else "no recommendation yet"
        )
        return Choice(None, f"trial budget of {rule.max_trials} spent: {what}", answer.ci_c)
    if answer.recommended_c is not None and answer.ci_c is not None:
        lo, hi = answer.ci_c
        t = widest_gap(lo, hi, tested, rule)
        if t is not None:
            return Choice(
                t, f"narrow the recommendation's interval [{lo:g}, {hi:g}] degC where it is untested", (lo, hi)
            )
    status, br = bracket(points, rule)
    if answer.status == "still_rising":  # the report's curve itself: no plateau yet over the tested range
        status = "still_rising"
    if status == "still_rising":
        hottest = max([p.t_set_c for p in points] or tested_c)
        if hottest >= rule.safe_max_c:
            return Choice(None, f"F_inf still rises at the safe maximum {rule.safe_max_c:g} degC: no answer below it")
        t = min(rule.safe_max_c, hottest + rule.step_c)
        if all(abs(t - x) >= rule.min_spacing_c for x in tested):
            return Choice(t, f"F_inf still rises at {hottest:g} degC: test hotter")
    if status == "ok":
        t = widest_gap(br[0], br[1], tested, rule)
        if t is not None:
            return Choice(t, f"bisect the knee's bracket ({br[0]:g}, {br[1]:g}] degC", br)
    # The curve lacks settled trials at enough temperatures: fill the widest untested stretch of the range tried.
    t = widest_gap(min(tested), max(tested), tested, rule)
    if t is not None:
        return Choice(t, f"the curve needs more settled trials ({answer.message or 'no answer yet'}): fill the gap", br)
    return Choice(None, f"no temperature left to test {rule.min_spacing_c:g} degC from the others", br)
