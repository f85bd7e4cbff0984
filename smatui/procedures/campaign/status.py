"""Where each trial stands, read from its session files in the trial folder (nothing else records it).

A trial's sessions are ``tNN_<controller>_<T>C.h5`` and its resumed pieces ``..._r1.h5``, ``_r2``...;
``trial_status`` reads them (each finished file once per process) into a ``TrialStatus``: planned, done,
extended, damaged, or the last piece's own status. ``CampaignStatus`` is the whole campaign's answer, with the
next trial and the lines a front end shows; ``choose.campaign_status`` fills it in.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ...control.generators import make_generator
from ...store.session import SessionError, read_session
from .plan import CampaignPlan, PlannedTrial, trial_dir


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
        assert n is not None  # asked when next_is_damaged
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
