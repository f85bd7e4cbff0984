"""Resume a fatigue trial that died: the rest of its cycles in a new session linked to the first."""

from __future__ import annotations

from textual.app import ComposeResult
from textual.containers import Vertical, VerticalScroll
from textual.markup import escape
from textual.widgets import Footer, Header, Static

from ...procedures.fatigue import TrialSpec
from ...procedures.resume import ResumePoint, resumed_session_path
from ...procedures.run_service import RunExtras, RunSession
from ..widgets.rig_bar import RigBar
from ..widgets.run_panel import RunPanel
from .fatigue import FatigueScreen


class ResumeScreen(FatigueScreen):
    """A fatigue trial that died (host crash, kill) goes on at its next cycle, in a new session linked to the
    first (``procedures.resume``, as ``smatui run --resume``). Its parameters come from the dead session; the
    run itself is the fatigue run's: interlock, summary, live panel, decay fit, abort and F2."""

    def __init__(self, point: ResumePoint, autostart: bool = False) -> None:
        super().__init__(point.spec.bundle)
        self.point = point
        self.autostart = autostart
        self._dead_run_recorded = False

    def compose(self) -> ComposeResult:
        p, s = self.point, self.point.spec
        yield Header(show_clock=False)
        yield RigBar(id="rig-bar")
        with VerticalScroll(id="fatigue"):
            yield Static(
                f"[b]Resume the fatigue trial of bundle {escape(s.bundle)}[/b]: {s.controller} at {s.t_set_c:g} "
                f"degC, cycles {p.cycles_done + 1}-{s.cycles} of {s.cycles}.",
                classes="section",
            )
            with Vertical(id="setup"):
                yield Static(
                    f"{escape(p.path.name)} stopped after cycle {p.cycles_done} without closing (a crash or a kill). "
                    "The rest of the trial runs into a new session linked to it; the report joins them into one "
                    "trial. Keep the same bundle fitted.",
                    classes="hint",
                )
                yield Static(id="setup-error", classes="line")
                yield Static(id="bundle-line", classes="line")
                yield Static(id="estimate", classes="hint")
                yield Static(id="model-line", classes="line")
            yield RunPanel(id="run")
            yield from self.buttons()
        yield Footer()

    def on_mount(self) -> None:
        super().on_mount()
        if self.autostart:
            self.call_after_refresh(self.action_start)

    def read_spec(self) -> TrialSpec:
        return self.point.resumed_spec()

    @property
    def resume_point(self) -> ResumePoint:
        return self.point

    def session_path_for(self, spec: TrialSpec):
        return resumed_session_path(self.point, self.settings.sessions_dir)

    def run_extras(self) -> RunExtras:
        return RunExtras(stop_rule=self.point.stop_rule())  # the trial keeps the end-of-test rule it ran with

    def session_started(self, session: RunSession) -> None:
        if not self._dead_run_recorded:  # the dead run never reached the registry: its cycles go in now, once
            self._dead_run_recorded = True
            problem = session.record_dead_run()
            if problem:
                self.notify(problem, severity="warning", markup=False)
