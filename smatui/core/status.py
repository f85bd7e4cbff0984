"""How a run ended (or that it still runs): the same strings in JSON, session attributes and the TUI."""

from __future__ import annotations

from enum import StrEnum


class RunStatus(StrEnum):
    """A ``str``: compares, formats and serialises as its value ("completed", ...)."""

    RUNNING = "running"
    COMPLETED = "completed"
    ABORTED = "aborted"
    FAULT = "fault"
