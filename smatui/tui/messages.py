"""Messages a procedure or worker thread posts to its screen. Rare ones only: samples go through a bounded buffer.

``post_message`` is thread-safe and does not block the control loop (``call_from_thread`` would). Each
message is a dataclass (Textual's Message sets itself up in ``__post_init__``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from textual.message import Message


@dataclass
class CycleDone(Message):
    summary: Any  # control.loop.CycleSummary


@dataclass
class LoopEvent(Message):
    t_s: float
    kind: str
    text: str
    fault: Any = None  # core.faults.FaultRecord when the event ends the run


@dataclass
class CheckDone(Message):
    result: Any  # procedures.checks.CheckResult


@dataclass
class ProcedureFinished(Message):
    """The thread has ended, heaters are off and the rig is free. ``error`` is the exception, if any."""

    runner: Any
    result: Any
    error: BaseException | None


@dataclass
class FitUpdated(Message):
    n_cycles: int
    fit: Any  # analysis.fits.DecayFit


@dataclass
class ReportReady(Message):
    report: Any  # analysis.report.Report
    text: str
    skipped: list = field(default_factory=list)
    lift_text: str = ""  # the validation lift's comparison, when lift sessions were ticked
    error: str = ""  # why there is no report (nothing usable was ticked)


@dataclass
class ExportDone(Message):
    paths: list[Path] | None
    error: str = ""


@dataclass
class CampaignStatusReady(Message):
    """A campaign's status read from its plan and sessions (in a worker thread)."""

    name: str
    status: Any  # procedures.campaign.CampaignStatus, None with ``error``
    error: str = ""


@dataclass
class CampaignTrialStarted(Message):
    trial: Any  # procedures.campaign.PlannedTrial
    resumed: bool


@dataclass
class CampaignTrialDone(Message):
    outcome: dict  # what run_campaign records for the trial: index, session, status, reason, cycles, ...


@dataclass
class StoppedRunsFound(Message):
    runs: list  # tui.stopped_runs.StoppedRun
    asked: bool = False  # the technician asked (not the start-up look)
    error: str = ""
