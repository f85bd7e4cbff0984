"""A light look at session files for lists (status, protocol, cycles) without reading their samples."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import h5py


@dataclass(frozen=True)
class SessionInfo:
    path: Path
    protocol: str
    controller: str
    t_set_c: float | None
    bundle: str
    status: str
    cycles: int

    @property
    def name(self) -> str:
        return self.path.stem


def _attr(f, key, default=None):
    value = f.attrs.get(key)
    if value is None:
        return default
    if isinstance(value, bytes):
        value = value.decode()
    try:
        return json.loads(value) if isinstance(value, str) else value
    except ValueError:
        return value


def session_info(path: Path) -> SessionInfo | None:
    try:
        with h5py.File(path, "r", swmr=True) as f:
            status = f["status"][()].decode().strip() if "status" in f else "?"
            return SessionInfo(path, str(_attr(f, "protocol", "?")), str(_attr(f, "controller", "-")),
                               _attr(f, "t_set_c"), str(_attr(f, "bundle_id", "-")), status,
                               int(f["cycles"].shape[0]) if "cycles" in f else 0)
    except (OSError, KeyError, ValueError):
        return None


def recent_sessions(folder: Path, limit: int = 8) -> list[SessionInfo]:
    """Newest first (by name: names end in the start time); unreadable files are left out."""
    if not folder.is_dir():
        return []
    paths = sorted(folder.glob("*.h5"), key=lambda p: (p.stat().st_mtime, p.name), reverse=True)
    out = []
    for p in paths[: limit * 2]:
        info = session_info(p)
        if info is not None:
            out.append(info)
        if len(out) == limit:
            break
    return out
