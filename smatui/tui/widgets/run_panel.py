"""The live run panel shared by the fatigue run and the validation lift.

It shows what a running trial is doing: a status block (cycle, phase, temperature, time left), the
progress bar, the temperature/force/duty traces, any extra traces the screen passes in (the lift's
tip displacement), the per-cycle table and a side panel (the decay fit, or the lift's peaks).

State shown on screen is reactive: ``state`` (running, pausing, paused, aborting, finished) and the
``outcome`` set the panel's CSS classes (colours live in smatui.tcss) and redraw the status through
watchers; nothing outside sets the status text by hand.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import TYPE_CHECKING

from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.reactive import reactive
from textual.widget import Widget
from textual.widgets import DataTable, ProgressBar, Static

from ...core.phases import Phase
from ...procedures.progress import RunProgress
from .trace import Trace

if TYPE_CHECKING:
    from ...control.records import StepRecord

STATE_WORDS = {
    "idle": "-",
    "running": "running",
    "pausing": "pausing at the end of this cycle (p cancels)",
    "paused": "paused, heaters off: p resumes",
    "aborting": "aborting: heaters off...",
    "finished": "finished",
}
OUTCOME_WORDS = {
    "completed": "Run completed",
    "aborted": "Run aborted",
    "fault": "Run stopped by a fault",
    "error": "The run stopped on an error",
}


def fmt_duration(seconds: float | None) -> str:
    if seconds is None or seconds != seconds:
        return "-"
    seconds = max(0, int(round(seconds)))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class RunPanel(Vertical):
    state: reactive[str] = reactive("idle")
    outcome: reactive[str] = reactive("")  # completed / aborted / fault / error once finished

    def __init__(self, *extra: Widget, side_id: str = "fit", **kwargs) -> None:
        super().__init__(**kwargs)
        self._extra = extra
        self._side_id = side_id
        self.spec = None
        self.session_name = "-"
        self.progress: RunProgress | None = None
        self.simulated = False
        self.last_record: StepRecord | None = None
        self.outcome_text = ""

    def compose(self) -> ComposeResult:
        yield Static(id="run-status", classes="panel")
        yield ProgressBar(id="progress", show_eta=False)
        yield Trace("Temperature", "degC", id="tr-temp", ref_label="T_SET")
        yield Trace("Force", "N", ".3f", id="tr-force")
        yield Trace("Duty", "", ".2f", id="tr-duty", lo=0.0, hi=1.0)
        yield from self._extra
        with Horizontal(id="run-lower"):
            yield DataTable(id="cycle-table", zebra_stripes=True)
            yield Static(id=self._side_id, classes="panel")

    def on_mount(self) -> None:
        self.query_one("#cycle-table", DataTable).add_columns("Cycle", "F_max N", "T_max degC", "Limited %")

    # --- what the screen tells the panel ------------------------------------------------------------
    def begin(self, spec, session_name: str, progress: RunProgress, simulated: bool) -> None:
        self.spec, self.session_name, self.progress, self.simulated = spec, session_name, progress, simulated
        self.query_one("#tr-temp", Trace).set_ref(spec.t_set_c, "T_SET")
        self.query_one("#progress", ProgressBar).update(total=spec.cycles, progress=0)
        self.outcome, self.outcome_text = "", ""
        self.state = "running"
        self.redraw()

    def show_records(self, recs: list) -> None:
        """Control steps handed over by the run (the UI pull; tests call it with fixed data)."""
        if not recs:
            return
        ch = self.spec.channel if self.spec else 0
        self.query_one("#tr-temp", Trace).push(r.temps_c[ch] for r in recs)
        self.query_one("#tr-force", Trace).push(r.force_n for r in recs)
        self.query_one("#tr-duty", Trace).push(r.u for r in recs)
        self.last_record = recs[-1]
        if self.progress is not None:
            self.progress.observe(self.last_record.t_s)
        self.redraw()

    def add_cycle(self, c) -> None:
        """A finished cycle (control.loop.CycleSummary)."""
        if self.progress is not None:
            self.progress.cycle_done(c.t_start_s, c.t_end_s)
        table = self.query_one("#cycle-table", DataTable)
        table.add_row(
            str(c.cycle),
            "-" if not math.isfinite(c.f_max_n) else f"{c.f_max_n:.3f}",
            f"{c.max_temp_c:.1f}",
            f"{100 * c.limited_fraction:.0f}",
        )
        table.move_cursor(row=table.row_count - 1)
        self.query_one("#progress", ProgressBar).update(progress=table.row_count)
        self.redraw()

    def set_side(self, markup: str) -> None:
        self.query_one(f"#{self._side_id}", Static).update(markup)

    def finish(self, outcome: str, text: str) -> None:
        self.outcome_text = text
        self.outcome = outcome
        self.state = "finished"

    # --- drawing ------------------------------------------------------------------------------------
    def watch_state(self, old: str, new: str) -> None:
        for s in STATE_WORDS:
            self.set_class(s == new, f"-{s}")
        self.redraw()

    def watch_outcome(self, old: str, new: str) -> None:
        for s in OUTCOME_WORDS:
            self.set_class(s == new, f"-{s}")
        self.redraw()

    def time_left_text(self) -> str:
        p, rec = self.progress, self.last_record
        if p is None:
            return ""
        t = rec.t_s if rec is not None else 0.0
        if self.state == "finished":
            return f"ran {fmt_duration(t)} of rig time"
        paused = self.state == "paused"
        left = p.time_left_s(t, paused)
        text = f"time left about {fmt_duration(left)}"
        if self.simulated:
            wall = p.wall_left_s(t, paused)
            text += " of simulated time" + (f" ({fmt_duration(wall)} on the wall clock)" if math.isfinite(wall) else "")
        if paused:
            text += ", on hold while paused"
        return text

    def redraw(self) -> None:
        if not self.is_mounted:
            return
        spec, rec = self.spec, self.last_record
        if spec is None:
            return
        done = self.progress.cycles_done if self.progress else 0
        lines = [f"{spec.controller} at T_SET {spec.t_set_c:g} degC on ch{spec.channel}   "]
        if self.state == "finished":
            lines[0] += f"{done} of {spec.cycles} cycles   {STATE_WORDS['finished']}"
        else:
            cycle = rec.cycle if rec is not None else 1
            phase = Phase(rec.phase).name if rec is not None else "-"
            temp = f"{rec.temps_c[spec.channel]:.1f} degC" if rec is not None else "-"
            lines[0] += (
                f"cycle {min(cycle, spec.cycles)} of {spec.cycles}   phase {phase}   {temp}   {STATE_WORDS[self.state]}"
            )
        lines.append(
            f"elapsed {fmt_duration(rec.t_s if rec else 0)}   {self.time_left_text()}   session {self.session_name}"
        )
        if self.state in ("running", "pausing", "paused"):
            lines.append("p pause at the end of the cycle / resume   a abort (heaters off at once)   ctrl+q quit")
        elif self.outcome_text:
            lines.append(self.outcome_text)
        self.query_one("#run-status", Static).update("\n".join(lines))

    def traces(self) -> Iterable[Trace]:
        return self.query(Trace)
