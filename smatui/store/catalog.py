"""A light look at session files for lists and the registry rebuild (status, protocol, cycles), without their samples.

Every open goes through ``safe_open.open_swmr``: a truncated file is listed as damaged at once instead of
hanging the SWMR open.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from .safe_open import DamagedFileError, open_swmr

DAMAGED = "damaged"


@dataclass(frozen=True)
class SessionInfo:
    path: Path
    protocol: str
    controller: str
    t_set_c: float | None
    bundle: str
    status: str  # running, completed, aborted, fault; "damaged" when the file cannot be read
    cycles: int
    problem: str = ""  # why a damaged file cannot be read
    resumed_from: str = ""  # the session this one continues (a resumed piece of a trial), as stored

    @property
    def name(self) -> str:
        return self.path.stem

    @property
    def damaged(self) -> bool:
        return self.status == DAMAGED


def _attr(f, key, default=None):
    value = f.attrs.get(key)
    if value is None:
        return default
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    try:
        return json.loads(value) if isinstance(value, str) else value
    except ValueError:
        return value


def session_info(path: Path) -> SessionInfo:
    """The file's summary; a file that cannot be read comes back with status 'damaged' and the reason."""
    path = Path(path)
    try:
        with open_swmr(path) as f:
            if _attr(f, "format") != "smatui-session":
                return SessionInfo(path, "?", "-", None, "-", DAMAGED, 0, "not a smatui session file (no format mark)")
            status = f["status"][()].decode().strip() if "status" in f else "?"
            t_set = _attr(f, "t_set_c")
            return SessionInfo(
                path,
                str(_attr(f, "protocol", "?")),
                str(_attr(f, "controller", "-")),
                t_set if isinstance(t_set, (int, float)) else None,
                str(_attr(f, "bundle_id", "-")),
                status,
                int(f["cycles"].shape[0]) if "cycles" in f else 0,
                resumed_from=str(_attr(f, "resumed_from", "") or ""),
            )
    except DamagedFileError as exc:
        return SessionInfo(path, "?", "-", None, "-", DAMAGED, 0, exc.reason)
    except (OSError, KeyError, ValueError, TypeError, AttributeError) as exc:
        return SessionInfo(
            path, "?", "-", None, "-", DAMAGED, 0, str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__
        )


def continued_pieces(infos) -> dict[str, Path]:
    """Which files the resumed pieces among ``infos`` go on from: the parent's file name and its resolved path,
    each mapped to the piece that continues it. By name too, so a folder moved or copied whole still knows
    (a folder holds one file of a name)."""
    out: dict[str, Path] = {}
    for info in infos:
        if info.resumed_from:
            parent = Path(info.resumed_from)
            out.setdefault(parent.name, info.path)
            out.setdefault(str(parent.resolve()), info.path)
    return out


def continuation_of(path: Path, continued: dict[str, Path] | None = None) -> Path | None:
    """The session beside ``path`` that a resume already wrote to go on from it, or None.

    ``continued`` (from ``continued_pieces`` over the folder) saves reading every file again when many are
    asked about."""
    path = Path(path)
    if continued is None:
        continued = continued_pieces(session_info(p) for p in sorted(path.parent.glob("*.h5")) if p.name != path.name)
    piece = continued.get(str(path.resolve())) or continued.get(path.name)
    return piece if piece is not None and piece.name != path.name else None


def recent_sessions(folder: Path, limit: int = 8, include_damaged: bool = False) -> list[SessionInfo]:
    """Newest first (by modification time, then name); damaged files are left out unless asked for."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    paths = sorted(folder.glob("*.h5"), key=lambda p: (p.stat().st_mtime, p.name), reverse=True)
    out = []
    for p in paths[: limit * 2]:
        info = session_info(p)
        if include_damaged or not info.damaged:
            out.append(info)
        if len(out) == limit:
            break
    return out
