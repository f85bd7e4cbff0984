"""A fault as a record: what kind, what happened, what to do. ``text`` is the one-line message of the
session's event log and the CLI, so a record and today's text never disagree."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class FaultRecord:
    kind: str  # the event kind: "overtemp", "sensor_fault", ...
    what: str  # what happened, e.g. "channel 0 at 171.2 degC, above the 155 degC limit: heaters off"
    todo: str  # what the operator should do, e.g. "check the model and the thermocouple bond"
    sep: str = ": "  # how ``text`` joins the two (some messages read "...; check ...")

    @property
    def text(self) -> str:
        return f"{self.what}{self.sep}{self.todo}" if self.todo else self.what

    @classmethod
    def from_message(cls, kind: str, message: str) -> FaultRecord:
        """A record from another layer's one-line error ("what happened: what to do"); ``text`` stays ``message``."""
        what, sep, todo = message.rpartition(": ")
        return cls(kind, what, todo) if sep else cls(kind, message, "")
