"""Runs that died (host crash, kill, power cut): their sessions still read ``running``. Found at start-up.

A single fatigue session is offered for resuming (``procedures.resume``: a new session linked to it goes on
at the next cycle). A trial of a campaign is offered as "resume campaign NAME" instead, never on its own:
the campaign resumes it itself (``procedures.campaign.run_campaign``), and a single resume beside it would
fork the campaign. What cannot be resumed (no cycle finished, unreadable, another rig, still being written)
is listed with its one-line reason and never offered. Nothing here touches Textual: the app shows it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from ..core.errors import SmatuiError
from ..procedures.campaign import PLAN_SUFFIX, campaign_status, load_plan, plan_path
from ..procedures.fatigue import TrialError
from ..procedures.resume import ResumePoint, resume_point
from ..store.bundles import BundleRegistry
from ..store.catalog import continuation_of, continued_pieces, session_info
from ..store.session import STATUS_RUNNING, SessionError


@dataclass(frozen=True)
class StoppedRun:
    """One run that stopped without closing its session: offered for resuming unless ``reason`` says why not."""

    path: Path  # the session that reads 'running' (a campaign trial's last piece)
    text: str  # "Session X stopped at cycle N of M (bundle B, C2 at 160 degC)"
    point: ResumePoint | None = None
    campaign: str | None = None  # resumed through the campaign, never as a single run
    reason: str = ""  # why it cannot be resumed: then it is shown, never offered

    @property
    def offered(self) -> bool:
        return not self.reason

    @property
    def line(self) -> str:
        return f"{self.text}: {self.reason}" if self.reason else self.text


def describe(point: ResumePoint) -> str:
    """'at cycle N of M (bundle B, C2 at 160 degC)'"""
    s = point.spec
    return f"at cycle {point.cycles_done} of {s.cycles} (bundle {s.bundle}, {s.controller} at {s.t_set_c:g} degC)"


LIVE_S = 5.0  # a writer flushes at least once a second: a file written to this recently may still be running


def _why_not(point: ResumePoint, backend: str, registry: BundleRegistry, *, need_a_cycle: bool) -> str:
    try:
        age_s = time.time() - point.path.stat().st_mtime
    except OSError as exc:
        return f"cannot read it: {exc.strerror or exc}"
    if age_s < LIVE_S:  # a campaign run in another program holds no bundle lock: its file's age is what shows
        return "it was written to a moment ago and may still be running in another program: wait for it to end"
    ran_on = (point.metadata.get("rig") or {}).get("backend")
    if ran_on and ran_on != backend:
        return f"it ran on the {ran_on} rig: start smatui with --rig {ran_on} to resume it there"
    if need_a_cycle and point.cycles_done == 0:
        return "no cycle finished before it stopped, so there is nothing to continue: start a new trial instead"
    try:
        with registry.bundle_in_use(point.spec.bundle):
            pass
    except SessionError:
        return f"bundle {point.spec.bundle} is in use by another run: it may still be running, wait for it to end"
    return ""


def _single_runs(folder: Path, backend: str, registry: BundleRegistry, campaigns: set[str]) -> list[StoppedRun]:
    infos = [session_info(p) for p in sorted(folder.glob("*.h5"))]
    continued = continued_pieces(infos)
    out = []
    for info in infos:
        if info.status != STATUS_RUNNING or continuation_of(info.path, continued) is not None:
            continue
        head = f"Session {info.name}"
        try:
            point = resume_point(info.path, continued=continued)
        except (TrialError, SessionError, KeyError, ValueError, TypeError) as exc:
            out.append(StoppedRun(info.path, f"{head} stopped", reason=_one_line(exc)))
            continue
        name = point.metadata.get("campaign")
        if isinstance(name, str) and name in campaigns:
            continue  # its campaign offers it (the campaign's own folder holds its pieces)
        text = f"{head} stopped {describe(point)}"
        out.append(StoppedRun(info.path, text, point, reason=_why_not(point, backend, registry, need_a_cycle=True)))
    return out


def _campaign_runs(folder: Path, backend: str, registry: BundleRegistry) -> list[StoppedRun]:
    out = []
    for plan_file in sorted(folder.glob(f"*{PLAN_SUFFIX}")):
        name = plan_file.name[: -len(PLAN_SUFFIX)]
        try:
            status = campaign_status(folder, load_plan(folder, name), choose_next=False, analyse=False)
        except (SmatuiError, OSError, KeyError, ValueError) as exc:
            out.append(StoppedRun(plan_file, f"Campaign {name}", campaign=name, reason=_one_line(exc)))
            continue
        for t in status.trials:
            if t.state != STATUS_RUNNING or not t.sessions:
                continue
            last = t.sessions[-1]
            head = f"Campaign {name} stopped in trial {t.trial.index} ({last.name})"
            try:
                point = resume_point(last)
            except (TrialError, SessionError, KeyError, ValueError, TypeError) as exc:
                out.append(StoppedRun(last, head, campaign=name, reason=_one_line(exc)))
                continue
            # The campaign resumes a trial even before its first cycle (it starts that trial's piece again).
            why = _why_not(point, backend, registry, need_a_cycle=False)
            out.append(StoppedRun(last, f"{head} {describe(point)}", point, campaign=name, reason=why))
            break  # one offer per campaign: it resumes in order
    return out


def find_stopped_runs(sessions_dir: str | Path, backend: str) -> list[StoppedRun]:
    """Every run in the sessions folder that reads 'running' and no resumed piece continues (campaigns first)."""
    folder = Path(sessions_dir)
    if not folder.is_dir():
        return []
    registry = BundleRegistry(folder)
    campaign_runs = _campaign_runs(folder, backend, registry)
    campaigns = {p.name[: -len(PLAN_SUFFIX)] for p in folder.glob(f"*{PLAN_SUFFIX}")}
    return campaign_runs + _single_runs(folder, backend, registry, campaigns)


def campaign_exists(sessions_dir: str | Path, name: str) -> bool:
    return plan_path(sessions_dir, name).is_file()


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
