"""Messages a procedure thread posts to its screen. Rare ones only: samples go through a bounded buffer.

``post_message`` is thread-safe and does not block the control loop (``call_from_thread`` would).
"""

from __future__ import annotations

from typing import Any

from textual.message import Message


class CycleDone(Message):
    def __init__(self, summary) -> None:
        super().__init__()
        self.summary = summary  # control.loop.CycleSummary


class LoopEvent(Message):
    def __init__(self, t_s: float, kind: str, text: str, fault=None) -> None:
        super().__init__()
        self.t_s, self.kind, self.text = t_s, kind, text
        self.fault = fault  # core.faults.FaultRecord when the event ends the run


class CheckDone(Message):
    def __init__(self, result) -> None:
        super().__init__()
        self.result = result  # procedures.checks.CheckResult


class ProcedureFinished(Message):
    """The thread has ended, heaters are off and the rig is free. ``error`` is the exception, if any."""

    def __init__(self, runner, result: Any, error: BaseException | None) -> None:
        super().__init__()
        self.runner, self.result, self.error = runner, result, error


class FitUpdated(Message):
    def __init__(self, n_cycles: int, fit) -> None:
        super().__init__()
        self.n_cycles, self.fit = n_cycles, fit


class ReportReady(Message):
    def __init__(self, report, text: str, skipped: list) -> None:
        super().__init__()
        self.report, self.text, self.skipped = report, text, skipped
