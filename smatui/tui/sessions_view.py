"""The TUI's session lists: the store's light, damage-safe look at session files (see store.catalog)."""

from __future__ import annotations

from ..store.catalog import SessionInfo, recent_sessions, session_info

__all__ = ["SessionInfo", "recent_sessions", "session_info"]
