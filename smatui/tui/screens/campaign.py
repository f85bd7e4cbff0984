"""Campaigns: the plan, progress over the whole campaign, the F_inf-against-T_SET curve, and what comes next.

Lists the campaigns in the sessions folder (``*.campaign.toml``), creates one (the form is ``new_campaign.py``;
``procedures.campaign.new_campaign`` does the checks), and shows the selected one: the plan as a table, trials and
rig time done and left, the long-life points per generator as a character plot that grows as trials finish, the
recommendation (or why there is none) and the next step. "Run" calls ``run_campaign`` in a procedure thread: on the
simulated rig it runs every remaining trial; on a real rig it runs one and stops for the hot swap, which the screen
shows as "next: fit a fresh bundle for C2 at 160 degC". Every way out (abort, escape, F2, quitting, an error) stops
the trial's loop, heaters off. The status is read from the session files in a worker thread, never in the UI.
"""

from __future__ import annotations

import os

from textual import work
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, VerticalScroll
from textual.markup import escape
from textual.widgets import DataTable, Footer, Header, Static
from textual.widgets.data_table import CellDoesNotExist, ColumnDoesNotExist, RowDoesNotExist

from ...core.errors import SmatuiError
from ...core.faults import FaultRecord
from ...core.status import RunStatus
from ...procedures import campaign as cp
from ...procedures.interlocks import InterlockError, Override, parse_override
from ...procedures.run_service import prepare_heating
from ..faults import word_fault
from ..messages import (
    CampaignStatusReady,
    CampaignTrialDone,
    CampaignTrialStarted,
    CycleDone,
    LoopEvent,
    ProcedureFinished,
)
from ..widgets.finf_plot import FinfPlot
from ..widgets.rig_bar import RigBar
from ..widgets.run_panel import fmt_duration
from .base import StepScreen
from .dialogs import ConfirmDialog, FaultDialog, OverrideDialog
from .new_campaign import NewCampaignDialog

RUN_KEY = "ctrl+s"
BENIGN_EVENTS = {"start", "end", "heaters_off", "paused", "resumed", "force_saturated", "heat_held", "heat_released"}
BENIGN_EVENTS |= {"settled"}


# --- what the screen says, as pure functions of a CampaignStatus (tested without a terminal) ------------------
def plan_rows(status: cp.CampaignStatus, running_index: int | None = None) -> list[tuple[str, ...]]:
    """One row per trial: index, generator, T_SET, bundle, state, cycles, stopped early, rig time."""
    rows: list[tuple[str, ...]] = []
    for t in status.trials:
        state = t.state
        if state == "running" and t.trial.index != running_index:
            state = "stopped"  # reads 'running' but nothing runs it: killed; the next run resumes it
        elif t.trial.index == running_index:
            state = "running"
        rows.append(
            (
                str(t.trial.index),
                t.trial.controller,
                f"{t.trial.t_set_c:g}",
                t.trial.bundle,
                state,
                f"{t.cycles_completed}/{status.plan.cycles}",
                "yes" if t.stopped_early else "",
                fmt_duration(t.rig_s) if t.sessions else "-",
            )
        )
    return rows


def progress_line(status: cp.CampaignStatus) -> str:
    done, planned = len(status.done), len(status.trials)
    more = " (adaptive: more trials are chosen as results come in)" if status.plan.adaptive else ""
    return (
        f"{done} of {planned} trials done{more}; rig time {status.rig_s_spent / 3600:.2f} h spent, "
        f"about {status.rig_s_left / 3600:.2f} h left"
    )


def recommendation_lines(status: cp.CampaignStatus, sessions_dir=None) -> list[str]:
    """The recommendation with its interval, or the plain reason there is none; then the points per generator."""
    if status.recommended_c is not None:
        ci = status.recommended_ci_c
        head = f"Recommended maximum-life temperature: {status.recommended_c:g} degC" + (
            f", interval [{ci[0]:g}, {ci[1]:g}] degC" if ci else " (no interval yet)"
        )
    else:
        why = status.recommendation
        if sessions_dir is not None:  # the campaign's own files by name: the folder is on the screen already
            why = why.replace(str(cp.trial_dir(sessions_dir, status.plan.name)) + os.sep, "")
        head = f"No recommendation yet: {why}"
    lines = [head]
    for gen in sorted(status.points):
        pts = "  ".join(f"{t:g}: {f:.3f}+-{hw:.3f}" for t, f, hw in status.points[gen])
        lines.append(f"{gen} F_inf (N) at T_SET (degC): {pts}")
    return lines


def next_line(status: cp.CampaignStatus, rig_kind: str) -> str:
    """What the technician does next; on a real rig that is the hot swap: 'next: fit a fresh bundle for ...'."""
    t = status.next_trial
    if t is None:
        return f"next: nothing: {status.next_why}"
    if status.next_is_damaged:
        return status.damaged_line()
    what = f"{t.controller} at {t.t_set_c:g} degC"
    resume = status.next_keeps_bundle  # a trial cut short, or run on: the same bundle goes on
    if rig_kind == "sim":
        left = len([s for s in status.trials if s.state != "done"]) or 1
        rest = "it and the remaining trials" if left > 1 or status.plan.adaptive else "it"
        if resume:
            return (
                f"next: resume trial {t.index} ({what}, simulated bundle {t.bundle}) at its next cycle; "
                f"{RUN_KEY} runs {rest}"
            )
        return f"next: trial {t.index}, {what} (simulated bundle {t.bundle}); {RUN_KEY} runs {rest}"
    if resume:
        return (
            f"next: resume trial {t.index} ({what}) at its next cycle: keep bundle {t.bundle} fitted, "
            f"then press {RUN_KEY}"
        )
    return f"next: fit a fresh bundle for {what} (bundle {t.bundle}), then press {RUN_KEY} to run it"


def t_range(plan: cp.CampaignPlan) -> tuple[float, float]:
    """The plot's x axis: the whole plan's temperatures (an adaptive plan's safe range), fixed from the start."""
    temps = [t.t_set_c for t in plan.trials]
    if plan.adaptive:
        temps += [plan.rule.safe_min_c, plan.rule.safe_max_c]
    return (min(temps), max(temps)) if temps else (100.0, 240.0)


def plan_kind(plan: cp.CampaignPlan) -> str:
    if plan.adaptive:
        return "adaptive"
    return f"grid {plan.grid}" if plan.grid == "paper" else "grid " + ",".join(f"{t:g}" for t in _grid_temps(plan))


def _grid_temps(plan: cp.CampaignPlan) -> list[float]:
    seen: list[float] = []
    for t in plan.trials:
        if t.t_set_c not in seen:
            seen.append(t.t_set_c)
    return seen


# --- the campaign screen ------------------------------------------------------------------------------------
class CampaignScreen(StepScreen):
    BINDINGS = [
        Binding("n", "new", "New campaign"),
        Binding(RUN_KEY, "run", "Run"),
        Binding("a", "abort", "Abort"),
        Binding("escape", "back", "Back / abort"),
    ]

    def __init__(self, select: str | None = None, autorun: bool = False) -> None:
        super().__init__(None)
        self.selected: str | None = select
        self.autorun = select if autorun else None  # "resume campaign NAME": run it once its status is read
        self.status: cp.CampaignStatus | None = None
        self.plans: dict[str, cp.CampaignPlan | str] = {}  # name -> plan, or why it cannot be read
        self.running_index: int | None = None
        self.running_cycles = 0
        self.last_fault: FaultRecord | None = None
        self.last_run: cp.CampaignRun | None = None
        self.ran: list[dict] = []

    def compose(self) -> ComposeResult:
        yield Header(show_clock=False)
        yield RigBar(id="rig-bar")
        with VerticalScroll(id="campaign"):
            yield Static(
                f"[b]Campaigns[/b] in {escape(str(self.settings.sessions_dir))}  (arrow keys select; n creates one)",
                classes="section",
            )
            yield DataTable(id="campaigns", cursor_type="row", zebra_stripes=True)
            yield Static(id="campaign-head", classes="section")
            yield Static(id="progress", classes="line")
            yield Static(id="next-line", classes="line", markup=False)  # what to do next, above the fold at 80x24
            yield Static(id="run-line", classes="line", markup=False)
            yield DataTable(id="plan", cursor_type="row", zebra_stripes=True)
            with Horizontal(id="campaign-lower"):
                yield FinfPlot(id="finf-plot")
                yield Static(id="recommendation", classes="hint", markup=False)
        yield Footer()

    def on_mount(self) -> None:
        c = self.query_one("#campaigns", DataTable)
        c.add_columns("Campaign", "Kind", "Generators", "Trials", "Cycles", "Seed")
        p = self.query_one("#plan", DataTable)
        p.add_columns("#", "Gen", "T_SET", "Bundle", "State", "Cycles", "Stopped early", "Rig time")
        for wid in ("#next-line", "#run-line"):
            self.query_one(wid).display = False
        self.reload()

    def on_screen_resume(self) -> None:
        super().on_screen_resume()
        if not self.running:
            self.reload()

    # --- the list of campaigns ------------------------------------------------------------------------------
    def reload(self) -> None:
        folder = self.settings.sessions_dir
        names = sorted(p.name[: -len(cp.PLAN_SUFFIX)] for p in folder.glob(f"*{cp.PLAN_SUFFIX}"))
        self.plans = {}
        for name in names:
            try:
                self.plans[name] = cp.load_plan(folder, name)
            except (SmatuiError, OSError) as exc:
                self.plans[name] = str(exc)
        table = self.query_one("#campaigns", DataTable)
        table.clear()
        for name, plan in self.plans.items():
            if isinstance(plan, str):
                table.add_row(name, "unreadable", "-", "-", "-", "-", key=name)
            else:
                table.add_row(
                    name,
                    plan_kind(plan),
                    ",".join(plan.controllers),
                    str(len(plan.trials)),
                    str(plan.cycles),
                    str(plan.seed),
                    key=name,
                )
        if not self.plans:
            table.add_row("(no campaign yet: press n)", "", "", "", "", "")
            self.selected = None
            self.show_nothing("No campaign in this sessions folder yet. Press n to plan one.")
            return
        if self.selected not in self.plans:
            self.selected = names[-1]
        table.move_cursor(row=names.index(self.selected))
        self.select(self.selected)

    def on_data_table_row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        if event.data_table.id != "campaigns" or event.row_key is None or not event.row_key.value:
            return
        if self.running:
            return  # the list stays on the campaign that runs
        if event.row_key.value != self.selected:
            self.select(event.row_key.value)

    def select(self, name: str) -> None:
        self.selected = name
        plan = self.plans.get(name)
        assert plan is not None  # the name is a row of the table built from self.plans
        if isinstance(plan, str):
            self.status = None
            self.show_nothing(f"Campaign {name} cannot be read: {plan}")
            return
        self.query_one("#campaign-head", Static).update(
            f"[b]{escape(name)}[/b]: {escape(plan_kind(plan))}, {', '.join(plan.controllers)}, "
            f"{plan.cycles} cycles per trial, seed {plan.seed}"
            + ("; each trial stops once F_inf has settled" if plan.stop_when_settled else "")
        )
        self.set_line("#progress", "reading the campaign's sessions...", "")
        self.load_status(name)

    def show_nothing(self, why: str) -> None:
        self.query_one("#campaign-head", Static).update("")
        self.set_line("#progress", why, "warning")
        self.query_one("#plan", DataTable).clear()
        self.query_one(FinfPlot).show({}, (100.0, 240.0))
        self.query_one("#recommendation", Static).update("")
        self.set_line("#next-line", "")
        self.refresh_bindings()

    @work(thread=True, group="campaign-status", exit_on_error=False)
    def load_status(self, name: str) -> None:
        """In a worker thread: the status reads every trial's session files and fits the finished ones."""
        folder = self.settings.sessions_dir
        try:
            status = cp.campaign_status(folder, cp.load_plan(folder, name))
        except Exception as exc:  # an unreadable session must not end the screen: say it instead
            self.post_message(CampaignStatusReady(name, None, str(exc) or type(exc).__name__))
            return
        self.post_message(CampaignStatusReady(name, status))

    def on_campaign_status_ready(self, message: CampaignStatusReady) -> None:
        if message.name != self.selected:
            return  # the technician has moved on to another campaign
        if message.status is None:
            self.status = None
            self.show_nothing(f"Campaign {message.name}: {message.error}")
            return
        self.show_status(message.status)
        if self.autorun == message.name and not self.running:
            self.autorun = None
            self.action_run()

    def show_status(self, status: cp.CampaignStatus) -> None:
        self.status = status
        table = self.query_one("#plan", DataTable)
        table.clear()
        for row in plan_rows(status, self.running_index if self.running else None):
            table.add_row(*row, key=row[0])
        if not status.trials:
            table.add_row("", "", "", "(no trial chosen yet: the adaptive rule picks the first)", "", "", "", "")
        prog = progress_line(status)
        if self.running and self.running_index is not None:
            prog += f"; running trial {self.running_index}"
        self.set_line("#progress", prog, "ok" if status.finished else "")
        self.query_one(FinfPlot).show(status.points, t_range(status.plan), status.recommended_c)
        rec = recommendation_lines(status, self.settings.sessions_dir)
        self.query_one("#recommendation", Static).update("\n".join(rec))
        if not self.running:
            self.set_line("#next-line", next_line(status, self.settings.rig_kind), "ok" if status.finished else "")
        self.refresh_bindings()

    def set_line(self, wid: str, text: str, kind: str = "") -> None:
        """A line whose colour comes from a CSS class (-ok, -warning, -error), never from markup."""
        line = self.query_one(wid, Static)
        line.update(text)
        line.display = bool(text)
        for k in ("ok", "warning", "error"):
            line.set_class(k == kind, f"-{k}")

    # --- creating -------------------------------------------------------------------------------------------
    def check_action(self, action: str, parameters) -> bool | None:
        if action == "run":
            return not self.running and self.status is not None and self.status.next_trial is not None
        if action == "abort":
            return self.running
        if action == "new":
            return not self.running
        return True

    def action_new(self) -> None:
        if self.running:
            return

        def created(name: str | None) -> None:
            if name:
                self.selected = name
                self.reload()
                self.notify(f"Campaign {name} planned.", title="Campaign")

        self.app.push_screen(NewCampaignDialog(self.settings.sessions_dir, self.settings.default_cycles), created)

    # --- running --------------------------------------------------------------------------------------------
    def action_run(self) -> None:
        status = self.status
        if self.running or status is None or status.next_trial is None or self.selected is None:
            return
        nxt = status.next_trial
        if nxt is None:
            return
        if self.settings.rig_kind == "sim":
            self.confirm_run(status, None)
            return
        try:  # the run service's interlock for the next trial; each trial's session asks it again
            plan = prepare_heating(nxt.bundle, self.registry, rig_kind=self.settings.rig_kind, what=cp.TRIAL_HEATS)
        except SmatuiError as exc:  # an unreadable registry
            self.set_line("#run-line", f"Cannot start: {exc}", "error")
            return
        if plan.refusal is None:
            self.confirm_run(status, plan.interlock_warning)
            return

        def overridden(text: str | None) -> None:
            if text is None or self.running:
                return
            try:
                override = parse_override(text)
                allowed = plan.allow(override)
            except InterlockError as exc:
                self.set_line("#run-line", f"Cannot start: {exc}", "error")
                return
            self.confirm_run(status, allowed.interlock_warning, override)

        self.app.push_screen(OverrideDialog(plan.refusal), overridden)

    def confirm_run(self, status: cp.CampaignStatus, warning: str | None, override: Override | None = None) -> None:
        if not self.settings.confirm_heating:
            self.begin(override)
            return
        nxt = status.next_trial
        assert nxt is not None  # action_run asked
        left = len([s for s in status.trials if s.state != "done"])
        if self.settings.rig_kind == "sim":
            what = (
                f"Run campaign {status.plan.name} on the simulated rig: {left or 1} trial(s) left"
                + (" and those the adaptive rule chooses" if status.plan.adaptive else "")
                + f", about {status.rig_s_left / 3600:.2f} h of simulated rig time, starting with trial {nxt.index} "
                f"({nxt.controller} at {nxt.t_set_c:g} degC)?"
            )
        else:
            what = (
                f"Start heating? Trial {nxt.index} of campaign {status.plan.name}: bundle {nxt.bundle}, generator "
                f"{nxt.controller}, T_SET {nxt.t_set_c:g} degC, {status.plan.cycles} cycles on the "
                f"{self.settings.rig_kind} rig; the campaign stops after it for the hot swap."
            )
        note = f"\n\nNote: {warning}." if warning else ""

        def answer(yes: bool | None) -> None:
            if yes and not self.running:
                self.begin(override)

        self.app.push_screen(ConfirmDialog(what + note, "Run", "Cancel", danger=False), answer)

    def begin(self, override: Override | None = None) -> None:
        """The campaign in a procedure thread; each trial is a run service session (``cp.run_job``) under its
        bundle's lock, ``override`` answering a real rig's interlock."""
        app, settings, name = self.app, self.settings, self.selected
        assert name is not None  # action_run asked
        rig_kind, folder = settings.rig_kind, settings.sessions_dir
        self.last_fault, self.last_run, self.ran = None, None, []
        held: list[bool] = []

        def work(runner):
            def one(job: cp.TrialJob) -> dict:
                runner.target.post_message(CampaignTrialStarted(job.trial, bool(job.resume_from)))
                try:
                    if rig_kind == "sim":  # each trial draws its campaign bundle on a rig of its own, as the CLI
                        return cp.run_job(job, listener=runner)
                    return cp.run_job(job, rig=app.rig, clock=app.clock, listener=runner)
                finally:
                    loop, runner.loop = runner.loop, None  # F2 between trials stops the campaign, never holds
                    if loop is not None and loop.heat_held:
                        held.append(True)  # heat held at the trial's very end: do not start the next one

            return cp.run_campaign(
                folder,
                name,
                rig=rig_kind,
                speed=settings.speed,
                port=settings.port,
                workers=1,
                on_trial=lambda out: runner.target.post_message(CampaignTrialDone(out)),
                run_one=one,
                should_stop=lambda: runner.stop_requested() or bool(held),
                override=override,
            )

        self.set_line("#next-line", "")
        self.set_line("#run-line", f"Running campaign {name}...", "")
        self.start_runner("campaign", work)
        self.refresh_bindings()
        self.set_focus(None)

    def on_campaign_trial_started(self, message: CampaignTrialStarted) -> None:
        t = message.trial
        self.running_index, self.running_cycles = t.index, 0
        how = "resuming" if message.resumed else "running"
        self.set_line(
            "#run-line", f"{how} trial {t.index}: {t.controller} at {t.t_set_c:g} degC, bundle {t.bundle}", ""
        )
        if self.status is not None:
            if t.index > len(self.status.trials):  # an adaptive choice the plan has just taken in
                self.load_status(self.selected)
            else:
                self.show_status(self.status)

    def on_cycle_done(self, message: CycleDone) -> None:
        c = message.summary
        if self.status is None or self.running_index is None:
            return
        self.running_cycles = c.cycle
        trial = next((t for t in self.status.trials if t.trial.index == self.running_index), None)
        if trial is None:
            return
        first = trial.cycles_completed if trial.state != "planned" else 0  # a resumed trial's earlier cycles
        table = self.query_one("#plan", DataTable)
        try:
            table.update_cell(
                str(self.running_index), table.ordered_columns[5].key, f"{first + c.cycle}/{self.status.plan.cycles}"
            )
        except (CellDoesNotExist, RowDoesNotExist, ColumnDoesNotExist, IndexError):
            pass  # the table is being redrawn from a new status: that one shows the cycles
        self.set_line(
            "#run-line",
            f"running trial {self.running_index}: cycle {first + c.cycle}/{self.status.plan.cycles}, "
            f"F_max {c.f_max_n:.3f} N, peak {c.max_temp_c:.1f} degC",
            "",
        )

    def on_loop_event(self, message: LoopEvent) -> None:
        if message.kind not in BENIGN_EVENTS:
            self.last_fault = message.fault or FaultRecord(message.kind, message.text, "")

    def on_campaign_trial_done(self, message: CampaignTrialDone) -> None:
        self.ran.append(message.outcome)
        if self.selected is not None:
            self.load_status(self.selected)  # the table and the curve grow as each trial finishes

    def pull_live(self) -> None:
        recs = self.runner.drain() if self.runner else []
        if recs:
            self.query_one(RigBar).show_step(recs[-1])

    def action_abort(self) -> None:
        self.ask_abort("campaign (the trial running now stops; the next run resumes it)")

    def aborting(self) -> None:
        self.set_line("#run-line", "stopping: heaters off at the next control period...", "warning")

    def procedure_finished(self, message: ProcedureFinished) -> None:
        self.running_index = None
        if message.error is not None:
            self.set_line("#run-line", f"The campaign stopped on an error: {message.error}. Heaters are off.", "error")
            self.app.push_screen(
                FaultDialog(
                    "Campaign stopped on an error",
                    str(message.error),
                    "check the rig and the sessions folder, then run the campaign again (it goes on where it stopped)",
                )
            )
            if self.selected:
                self.load_status(self.selected)
            return
        run: cp.CampaignRun = message.result
        self.last_run = run
        self.show_status(run.status)
        last = run.ran[-1] if run.ran else None
        if not run.stopped_for:
            self.set_line("#run-line", f"Campaign {run.status.plan.name}: every trial done. Heaters are off.", "ok")
        elif self.settings.rig_kind != "sim" and last is not None and last["status"] == str(RunStatus.COMPLETED):
            self.set_line(
                "#run-line",
                f"Trial {last['index']} done ({last['cycles']} cycles). Heaters are off: hot swap now.",
                "warning",
            )
        else:
            kind = "error" if last is not None and last["status"] == str(RunStatus.FAULT) else "warning"
            self.set_line("#run-line", run.stopped_for[:1].upper() + run.stopped_for[1:] + ". Heaters are off.", kind)
        if last is not None and last["status"] == str(RunStatus.FAULT):
            fault = self.last_fault or FaultRecord("", last["reason"], "")
            title, what, todo = word_fault(fault.kind, fault.what, fault.todo, self.app.rig.info.backend)
            self.app.push_screen(
                FaultDialog(title, what, todo, "The campaign has stopped, heaters are off and the session is saved.")
            )
        self.refresh_bindings()
