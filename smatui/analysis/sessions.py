"""Session files to analysis inputs: fatigue sessions become TrialRecords for the report."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..core.limits import LimitError, check
from ..store.session import Session, SessionError, earlier_piece_paths, read_session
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
        str(session.path),
        session.meta("bundle_id"),
        str(session.meta("controller")),
        float(session.meta("t_set_c")),
        s["t_s"],
        s["temp_c"][:, ch],
        s["force_n"],
        s["cycle"],
        s["phase"],
    )


def _parent_key(session: Session, by_path: dict[str, Session]) -> str | None:
    """The earlier piece of a resumed session among the files read: by its ``resumed_from`` path, else (a
    sessions folder moved or copied since) by that file's name beside this piece. None when it is not here."""
    parent = session.meta("resumed_from")
    if not parent:
        return None
    for candidate in earlier_piece_paths(session.path, parent):
        key = str(candidate.resolve())
        if key in by_path:
            return key
    return None


def _chain_root(session: Session, by_path: dict[str, Session]) -> str:
    """The first piece of a resumed trial (the session itself when it was never resumed)."""
    seen = set()
    key = str(session.path.resolve())
    while True:
        parent_key = _parent_key(by_path[key], by_path)
        if parent_key is None or parent_key in seen:
            return key  # the earlier piece is not among the files read: this piece starts what we have
        seen.add(key)
        key = parent_key


def join_pieces(pieces: list[tuple[int, TrialRecord]]) -> TrialRecord:
    """One trial from its resumed pieces, each given with its ``cycle_offset``: every cycle counted once.

    A piece owns the trial's cycles ``offset + 1`` up to the next piece's offset: a piece killed mid-cycle
    may hold a partial cycle that the next piece ran again in full.
    """
    pieces = sorted(pieces, key=lambda p: p[0])
    cycles, f_max, removed = [], [], {}
    for k, (offset, rec) in enumerate(pieces):
        end = pieces[k + 1][0] if k + 1 < len(pieces) else np.inf
        glob = rec.cycles.astype(int) + offset
        keep = glob <= end
        cycles.append(glob[keep])
        f_max.append(rec.f_max_n[keep])
        removed.update({c + offset: idx for c, idx in (rec.removed or {}).items() if c + offset <= end})
    first = pieces[0][1]
    return replace(first, cycles=np.concatenate(cycles), f_max_n=np.concatenate(f_max), removed=removed or None)


@dataclass
class Loaded:
    """What a folder of sessions gave: trials, files skipped (with why), other protocols, and flagged files."""

    trials: list[TrialRecord] = field(default_factory=list)
    skipped: list[Skipped] = field(default_factory=list)
    others: list[Session] = field(default_factory=list)
    flagged: list[Skipped] = field(default_factory=list)  # reported, but with a warning (e.g. writer died)


def fatigue_problem(session: Session) -> str | None:
    """Why a fatigue session cannot enter the report (None: it can)."""
    if session.meta("controller") not in ("C1", "C2"):
        return f"controller {session.meta('controller')!r} is neither C1 nor C2"
    t_set = session.meta("t_set_c")
    if t_set is None:
        return "t_set_c is missing from its metadata"
    try:
        check("t_set_c", t_set, "t_set_c")
    except LimitError as exc:
        return str(exc)
    n_channels = session.samples["temp_c"].shape[1] if session.samples["temp_c"].ndim == 2 else 1
    channel = session.meta("channel", 0)
    if isinstance(channel, bool) or not isinstance(channel, int) or not 0 <= channel < n_channels:
        return f"channel {channel!r} is not one of its {n_channels} recorded channels (0-{n_channels - 1})"
    if session.zero_rows_from is not None:
        return (
            f"sample rows from {session.zero_rows_from} of {len(session.samples)} read as zeros: the file was "
            "copied half-way or its disk filled up; copy it again from the original"
        )
    if len(session.cycles) == 0 and not (session.samples["cycle"] > 0).any():
        return "no completed cycle"
    return None


def load_sessions(paths, protocols=("fatigue",)) -> Loaded:
    """Every session named or found; one bad file is skipped with its reason, never aborting the rest.

    Pieces of a resumed trial (``resumed_from``/``cycle_offset``) come back as one trial, named by its first file.
    """
    out = Loaded()
    fatigue: list[tuple[Session, TrialRecord]] = []
    for path in session_paths(paths):
        try:
            session = read_session(path)
        except SessionError as exc:
            out.skipped.append(Skipped(str(path), str(exc)))
            continue
        if session.meta("protocol") not in protocols:
            out.others.append(session)
            continue
        problem = fatigue_problem(session)
        if problem is not None:
            out.skipped.append(Skipped(str(path), problem))
            continue
        try:
            out.trials.append(trial_record(session))
        except (ValueError, TypeError, KeyError, IndexError, ArithmeticError) as exc:
            out.skipped.append(Skipped(str(path), f"cannot analyse its samples: {exc}"))
            continue
        fatigue.append((session, out.trials[-1]))
        if session.interrupted:
            out.flagged.append(
                Skipped(
                    str(path),
                    "status is 'running': its writer never closed it (crash, kill or "
                    "still running); the rows up to its last flush are reported",
                )
            )
    out.trials = _join_resumed(fatigue)
    by_path = {str(s.path.resolve()): s for s, _ in fatigue}
    resumed = {key for s, _ in fatigue if (key := _parent_key(s, by_path)) is not None}
    out.flagged = [f for f in out.flagged if str(Path(f.path).resolve()) not in resumed]  # a resumed piece is fine
    return out


def _join_resumed(fatigue: list[tuple[Session, TrialRecord]]) -> list[TrialRecord]:
    by_path = {str(s.path.resolve()): s for s, _ in fatigue}
    pieces: dict[str, list[tuple[int, TrialRecord]]] = {}
    for session, record in fatigue:
        pieces.setdefault(_chain_root(session, by_path), []).append((int(session.meta("cycle_offset", 0) or 0), record))
    return [group[0][1] if len(group) == 1 else join_pieces(group) for group in pieces.values()]


def load_trials(paths, protocols=("fatigue",)) -> tuple[list[TrialRecord], list[Skipped], list[Session]]:
    """(trials, skipped files with the reason, sessions of other protocols such as the lift)."""
    loaded = load_sessions(paths, protocols)
    return loaded.trials, loaded.skipped, loaded.others
