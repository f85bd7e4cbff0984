"""What a run tells whoever watches it: one object with no-op methods instead of loose callbacks.

A front end subclasses ``RunListener`` and overrides what it needs. Every method runs in the loop's
thread, so it must return quickly (the TUI appends to a bounded buffer or posts a message).
"""

from __future__ import annotations

from typing import Protocol

from ..core.faults import FaultRecord
from .records import CycleSummary, StepRecord


class RunControl(Protocol):
    """What a listener may do with the running loop (``ControlLoop`` is one), from any thread."""

    def request_stop(self, reason: str = "aborted by operator") -> None: ...

    def request_pause(self) -> None: ...

    def resume(self) -> None: ...


class RunListener:
    def on_loop(self, loop: RunControl) -> None:
        """The loop exists and is about to run (keep it to request a stop or a pause)."""

    def on_step(self, record: StepRecord) -> None:
        """One control period is done."""

    def on_cycle(self, summary: CycleSummary) -> None:
        """A cycle ended (its summary is in the session too)."""

    def on_event(self, t_s: float, kind: str, text: str, fault: FaultRecord | None = None) -> None:
        """An event of the session's log; ``fault`` says what happened and what to do when it ends the run."""

    def on_finish(self) -> None:
        """Every heater is off; the session is still open (last chance to write into it)."""

    def wants_steps(self) -> bool:
        """Whether ``on_step`` does anything: the loop builds no StepRecord for a listener that ignores them."""
        return type(self).on_step is not RunListener.on_step


class ForwardingListener(RunListener):
    """Passes everything on to ``inner``: a procedure that adds its own work to a run subclasses this."""

    def __init__(self, inner: RunListener | None = None) -> None:
        self.inner = inner if inner is not None else RunListener()

    def on_loop(self, loop: RunControl) -> None:
        self.inner.on_loop(loop)

    def on_step(self, record: StepRecord) -> None:
        self.inner.on_step(record)

    def on_cycle(self, summary: CycleSummary) -> None:
        self.inner.on_cycle(summary)

    def on_event(self, t_s: float, kind: str, text: str, fault: FaultRecord | None = None) -> None:
        self.inner.on_event(t_s, kind, text, fault)

    def on_finish(self) -> None:
        self.inner.on_finish()

    def wants_steps(self) -> bool:
        # Forwarding alone is no use for a step: only an on_step of its own or an inner listener that wants them.
        return type(self).on_step is not ForwardingListener.on_step or self.inner.wants_steps()
