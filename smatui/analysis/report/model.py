"""The fatigue report's data: one trial's per-cycle maxima (``TrialRecord``), its fit, the report over trials,
and the texts that say how the numbers were made (shown by every presentation of the report)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .. import maxlife, maxlife_curve
from ..cycles import OutlierRule, cycle_maxima, maxima_arrays, removed_by_cycle
from ..fits import DecayFit

GENERATORS = ("C1", "C2")  # always present in the JSON; other names found in the data are added
RULES = ("curve", "paper")  # maximum-life temperature: one robust curve (default) or the paper's per-trial rule


@dataclass(frozen=True, eq=False)
class TrialRecord:
    """One fatigue trial's per-cycle maximum force.

    ``removed`` optionally maps cycle -> sample indices the outlier rule removed (for the report).
    """

    session: str
    bundle: str | None
    controller: str
    t_set_c: float
    cycles: np.ndarray
    f_max_n: np.ndarray
    removed: dict[int, tuple[int, ...]] | None = None

    @property
    def n_removed(self) -> int:
        return sum(len(v) for v in (self.removed or {}).values())


CI_TEXT_COVARIANCE = (
    "t-quantile (effective degrees of freedom) × standard error from an AR(1)-aware sandwich covariance of the fit"
)
CI_TEXT_BOOTSTRAP = "t-quantile × SD of c over a parametric AR(1) bootstrap"


def record_from_samples(
    session: str,
    bundle: str | None,
    controller: str,
    t_set_c: float,
    t_s,
    temp_c,
    force_n,
    cycle,
    phase,
    *,
    outliers: OutlierRule = OutlierRule(),
) -> TrialRecord:
    """Glue for a session's samples: per-cycle maxima by the paper's windows, as a TrialRecord."""
    results = cycle_maxima(
        t_s, temp_c, force_n, cycle, phase, controller=controller, t_set_c=t_set_c, outliers=outliers
    )
    cycles, f_max = maxima_arrays(results)
    return TrialRecord(
        session, bundle, controller.strip().upper(), float(t_set_c), cycles, f_max, removed_by_cycle(results)
    )


@dataclass(frozen=True, eq=False)
class TrialAnalysis:
    record: TrialRecord
    fit: DecayFit


@dataclass(frozen=True, eq=False)
class Report:
    trials: list[TrialAnalysis]
    max_life: maxlife.MaxLifeResult  # the chosen rule's answer, in the paper rule's shape
    selection: str
    ci: str
    notes: list[str] = field(default_factory=list)
    rule: str = "paper"
    curve: maxlife_curve.CurveResult | None = None  # rule 'curve': the fitted F_inf curve
    paper: maxlife.MaxLifeResult | None = None  # the paper rule's answer, always, for comparison
    unsettled: tuple[str, ...] = ()  # sessions whose decay has not settled: kept out of the temperature rule

    @property
    def suspect_sessions(self) -> list[str]:
        return [s.session for s in self.curve.suspects] if self.curve is not None else []

    @property
    def recommended_ci_c(self) -> tuple[float, float] | None:
        if self.curve is None or self.max_life.recommended_c is None:
            return None
        return self.curve.ci_c


def fit_settled(fit) -> bool:
    """A fit that may feed the temperature rule: a finite F_inf and, when the fit says so, a settled decay.

    Uses the fit's ``settled`` flag when it has one, else its ``status`` ('ok' is settled); a fit with
    neither counts as settled.
    """
    f_inf = getattr(fit, "f_inf_n", None)
    if f_inf is None or not math.isfinite(f_inf):
        return False
    flag = getattr(fit, "settled", None)
    if flag is not None:
        return bool(flag)
    return getattr(fit, "status", "ok") == "ok"


def _half_width(fit) -> float:
    ci = getattr(fit, "f_inf_ci_n", None)
    if not ci:
        return 0.0
    return max(0.0, (ci[1] - ci[0]) / 2.0)


OUTLIER_TEXT = (
    "within each cycle's window, a sample is removed when it lies more than 5 robust standard deviations "
    "(1.4826 x MAD, at least 0.01 N) from the rolling median of 7 samples; the worst is removed first and the "
    "rule repeated; two or more consecutive samples on one side within 50 % of the median force are a short "
    "peak and kept (smatui.analysis.cycles.OutlierRule)."
)
CYCLE_OUTLIER_TEXT = (
    "a cycle is left out of the decay fit when its F_max lies more than 5 robust standard deviations "
    "(1.4826 x MAD of the residuals, at least the cycle-to-cycle noise and 0.005 N) from a Cauchy-loss "
    "robust decay fit; if more than 15 % of the cycles would be left out, none is and the trial is "
    "'not_a_decay' (smatui.analysis.fit_outliers)."
)
STATUS_TEXT = (
    "Fit status: 'ok' (settled: the fitted decay still to come is within 2 % of F_inf and its 95 % bound "
    "within 5 %, no drift of the last third away from the fit, 95 % half-width within 5 % of F_inf); "
    "'unfinished' (rate at its bound, decay still running, or the tail drifting: more cycles needed); "
    "'no_plateau' (a trend that does not flatten); 'imprecise' (interval wider than 5 %); 'not_a_decay'; "
    "'too_few_cycles'; 'no_convergence'. Only 'ok' trials feed the temperature rule."
)

SELECTION_TEXT = {
    "rmse": "lower RMSE (the paper's rule)",
    "aicc": "lower AICc (penalises the double model's two extra parameters)",
}
CURVE_RULE_TEXT = (
    "Maximum-life temperature (rule 'curve'): one curve F_inf = P*expit((T-m)/w) - s*d*softplus((T-k)/d) "
    "(rise, plateau, fall; d = {d:g} degC) fitted to every settled trial of both generators with a robust "
    "loss ({loss}), each trial weighted by 1/sqrt(se^2 + {tau:g}^2 N^2) from its 95 % interval; "
    "recommended: the lowest T_SET from which no hotter T_SET on the curve gains more than "
    "max({abs:g} N, {rel:g} % of the curve's highest F_inf); 95 % interval from {nboot} parametric-bootstrap "
    "refits; trials more than {z:g} robust sigmas off the curve are suspects worth repeating."
)
RULE_TEXT = (
    "Maximum-life temperature: for each generator, the lowest T_SET that no higher T_SET improves on by "
    "more than max(tolerance, 95 % uncertainty of the difference), tolerance = max({abs:g} N, {rel:g} % of "
    "the largest F_inf); a generator still rising at its highest T_SET has none. Recommended: the lower of "
    "the generators' points."
)
