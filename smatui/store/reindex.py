"""Rebuild the bundle registry's history from the session files of a folder.

Registration details (wire, thermocouples, operator, checks, accepted model, simulated fatigue state)
live only in the registry, so they are kept from the old file when it is readable; the history
(sessions, cycles done, highest T_SET, fatigued state) is recomputed from the sessions themselves.
A corrupt registry is moved aside (``bundles.json.corrupt-<time>``), never deleted.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

from .bundles import BundleRecord, BundleRegistry, _add_history
from .catalog import session_info
from .session import SessionError, check_plain_name


@dataclass
class ReindexResult:
    bundles: int = 0
    sessions: int = 0
    skipped: list[tuple[str, str]] = field(default_factory=list)  # (file, why)
    moved_aside: str | None = None  # where an unreadable registry went

    def to_json(self) -> dict:
        return {
            "bundles": self.bundles,
            "sessions": self.sessions,
            "moved_aside": self.moved_aside,
            "skipped": [{"path": p, "why": w} for p, w in self.skipped],
        }


def reindex(sessions_dir: str | os.PathLike) -> ReindexResult:
    folder = Path(sessions_dir)
    if not folder.is_dir():
        raise SessionError(f"no sessions folder at {folder}: check --sessions")
    registry = BundleRegistry(folder)
    result = ReindexResult()
    infos = []
    for path in sorted(folder.glob("*.h5"), key=lambda p: (p.stat().st_mtime, p.name)):
        info = session_info(path)
        if info.damaged:
            result.skipped.append((str(path), info.problem))
            continue
        try:
            check_plain_name(info.bundle)
        except SessionError:
            result.skipped.append((str(path), f"bundle id {info.bundle!r} is not a plain name"))
            continue
        infos.append(info)
    with registry.locked():
        try:
            old = registry.load()
        except SessionError:
            old = {}
            aside = registry.path.with_name(f"{registry.path.name}.corrupt-{datetime.now():%Y%m%d-%H%M%S}")
            os.replace(registry.path, aside)
            result.moved_aside = str(aside)
        rebuilt: dict[str, BundleRecord] = {}
        for bid, old_rec in old.items():  # keep what only the registry knows; recount the history
            kept_doc: dict[str, Any] = {**old_rec.to_dict(), "sessions": [], "cycles_done": 0, "highest_t_set_c": None}
            kept = BundleRecord(**kept_doc)
            if kept.state == "fatigued":
                kept.state = "calibrated" if kept.model else "registered"
            rebuilt[bid] = kept
        for info in infos:
            rec = rebuilt.get(info.bundle)
            if rec is None:
                rec = rebuilt[info.bundle] = BundleRecord(
                    id=info.bundle,
                    notes="rebuilt from session files",
                    registered_at=datetime.now().isoformat(timespec="seconds"),
                )
            # An interrupted run's cycles count too: the wire lived through them.
            _add_history(rec, str(info.path), info.cycles, info.t_set_c, info.protocol)
            result.sessions += 1
        for bid, rec in rebuilt.items():
            if old.get(bid) is not None and old[bid].state == "retired":
                rec.state = "retired"
        registry._write(rebuilt)
    result.bundles = len(rebuilt)
    return result
