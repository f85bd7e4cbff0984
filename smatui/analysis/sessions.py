"""Session files to analysis inputs: fatigue sessions become TrialRecords for the report."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..store.session import Session, SessionError, read_session
from .report import TrialRecord, record_from_samples


@dataclass(frozen=True)
class Skipped:
    path: str
    why: str


def session_paths(paths) -> list[Path]:
    """Every session file named, or found (recursively) in a named folder, in a stable order."""
    found: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found.extend(sorted(p.rglob("*.h5")))
        elif p.is_file():
            found.append(p)
        else:
            raise SessionError(f"no session file or folder at {p}: check the path")
    return found


def trial_record(session: Session, channel: int | None = None) -> TrialRecord:
    """Per-cycle maxima of one fatigue session, recomputed from its samples by the paper's windows."""
    s = session.samples
    if len(session.cycles):
        # Only cycles the run completed: an aborted run's last, partly heated cycle has no fair maximum.
        s = s[s["cycle"] <= int(session.cycles["cycle"].max())]
    ch = int(session.meta("channel", 0) if channel is None else channel)
    return record_from_samples(
        str(session.path), session.meta("bundle_id"), str(session.meta("controller")), float(session.meta("t_set_c")),
        s["t_s"], s["temp_c"][:, ch], s["force_n"], s["cycle"], s["phase"],
    )


def load_trials(paths, protocols=("fatigue",)) -> tuple[list[TrialRecord], list[Skipped], list[Session]]:
    """(trials, skipped files with the reason, sessions of other protocols such as the lift)."""
    trials, skipped, others = [], [], []
    for path in session_paths(paths):
        try:
            session = read_session(path)
        except SessionError as exc:
            skipped.append(Skipped(str(path), str(exc)))
            continue
        protocol = session.meta("protocol")
        if protocol not in protocols:
            others.append(session)
            continue
        if session.meta("controller") not in ("C1", "C2"):
            skipped.append(Skipped(str(path), f"controller {session.meta('controller')!r} is neither C1 nor C2"))
            continue
        if len(session.cycles) == 0 and not (session.samples["cycle"] > 0).any():
            skipped.append(Skipped(str(path), "no completed cycle"))
            continue
        trials.append(trial_record(session))
    return trials, skipped, others
