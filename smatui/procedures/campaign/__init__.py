"""A campaign: the trials that answer "which T_SET gives the longest life", planned, run and resumed.

The plan is a TOML file in the sessions folder (``<sessions>/<NAME>.campaign.toml``): the trials in order,
the bundle each needs and the seed of the simulated bundles' draws. The trials' sessions go to
``<sessions>/<NAME>/`` with names ``tNN_<controller>_<T>C.h5`` (resumed pieces ``..._r1.h5``, ``_r2``...).
What has been done is never stored twice: the status is read from those session files, so a campaign killed
at any point goes on where it stopped (a trial cut short resumes at its next cycle, ``procedures.resume``).

Adaptive campaigns (``adaptive = true``) hold only the trials chosen so far; after each trial the next T_SET
comes from ``analysis.adaptive`` and is appended to the plan. They stop every trial once F_inf has settled
(``analysis.stopping``).

On the simulated rig the campaign runs every trial it can (independent grid trials in parallel worker
processes); on a real rig it runs one trial and stops for the hot swap: "fit bundle X next".
"""

from __future__ import annotations

import math
import os
import tempfile
import tomllib
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path

from ...analysis import maxlife
from ...analysis.adaptive import AdaptiveRule, Answer, extension_cycles, next_temperature
from ...analysis.stopping import StopRule, extension_rule
from ...control.generators import CONTROLLERS, make_generator
from ...control.listener import RunListener
from ...core import limits
from ...store.locks import campaign_in_use
from ...store.session import SessionError, check_plain_name, read_session
from ...store.toml_write import dumps
from ..fatigue import TrialError, TrialOptions, TrialSpec, run_trial
from ..resume import resume_point, run_resumed_trial

PLAN_FORMAT = "smatui-campaign"
PLAN_VERSION = 1
PLAN_SUFFIX = ".campaign.toml"
PAPER_GRID = (
    ("C1", (100.0, 118.0, 130.0, 140.0, 160.0, 175.0, 200.0, 230.0)),
    ("C2", (100.0, 120.0, 140.0, 160.0, 190.0, 220.0)),
)


class CampaignError(TrialError):
    """A campaign cannot be planned, read or run as asked (exit status 2 on the CLI)."""


@dataclass
class PlannedTrial:
    index: int  # 1-based order
    controller: str
    t_set_c: float
    bundle: str
    chosen_by: str = "plan"  # 'plan', or 'adaptive' with the reason in ``why``
    why: str = ""
    cycles: int | None = None  # this trial's cycles when an adaptive campaign extended it (None: the plan's)
    extended_why: str = ""

    def planned_cycles(self, plan_cycles: int) -> int:
        return plan_cycles if self.cycles is None else self.cycles

    def stem(self) -> str:
        return f"t{self.index:02d}_{self.controller}_{self.t_set_c:g}C"


@dataclass
class CampaignPlan:
    name: str
    cycles: int = 100
    seed: int = 0
    adaptive: bool = False
    stop_when_settled: bool = False
    controllers: list[str] = field(default_factory=lambda: list(CONTROLLERS))
    grid: str = "paper"
    trials: list[PlannedTrial] = field(default_factory=list)
    created_utc: str = ""
    rule: AdaptiveRule = field(default_factory=AdaptiveRule)

    def bundle_for(self, index: int, controller: str, t_set_c: float) -> str:
        return check_plain_name(f"{self.name}-{index:02d}-{controller}-{t_set_c:g}")

    def add_trial(self, controller: str, t_set_c: float, chosen_by: str = "plan", why: str = "") -> PlannedTrial:
        i = len(self.trials) + 1
        trial = PlannedTrial(i, controller, float(t_set_c), self.bundle_for(i, controller, t_set_c), chosen_by, why)
        self.trials.append(trial)
        return trial

    def stop_rule(self) -> StopRule | None:
        return StopRule() if self.stop_when_settled else None

    def to_doc(self) -> dict:
        rule = self.rule.to_dict()
        return {
            "format": PLAN_FORMAT,
            "format_version": PLAN_VERSION,
            "name": self.name,
            "created_utc": self.created_utc,
            "cycles": self.cycles,
            "seed": self.seed,
            "adaptive": self.adaptive,
            "stop_when_settled": self.stop_when_settled,
            "controllers": list(self.controllers),
            "grid": self.grid,
            **{f"adaptive_{k}": v for k, v in rule.items()},
            "trial": [
                {
                    "index": t.index,
                    "controller": t.controller,
                    "t_set_c": t.t_set_c,
                    "bundle": t.bundle,
                    "chosen_by": t.chosen_by,
                    "why": t.why,
                    **({"cycles": t.cycles, "extended_why": t.extended_why} if t.cycles is not None else {}),
                }
                for t in self.trials
            ],
        }

    @classmethod
    def from_doc(cls, doc: dict) -> CampaignPlan:
        if doc.get("format") != PLAN_FORMAT:
            raise CampaignError(f'not a smatui campaign plan (no format = "{PLAN_FORMAT}")')
        if int(doc.get("format_version", 0)) > PLAN_VERSION:
            raise CampaignError(
                f"campaign plan format {doc['format_version']} is newer than this smatui: upgrade smatui"
            )
        rule_keys = AdaptiveRule.__dataclass_fields__
        rule = {k[len("adaptive_") :]: v for k, v in doc.items() if k.startswith("adaptive_") and k[9:] in rule_keys}
        if "seeds_c" in rule:
            if not isinstance(rule["seeds_c"], list):
                raise CampaignError(
                    "the plan's adaptive_seeds_c must be a list of temperatures, e.g. [100, 115, 130, 145, 160]"
                )
            rule["seeds_c"] = tuple(rule["seeds_c"])  # each checked against its range by AdaptiveRule
        trials = [
            PlannedTrial(
                int(t["index"]),
                str(t["controller"]),
                limits.check("t_set_c", t["t_set_c"], f"trial {t.get('index', '?')}'s t_set_c"),
                str(t["bundle"]),
                str(t.get("chosen_by", "plan")),
                str(t.get("why", "")),
                limits.check("cycles", t["cycles"], f"trial {t.get('index', '?')}'s cycles")
                if t.get("cycles") is not None
                else None,
                str(t.get("extended_why", "")),
            )
            for t in doc.get("trial", [])
        ]
        return cls(
            name=str(doc["name"]),
            cycles=limits.check("cycles", doc["cycles"], "the plan's cycles"),
            seed=limits.check("seed", doc["seed"], "the plan's seed"),
            adaptive=bool(doc["adaptive"]),
            stop_when_settled=bool(doc.get("stop_when_settled", doc["adaptive"])),
            controllers=[str(c) for c in doc.get("controllers", CONTROLLERS)],
            grid=str(doc.get("grid", "")),
            trials=trials,
            created_utc=str(doc.get("created_utc", "")),
            rule=AdaptiveRule(**rule),
        )


# --- plan files ------------------------------------------------------------------------------------------
def plan_path(sessions_dir: str | os.PathLike, name: str) -> Path:
    return Path(sessions_dir) / f"{name}{PLAN_SUFFIX}"


def trial_dir(sessions_dir: str | os.PathLike, name: str) -> Path:
    return Path(sessions_dir) / name


def parse_grid(grid: str, controllers: list[str]) -> list[tuple[str, float]]:
    """(controller, T_SET) pairs: 'paper' is the paper's 14 trials; 'T1,T2,...' runs each T on each controller."""
    if grid == "paper":
        return [(c, t) for c, temps in PAPER_GRID if c in controllers for t in temps]
    try:
        temps = [float(x) for x in grid.split(",") if x.strip()]
    except ValueError:
        raise CampaignError(f"--grid takes 'paper' or temperatures like 100,140,180, not '{grid}'") from None
    if not temps:
        raise CampaignError("--grid needs at least one temperature")
    try:  # before any trial is named after its temperature
        temps = [limits.check("t_set_c", t, "--grid temperature") for t in temps]
    except limits.LimitError as exc:
        raise CampaignError(str(exc)) from None
    return [(c, t) for c in controllers for t in temps]


def new_campaign(
    name: str,
    sessions_dir,
    *,
    grid: str = "paper",
    controllers=CONTROLLERS,
    cycles: int = 100,
    adaptive: bool = False,
    seed: int = 0,
    stop_when_settled: bool | None = None,
    rule: AdaptiveRule | None = None,
) -> CampaignPlan:
    """Write a new plan (refusing to overwrite one) and return it."""
    try:
        check_plain_name(name, "campaign name")
    except SessionError as exc:
        raise CampaignError(str(exc)) from None
    controllers = [c.strip().upper() for c in controllers]
    bad = [c for c in controllers if c not in CONTROLLERS]
    if bad or not controllers:
        raise CampaignError(f"unknown controller {', '.join(bad) or '(none)'}: use C1, C2 or C1,C2")
    try:  # the one table of ranges the CLI, the TUI and the importers share
        cycles = limits.check("cycles", cycles, "cycles")
        seed = limits.check("seed", seed, "seed")
    except limits.LimitError as exc:
        raise CampaignError(str(exc)) from None
    path = plan_path(sessions_dir, name)
    if path.exists():
        raise CampaignError(f"campaign {name} already exists ({path}): choose another name, or run it")
    plan = CampaignPlan(
        name=name,
        cycles=cycles,
        seed=seed,
        adaptive=adaptive,
        stop_when_settled=adaptive if stop_when_settled is None else stop_when_settled,
        controllers=controllers,
        grid="adaptive" if adaptive else grid,
        created_utc=datetime.now(UTC).isoformat(timespec="seconds"),
        rule=rule or AdaptiveRule(),
    )
    if not adaptive:
        for controller, t in parse_grid(grid, controllers):
            plan.add_trial(controller, t)
    for t in plan.trials:
        TrialSpec(t.controller, t.t_set_c, cycles, t.bundle).validate()
    save_plan(plan, sessions_dir)
    return plan


def save_plan(plan: CampaignPlan, sessions_dir) -> Path:
    """Write the plan atomically (a crash mid-write leaves the old plan)."""
    path = plan_path(sessions_dir, plan.name)
    text = "# smatui campaign plan: edit with care; trial sessions are in ./" + plan.name + "/\n" + dumps(plan.to_doc())
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{plan.name}-", suffix=".toml")
    except OSError as exc:
        raise CampaignError(
            f"cannot write the campaign plan {path} ({exc.strerror or exc}): check the folder"
        ) from None
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:  # a full disk, most likely: the plan before this write is still the one on disk
        Path(tmp).unlink(missing_ok=True)
        raise CampaignError(
            f"cannot write the campaign plan {path} ({exc.strerror or exc}): free some space, then run the "
            "campaign again; the plan as it was before is unchanged"
        ) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_plan(sessions_dir, name: str) -> CampaignPlan:
    path = plan_path(sessions_dir, name)
    if not path.is_file():
        raise CampaignError(f"no campaign {name} in {Path(sessions_dir)}: create it with 'smatui campaign new {name}'")
    try:
        return CampaignPlan.from_doc(tomllib.loads(path.read_text()))
    except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError) as exc:
        raise CampaignError(f"campaign plan {path} is unreadable ({exc}): restore it or start a new campaign") from None


# --- status ----------------------------------------------------------------------------------------------
@dataclass
class TrialStatus:
    trial: PlannedTrial
    # 'planned', 'done', 'extended' (ran its cycles unsettled; an adaptive campaign runs it on), 'damaged' (a
    # piece cannot be read; ``reason`` says why), or the last piece's status: 'running' (or killed), 'aborted', 'fault'
    state: str
    sessions: list[Path]
    cycles_completed: int = 0
    stopped_early: bool = False
    rig_s: float = 0.0
    reason: str = ""
    cycles_planned: int = 0

    def to_json(self) -> dict:
        return {
            "index": self.trial.index,
            "session": str(self.sessions[0]) if self.sessions else None,
            "sessions": [str(p) for p in self.sessions],
            "controller": self.trial.controller,
            "t_set_c": self.trial.t_set_c,
            "bundle": self.trial.bundle,
            "state": self.state,
            "cycles_completed": self.cycles_completed,
            "cycles_planned": self.cycles_planned,  # more than the plan's when an adaptive campaign ran it on
            "stopped_early": self.stopped_early,
            "rig_s": round(self.rig_s, 1),
            "chosen_by": self.trial.chosen_by,
            "why": self.trial.why,
        }


def _pieces(folder: Path, trial: PlannedTrial) -> list[Path]:
    first = folder / f"{trial.stem()}.h5"
    if not first.exists():
        return []
    pieces, k = [first], 1
    while (folder / f"{trial.stem()}_r{k}.h5").exists():
        pieces.append(folder / f"{trial.stem()}_r{k}.h5")
        k += 1
    return pieces


def next_piece_path(sessions_dir, plan: CampaignPlan, trial: PlannedTrial) -> Path:
    folder = trial_dir(sessions_dir, plan.name)
    n = len(_pieces(folder, trial))
    return folder / (f"{trial.stem()}.h5" if n == 0 else f"{trial.stem()}_r{n}.h5")


@dataclass(frozen=True)
class _Piece:
    status: str
    cycles: int  # the trial's cycles completed up to the end of this piece
    rig_s: float
    settled: bool
    reason: str


_PIECES: dict[tuple, _Piece] = {}  # (path, mtime, size) -> summary: a finished file is read once per process


def _piece(path: Path) -> _Piece:
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    hit = _PIECES.get(key)
    if hit is not None:
        return hit
    s = read_session(path)
    offset = int(s.meta("cycle_offset", 0))
    # A dead writer's last partial cycle does not count: the resumed piece runs it again.
    done = int(s.cycles["cycle"].max()) if len(s.cycles) else 0
    ends = [e["message"] for e in s.events if e["kind"] == "end"]
    piece = _Piece(
        s.status,
        offset + done,
        float(s.samples["t_s"][-1]) if len(s.samples) else 0.0,
        any(e["kind"] == "settled" for e in s.events),
        ends[-1] if ends else "no end recorded: the run was killed or is still going",
    )
    if s.status != "running":
        _PIECES[key] = piece
    return piece


def trial_status(sessions_dir, plan: CampaignPlan, trial: PlannedTrial) -> TrialStatus:
    pieces = _pieces(trial_dir(sessions_dir, plan.name), trial)
    if not pieces:
        return TrialStatus(trial, "planned", [], cycles_planned=trial.planned_cycles(plan.cycles))
    try:
        summaries = [_piece(p) for p in pieces]
    except (SessionError, OSError) as exc:  # truncated, overwritten, unreadable: its cycles cannot be counted
        return TrialStatus(trial, "damaged", pieces, reason=str(exc), cycles_planned=trial.planned_cycles(plan.cycles))
    last = summaries[-1]
    settled = any(p.settled for p in summaries)
    done = last.status == "completed" and (settled or last.cycles >= trial.planned_cycles(plan.cycles))
    return TrialStatus(
        trial,
        "done" if done else ("extended" if last.status == "completed" else last.status),
        pieces,
        last.cycles,
        settled,
        sum(p.rig_s for p in summaries),
        last.reason,
        trial.planned_cycles(plan.cycles),
    )


def expected_trial_s(controller: str, t_set_c: float, cycles: int) -> float:
    return cycles * make_generator(controller, t_set_c, cycles).expected_cycle_s()


@dataclass
class CampaignStatus:
    plan: CampaignPlan
    trials: list[TrialStatus]
    next_trial: PlannedTrial | None
    next_why: str
    rig_s_spent: float
    rig_s_left: float
    recommended_c: float | None
    recommended_ci_c: tuple[float, float] | None
    recommendation: str
    points: dict = field(default_factory=dict)  # controller -> [(T_SET, F_inf, half-width)]

    @property
    def done(self) -> list[TrialStatus]:
        return [t for t in self.trials if t.state == "done"]

    @property
    def running(self) -> list[TrialStatus]:
        return [t for t in self.trials if t.state not in ("done", "planned")]

    @property
    def finished(self) -> bool:
        return self.next_trial is None and not self.running

    @property
    def next_is_damaged(self) -> bool:
        """The next trial's session cannot be read: nothing runs until it is restored or moved aside."""
        n = self.next_trial
        return n is not None and n.index <= len(self.trials) and self.trials[n.index - 1].state == "damaged"

    def damaged_line(self) -> str:
        n = self.next_trial
        return f"next: restore trial {n.index}'s session, or move it aside ({self.next_why})"

    @property
    def next_keeps_bundle(self) -> bool:
        """The next trial goes on with a bundle already run (a resumed or extended trial): no hot swap."""
        n = self.next_trial
        if n is None or n.index > len(self.trials):
            return False
        return bool(self.trials[n.index - 1].sessions) and not self.next_is_damaged

    def next_line(self) -> str:
        """What the technician does next, in one line."""
        n = self.next_trial
        if n is None:
            return f"next: nothing ({self.next_why})"
        if self.next_is_damaged:
            return self.damaged_line()
        if self.next_keeps_bundle:
            return (
                f"next: keep bundle {n.bundle} on the rig and run trial {n.index} on "
                f"({n.controller} at {n.t_set_c:g} degC; {self.next_why})"
            )
        return f"next: fit a fresh bundle {n.bundle} for {n.controller} at {n.t_set_c:g} degC ({self.next_why})"

    def to_json(self) -> dict:
        nxt = self.next_trial
        return {
            "campaign": self.plan.name,
            "adaptive": self.plan.adaptive,
            "cycles": self.plan.cycles,
            "seed": self.plan.seed,
            "trials": [t.to_json() for t in self.trials],
            "done": [t.trial.index for t in self.done],
            "running": [t.trial.index for t in self.running],
            "next": None
            if nxt is None
            else {
                "index": nxt.index,
                "controller": nxt.controller,
                "t_set_c": nxt.t_set_c,
                "bundle": nxt.bundle,
                "why": self.next_why,
                "keeps_bundle": self.next_keeps_bundle,
                "cycles_planned": nxt.planned_cycles(self.plan.cycles),
            },
            "next_why": self.next_why,
            "finished": self.finished,
            "rig_s_spent": round(self.rig_s_spent, 1),
            "rig_s_left": round(self.rig_s_left, 1),
            "rig_hours": round(self.rig_s_spent / 3600.0, 3),
            "rig_hours_left": round(self.rig_s_left / 3600.0, 3),
            "recommended_c": self.recommended_c,
            "recommended_ci_c": list(self.recommended_ci_c) if self.recommended_ci_c else None,
            "recommendation": self.recommendation,
            "points": {g: [list(p) for p in pts] for g, pts in self.points.items()},
        }


ROUGH_FIT_STATUSES = ("ok", "unfinished", "imprecise")  # a converged decay fit: good enough to choose where to look
EXTENDABLE_FIT_STATUSES = ("unfinished", "imprecise")  # more cycles of the same bundle can settle these


@dataclass(frozen=True)
class _Analysis:
    report: object | None  # analysis.report.Report over the done trials
    points: dict  # controller -> [(T_SET, F_inf, half-width)] of the settled trials (the report's points)
    rough: dict  # the same for every trial whose decay fit converged, settled or not (adaptive choices)
    fits: dict = field(default_factory=dict)  # the trial's first session (str) -> its DecayFit


def _analysis(sessions_dir, plan: CampaignPlan, statuses: list[TrialStatus]) -> _Analysis:
    """The report over the campaign's finished trials, with its points per generator."""
    from ...analysis.report import analyse
    from ...analysis.sessions import load_trials

    paths = [p for t in statuses if t.state == "done" for p in t.sessions]
    if not paths:
        return _Analysis(None, {}, {})
    trials, _skipped, _others = load_trials(paths)
    report = analyse(trials)
    points, rough = {}, {}
    fits = {str(ta.record.session): ta.fit for ta in report.trials}
    for ta in report.trials:
        fit = ta.fit
        if fit.status not in ROUGH_FIT_STATUSES or fit.f_inf_n is None or not fit.f_inf_ci_n:
            continue
        lo, hi = fit.f_inf_ci_n
        if not all(math.isfinite(x) for x in (fit.f_inf_n, lo, hi)):
            continue
        point = (ta.record.t_set_c, fit.f_inf_n, (hi - lo) / 2.0)
        rough.setdefault(ta.record.controller, []).append(point)
        if fit.ok:
            points.setdefault(ta.record.controller, []).append(point)
    return _Analysis(report, {g: sorted(v) for g, v in points.items()}, {g: sorted(v) for g, v in rough.items()}, fits)


def _long_life_points(points: list) -> tuple[maxlife.LongLifePoint, ...]:
    return maxlife.long_life_points(
        [p[0] for p in points], [p[1] for p in points], [(p[1] - p[2], p[1] + p[2]) for p in points]
    )


def adaptive_controller(plan: CampaignPlan, t_set_c: float) -> str:
    """The generator of an adaptive campaign's trials: the allowed one with the shorter expected cycle."""
    return min(plan.controllers, key=lambda c: make_generator(c, t_set_c, 1).expected_cycle_s())


def campaign_status(
    sessions_dir, plan: CampaignPlan, *, choose_next: bool = True, analyse: bool = True
) -> CampaignStatus:
    """Where the campaign stands; ``analyse=False`` skips the fits (no recommendation; adaptive choices need them)."""
    statuses = [trial_status(sessions_dir, plan, t) for t in plan.trials]
    an = _analysis(sessions_dir, plan, statuses) if analyse or plan.adaptive else _Analysis(None, {}, {})
    report = an.report
    if report is None:
        answer = Answer(None, None, "no finished trial yet" if analyse or plan.adaptive else "not analysed")
    else:
        ci = report.recommended_ci_c
        answer = Answer(
            report.max_life.recommended_c,
            tuple(float(x) for x in ci) if ci else None,
            report.max_life.message,
            report.curve.status if report.curve is not None else "",
        )
    pending = [s for s in statuses if s.state != "done"]
    nxt, why = (pending[0].trial, _pending_why(pending[0])) if pending else (None, "every planned trial is done")
    if nxt is None and plan.adaptive and choose_next:
        gen = adaptive_controller(plan, plan.rule.seeds_c[0])
        tested = [t.t_set_c for t in plan.trials]
        choice = next_temperature(tested, _long_life_points(an.rough.get(gen, [])), plan.rule, answer)
        why = choice.why
        extended = None if choice.done else _extension(plan, statuses[-1] if statuses else None, an)
        if extended is not None:
            nxt, why = extended, extended.extended_why
        elif choice.t_set_c is not None:
            ctrl = adaptive_controller(plan, choice.t_set_c)
            nxt = PlannedTrial(
                len(plan.trials) + 1,
                ctrl,
                choice.t_set_c,
                plan.bundle_for(len(plan.trials) + 1, ctrl, choice.t_set_c),
                "adaptive",
                choice.why,
            )
    spent = sum(s.rig_s for s in statuses)
    left = sum(
        expected_trial_s(s.trial.controller, s.trial.t_set_c, s.cycles_planned - s.cycles_completed)
        for s in pending
        if s.cycles_completed < s.cycles_planned
    )
    if nxt is not None and not pending:
        done_before = statuses[nxt.index - 1].cycles_completed if nxt.index <= len(statuses) else 0
        left += expected_trial_s(nxt.controller, nxt.t_set_c, nxt.planned_cycles(plan.cycles) - done_before)
    return CampaignStatus(
        plan, statuses, nxt, why, spent, left, answer.recommended_c, answer.ci_c, answer.message, an.points
    )


def _pending_why(st: TrialStatus) -> str:
    if st.state == "damaged":
        return f"its session cannot be read: {st.reason}"
    if st.state == "extended":
        return st.trial.extended_why or "run on: its decay had not settled"
    return "resume where it stopped" if st.sessions else "next in the plan"


def _extension(plan: CampaignPlan, last: TrialStatus | None, an: _Analysis) -> PlannedTrial | None:
    """The campaign's last trial, run on for more cycles, when it just ended unsettled and can (adaptive rule)."""
    if last is None or last.state != "done" or last.stopped_early or not last.sessions:
        return None
    fit = an.fits.get(str(last.sessions[0]))
    if fit is None or fit.status not in EXTENDABLE_FIT_STATUSES:
        return None
    t = last.trial
    total = extension_cycles(last.cycles_completed, t.planned_cycles(plan.cycles), plan.cycles, plan.rule)
    if total is None:
        return None
    why = (
        f"run trial {t.index} on with the same bundle until its decay fit settles, at most to {total} cycles: "
        f"it had not settled after {last.cycles_completed} ({fit.status})"
    )
    return replace(t, cycles=total, extended_why=why)


# --- running ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrialJob:
    """Everything one trial needs, picklable for a worker process."""

    sessions_dir: str
    plan_name: str
    trial: PlannedTrial
    cycles: int
    seed: int
    rig: str
    speed: object  # None / 'max' / float
    port: str | None
    stop_rule: StopRule | None
    session_path: str
    resume_from: str | None


def sim_bundle_key(bundle: str, seed: int) -> str:
    """The simulated bundle a trial gets: its own draw, set by the campaign's seed."""
    return f"{bundle}@seed{seed}"


def run_job(
    job: TrialJob,
    *,
    rig=None,
    clock=None,
    listener: RunListener | None = None,
    extra_metadata: dict | None = None,
) -> dict:
    """Run (or resume) one campaign trial; returns what the parent records. Heaters are off when it returns.

    The TUI passes the rig it holds open (``rig`` and ``clock``: used as they are and left open, the bundle
    already fitted), a ``listener`` that can stop the trial's loop, and ``extra_metadata`` (an interlock's
    override). Without them the job opens its own rig, as the CLI and the worker processes do.
    """
    from ...store.bundles import BundleRegistry

    registry = BundleRegistry(job.sessions_dir)
    with ExitStack() as held:
        try:
            held.enter_context(registry.bundle_in_use(job.trial.bundle))  # one run per bundle, as `smatui run`
        except SessionError as exc:
            raise CampaignError(f"trial {job.trial.index}: {exc}") from None
        return _run_job(job, registry, rig=rig, clock=clock, listener=listener, extra_metadata=extra_metadata)


def _run_job(job: TrialJob, registry, *, rig, clock, listener, extra_metadata) -> dict:
    from .. import bench

    own_rig = rig is None
    if own_rig:
        clock = bench.make_clock(job.rig, job.speed)
        rig = bench.open_rig(
            job.rig, clock, seed=job.seed, port=job.port, bundle=sim_bundle_key(job.trial.bundle, job.seed)
        )
    try:
        # The bundle's accepted calibration (a real rig's technician calibrates each fresh bundle after the hot
        # swap), else the rig's nominal model, else the paper's.
        choice = bench.choose_model(rig, registry.get(job.trial.bundle))
        options = TrialOptions(
            model_source=choice.source,
            stop_rule=job.stop_rule,
            extra_metadata={**(extra_metadata or {}), "campaign": job.plan_name, "campaign_trial": job.trial.index},
        )
        path = Path(job.session_path)
        if job.resume_from:
            point = resume_point(job.resume_from, extend_to=job.cycles)
            result, path = run_resumed_trial(point, rig, clock, choice.model, path, options=options, listener=listener)
            cycles = point.cycles_done + result.cycles_completed
        else:
            spec = TrialSpec(job.trial.controller, job.trial.t_set_c, job.cycles, job.trial.bundle, seed=job.seed)
            result, path = run_trial(spec, rig, clock, choice.model, path, options=options, listener=listener)
            cycles = result.cycles_completed
        return {
            "index": job.trial.index,
            "session": str(path),
            "status": str(result.status),
            "reason": result.reason,
            "cycles_new": result.cycles_completed,
            "cycles": cycles,
            "sim_state": bench.bundle_state(rig),
        }
    finally:
        if own_rig:
            rig.close()


@dataclass
class CampaignRun:
    status: CampaignStatus
    ran: list[dict]
    stopped_for: str  # '' when finished; else why it stopped (hot swap, a failed trial)


def _job(sessions_dir, plan: CampaignPlan, st: TrialStatus, rig: str, speed, port) -> TrialJob:
    resume_from = str(st.sessions[-1]) if st.sessions else None
    # A trial run on past its plan ends as soon as its decay fit settles (stopping.extension_rule).
    rule = extension_rule(plan.cycles) if st.trial.cycles is not None else plan.stop_rule()
    return TrialJob(
        str(sessions_dir),
        plan.name,
        st.trial,
        st.trial.planned_cycles(plan.cycles),
        plan.seed,
        rig,
        speed,
        port,
        rule,
        str(next_piece_path(sessions_dir, plan, st.trial)),
        resume_from,
    )


def _record(sessions_dir, plan: CampaignPlan, out: dict) -> None:
    from ...store.bundles import BundleRegistry

    trial = plan.trials[out["index"] - 1]
    try:
        BundleRegistry(sessions_dir).record_session(
            trial.bundle, Path(out["session"]), out["cycles_new"], trial.t_set_c, "fatigue", sim_state=out["sim_state"]
        )
    except (SessionError, OSError) as exc:
        out["warning"] = f"bundle registry not updated: {exc}"  # the session file is safe; the history is not


def run_campaign(
    sessions_dir,
    name: str,
    *,
    rig: str = "sim",
    speed=None,
    port: str | None = None,
    workers: int = 1,
    on_trial: Callable[[dict], None] | None = None,
    run_one: Callable[[TrialJob], dict] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> CampaignRun:
    """Run the campaign's next trials: all of them on the simulated rig, one (then the hot swap) on a real rig.

    ``run_one`` runs each trial instead of ``run_job`` (the TUI: in its own thread, on its rig, with a listener
    that can stop the loop); trials then run one at a time. ``should_stop`` is asked before each trial: when it
    says yes the campaign stops there, as after an operator's abort, and the next run goes on from it.
    A second run of the same campaign while this one runs is refused (CampaignError): it would run the same
    trial twice.
    """
    with ExitStack() as held:
        try:
            held.enter_context(campaign_in_use(sessions_dir, name))
        except SessionError as exc:
            raise CampaignError(str(exc)) from None
        return _run_campaign(sessions_dir, name, rig, speed, port, workers, on_trial, run_one, should_stop)


def _run_campaign(sessions_dir, name, rig, speed, port, workers, on_trial, run_one, should_stop) -> CampaignRun:
    plan = load_plan(sessions_dir, name)
    ran: list[dict] = []

    def finished(out: dict) -> None:
        _record(sessions_dir, plan, out)
        ran.append(out)
        if on_trial is not None:
            on_trial(out)

    while True:
        status = campaign_status(sessions_dir, plan, analyse=False)  # grid campaigns are analysed once, at the end
        pending = [s for s in status.trials if s.state != "done"]
        if not pending and status.next_trial is not None:  # adaptive: the rule chose the next trial
            t = status.next_trial
            if t.index <= len(plan.trials):  # the last trial, run on (extended)
                plan.trials[t.index - 1] = t
            else:
                plan.add_trial(t.controller, t.t_set_c, t.chosen_by, t.why)
            save_plan(plan, sessions_dir)
            continue
        if not pending:
            return CampaignRun(campaign_status(sessions_dir, plan), ran, "")
        if rig != "sim" and ran and pending[0].trial.index != ran[-1]["index"]:  # an extension keeps the bundle
            t = pending[0].trial
            return CampaignRun(
                campaign_status(sessions_dir, plan),
                ran,
                f"fit bundle {t.bundle} next ({t.controller} at {t.t_set_c:g} degC), "
                f"then run 'smatui campaign run {plan.name}' again",
            )
        if pending[0].state == "damaged":  # neither resumed from nor run over: that would lose its cycles
            st = pending[0]
            return CampaignRun(
                campaign_status(sessions_dir, plan),
                ran,
                f"trial {st.trial.index}'s session cannot be read ({st.reason}): copy it again from a backup, "
                f"or move its files out of {trial_dir(sessions_dir, plan.name)} to run the trial again "
                "with a fresh bundle",
            )
        failed = [o for o in ran if o["status"] == "fault"]
        if failed:
            o = failed[-1]
            return CampaignRun(
                campaign_status(sessions_dir, plan),
                ran,
                f"trial {o['index']} ended in a fault ({o['reason']}): fix it, then run "
                "the campaign again (the trial resumes at its next cycle)",
            )
        if should_stop is not None and should_stop():
            return CampaignRun(
                campaign_status(sessions_dir, plan), ran, "stopped by the operator: run the campaign again to resume"
            )
        if run_one is not None:
            finished(run_one(_job(sessions_dir, plan, pending[0], rig, speed, port)))
        elif rig == "sim" and not plan.adaptive and workers > 1 and len(pending) > 1:
            jobs = [_job(sessions_dir, plan, s, rig, speed, port) for s in pending]
            with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
                for out in pool.map(run_job, jobs):
                    finished(out)
        else:
            finished(run_job(_job(sessions_dir, plan, pending[0], rig, speed, port)))
        if ran and ran[-1]["status"] == "aborted":
            return CampaignRun(
                campaign_status(sessions_dir, plan), ran, "stopped by the operator: run the campaign again to resume"
            )


def plant_recommended_c(status: CampaignStatus) -> float | None:
    """The simulated plant's own answer over the campaign's tested range (needs the analysis' plant curve)."""
    try:
        from ...rig.plant import PlantParams
        from ..demo import plant_recommended_c as plant_answer  # from the maximum-life analysis work
    except ImportError:
        return None
    temps = [t.trial.t_set_c for t in status.trials]
    if not temps:
        return None
    value, _tol = plant_answer(PlantParams(), min(temps), max(temps))
    return value if value is None or math.isfinite(value) else None
