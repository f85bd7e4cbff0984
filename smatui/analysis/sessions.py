"""Session files to analysis inputs: fatigue sessions become TrialRecords for the report."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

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


def _chain_root(session: Session, by_path: dict[str, Session]) -> str:
    """The first piece of a resumed trial (the session itself when it was never resumed)."""
    seen = set()
    key = str(session.path.resolve())
    while True:
        parent = by_path[key].meta("resumed_from")
        if not parent:
            return key
        parent_key = str(Path(parent).resolve())
        if parent_key not in by_path or parent_key in seen:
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


def load_trials(paths, protocols=("fatigue",)) -> tuple[list[TrialRecord], list[Skipped], list[Session]]:
    """(trials, skipped files with the reason, sessions of other protocols such as the lift).

    Pieces of a resumed trial (``resumed_from``/``cycle_offset``) come back as one trial, named by its first file.
    """
    trials, skipped, others = [], [], []
    pieces: dict[str, list[tuple[int, TrialRecord]]] = {}
    fatigue: list[Session] = []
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
        fatigue.append(session)
    by_path = {str(s.path.resolve()): s for s in fatigue}
    order: list[str] = []
    for session in fatigue:
        root = _chain_root(session, by_path)
        if root not in pieces:
            order.append(root)
        pieces.setdefault(root, []).append((int(session.meta("cycle_offset", 0) or 0), trial_record(session)))
    for root in order:
        group = pieces[root]
        trials.append(group[0][1] if len(group) == 1 else join_pieces(group))
    return trials, skipped, others
