"""What the fatigue run, the resumed trial and the validation lift share: ``RunScreen``.

The control loop runs in a procedure thread; the screen pulls its bounded buffer at the UI rate and
receives rare messages (cycle done, loop event, finished). ``RunScreen`` holds what the runs share (the
questions before heating, start, pause, abort, the outcome and its fault dialog), asking the run service
(``procedures.run_service``) for everything but the showing; each screen (``fatigue.py``, ``resume.py``,
``lift.py``) composes its own set-up and passes its extra views to the panel.
"""

from __future__ import annotations

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal
from textual.widgets import Button, Input, Select, Static

from ...core.clock import HasSpeed
from ...core.faults import FaultRecord
from ...core.limits import LimitError
from ...core.status import RunStatus
from ...procedures import bench
from ...procedures.fatigue import TrialError, TrialSpec, resolve_session_path
from ...procedures.interlocks import InterlockError, parse_override
from ...procedures.progress import RunProgress
from ...procedures.resume import ResumePoint
from ...procedures.run_service import RunExtras, RunPlan, RunSession, prepare_run
from ...rig.capabilities import applied_duties
from ...store.session import default_session_name
from ..faults import word_fault
from ..fields import FieldError
from ..messages import CycleDone, LoopEvent, ProcedureFinished
from ..widgets.rig_bar import RigBar
from ..widgets.run_panel import RunPanel, fmt_duration
from .base import StepScreen
from .dialogs import ConfirmDialog, FaultDialog, OverrideDialog

BENIGN_EVENTS = {"start", "end", "heaters_off", "paused", "resumed", "force_saturated", "heat_held", "heat_released"}


def sentence(text: str) -> str:
    """A warning of the plan (worded as the CLI says it) as the screen shows it: capitalised, with a full stop."""
    return text[:1].upper() + text[1:] + ("" if text.endswith(".") else ".") if text else ""


class RunScreen(StepScreen):
    """A trial on one bundle. Subclasses give ``form_values`` (their form) and compose their set-up; the run
    service (``procedures.run_service``) gives the questions before heating and runs the trial."""

    bundle_id: str  # opened on a bundle: SmaApp.open_step needs one

    protocol = "fatigue"
    BINDINGS = [
        Binding("ctrl+s", "start", "Start"),
        Binding("p", "pause", "Pause/resume"),
        Binding("a", "abort", "Abort"),
        Binding("r", "report", "Report"),
        Binding("escape", "back", "Back / abort"),
    ]

    def __init__(self, bundle_id: str) -> None:
        super().__init__(bundle_id)
        self.phase = "setup"
        self.run_session: RunSession | None = None  # the run service's session of the run (``begin``)
        self.spec: TrialSpec | None = None
        self.session_path = None
        self.cycle_nums: list[int] = []
        self.f_max: list[float] = []
        self.pause_requested = False
        self.paused = False
        self.last_fault: FaultRecord | None = None
        self.result = None

    # --- pieces both layouts use --------------------------------------------------------------------
    def buttons(self) -> ComposeResult:
        with Horizontal(classes="buttons"):
            yield Button("Start (ctrl+s)", id="start", variant="primary")
            yield Button("Pause/resume (p)", id="pause")
            yield Button("Abort (a)", id="abort", variant="error")

    @property
    def panel(self) -> RunPanel:
        return self.query_one(RunPanel)

    @property
    def last_record(self):
        return self.panel.last_record

    @property
    def fault_text(self) -> str:
        return self.panel.outcome_text

    def on_mount(self) -> None:
        for b in self.query(Button):
            b.can_focus = False
        for inp in self.query(Input):
            inp.cursor_blink = self.settings.animations
        self.set_phase("setup")
        self.update_estimate()
        first = self.query("#setup Input")
        if first:
            first.first().focus()  # typed text goes to the form, not nowhere

    def set_phase(self, phase: str) -> None:
        self.phase = phase
        self.query_one("#setup").display = phase == "setup"
        self.panel.display = phase != "setup"
        self.query_one("#start", Button).display = phase == "setup"
        self.query_one("#pause", Button).display = phase == "running"
        self.query_one("#abort", Button).display = phase == "running"
        self.refresh_bindings()

    def check_action(self, action: str, parameters) -> bool | None:
        if action == "start":
            return self.phase == "setup"
        if action in ("pause", "abort"):
            return self.phase == "running"
        if action == "report":
            return self.phase == "finished"
        return True

    def on_button_pressed(self, event: Button.Pressed) -> None:
        assert event.button.id is not None  # every button here has an id
        {"start": self.action_start, "pause": self.action_pause, "abort": self.action_abort}[event.button.id]()

    # --- set-up -------------------------------------------------------------------------------------
    def form_values(self) -> tuple[str, float, int, int]:
        raise NotImplementedError

    def read_spec(self) -> TrialSpec:
        """The trial as the form gives it (the run service validates it: ``plan_run``)."""
        try:
            controller, t_set, cycles, channel = self.form_values()
        except (FieldError, LimitError) as exc:
            raise TrialError(str(exc)) from None
        return TrialSpec(
            controller=controller,
            t_set_c=t_set,
            cycles=cycles,
            bundle=self.bundle_id,
            channel=channel,
            seed=self.settings.seed,
            protocol=self.protocol,
        )

    @property
    def resume_point(self) -> ResumePoint | None:
        """A resumed trial's dead session (None: a new trial)."""
        return None

    def plan_run(self) -> RunPlan:
        """The run service's questions for the form's trial on the app's rig; TrialError says what to fix."""
        return prepare_run(
            self.read_spec(),
            self.registry,
            rig_kind=self.settings.rig_kind,
            rig=self.app.rig,
            strict=False,  # an unusable stored model: the paper's, and the model line says why
            resume=self.resume_point,
        )

    def model_line(self, plan: RunPlan) -> tuple[str, str]:
        """The line that tells the technician about the plan's model, and that line's CSS class."""
        choice = plan.choice
        assert choice is not None
        m = choice.model
        if choice.problem:
            return f"The {choice.problem}.", "error"
        if choice.kind == "bundle":
            return (
                f"Model: bundle {self.bundle_id}'s accepted calibration (T_amb {m.t_amb_c:.1f} degC, "
                f"alpha1 {m.alpha1:.4f} /s, alpha2 {m.alpha2:.1f} degC/s).",
                "ok",
            )
        if choice.kind == "nominal":
            return "Model: the rig's nominal model: this bundle is not calibrated yet (home: k).", "warning"
        return "Model: the paper's coefficients: calibrate this bundle first (home: k).", "warning"

    def on_input_changed(self, event: Input.Changed) -> None:
        self.update_estimate()

    def on_select_changed(self, event: Select.Changed) -> None:
        self.update_estimate()

    def set_line(self, wid: str, text: str, kind: str = "") -> None:
        """A hint line whose colour comes from a CSS class (-ok, -warning, -error), never from markup."""
        line = self.query_one(wid, Static)
        line.update(text)
        line.display = bool(text)  # an empty line takes no room (80x24)
        for k in ("ok", "warning", "error"):
            line.set_class(k == kind, f"-{k}")

    def update_estimate(self) -> None:
        if self.phase != "setup":
            return
        try:
            plan = self.plan_run()
        except TrialError as exc:
            self.set_line("#setup-error", f"Cannot start: {exc}", "error")
            self.set_line("#estimate", "")
            return
        self.set_line("#setup-error", "")
        spec, per = plan.spec, plan.per_cycle_s
        total = per * spec.cycles
        clock = self.app.clock
        wall = ""
        if clock.is_virtual:
            wall = " of simulated time (the simulated rig runs it as fast as it can)"
        elif isinstance(clock, HasSpeed) and clock.speed != 1.0:
            wall = f" of rig time, {fmt_duration(total / clock.speed)} at {clock.speed:g}x"
        self.set_line(
            "#estimate",
            f"Expected duration: about {fmt_duration(total)}{wall} ({spec.cycles} cycles x "
            f"about {per:.0f} s, planned with the model; hard limit {spec.hard_limit_c:g} degC). "
            "Press ctrl+s to start.",
        )
        model_text, model_kind = self.model_line(plan)
        if plan.extrapolation:
            model_text, model_kind = f"{model_text}\nWarning: {plan.extrapolation}.", "warning"
        self.set_line("#model-line", model_text, model_kind)
        said = " ".join(sentence(w) for w in plan.warnings)  # the CLI's warning lines, as sentences
        self.set_line("#bundle-line", said, "warning" if said else "")

    # --- running ------------------------------------------------------------------------------------
    def action_start(self) -> None:
        """The run service's questions in turn: a bundle that ran before, the interlock, the heating summary."""
        if self.phase != "setup":
            return
        try:
            plan = self.plan_run()
            path = self.session_path_for(plan.spec)
        except TrialError as exc:
            self.set_line("#setup-error", f"Cannot start: {exc}", "error")
            return
        if not plan.reuse_warning:
            self.gate(plan, path)
            return

        def answer(yes: bool | None) -> None:
            if yes and self.phase == "setup":
                self.gate(plan, path)

        self.app.push_screen(
            ConfirmDialog(f"{sentence(plan.reuse_warning)} Run it anyway?", "Run anyway", "Cancel", danger=False),
            answer,
        )

    def session_path_for(self, spec: TrialSpec):
        """Where the run's session goes; TrialError when it exists already (nothing is ever overwritten)."""
        name = default_session_name(
            spec.bundle, f"{spec.protocol}_{spec.controller}", spec.t_set_c, now=self.settings.now()
        )
        return resolve_session_path(self.settings.sessions_dir, name, spec)

    def gate(self, plan: RunPlan, path) -> None:
        """The bench's interlock (the real rig heats only a checked bundle, or with an override), then the
        summary of what will heat, confirmed, then the run."""
        if plan.refusal is None:
            self.confirm_heating(plan, path)
            return

        def overridden(text: str | None) -> None:
            if text is None or self.phase != "setup":
                return
            try:
                allowed = plan.allow(parse_override(text))
            except InterlockError as exc:
                self.set_line("#setup-error", f"Cannot start: {exc}", "error")
                return
            self.confirm_heating(allowed, path)

        self.app.push_screen(OverrideDialog(plan.refusal), overridden)

    def confirm_heating(self, plan: RunPlan, path) -> None:
        if not self.settings.confirm_heating:
            self.begin(plan, path)
            return
        summary = plan.summary(expected_s=plan.per_cycle_s * plan.spec.cycles)
        note = f"\n\nNote: {plan.interlock_warning}." if plan.interlock_warning else ""

        def answer(yes: bool | None) -> None:
            if yes and self.phase == "setup":
                self.begin(plan, path)

        self.app.push_screen(
            ConfirmDialog(f"Start heating?\n\n{summary}.{note}", "Start heating", "Cancel", danger=False), answer
        )

    def begin(self, plan: RunPlan, path) -> None:
        """The run service's session under the bundle's run lock (the runner lets it go when its thread ends)."""
        app = self.app
        try:  # one run per bundle and sessions folder, as on the command line
            hold = bench.hold_bundle(self.registry, self.bundle_id)
        except bench.BenchError as exc:
            self.set_line("#setup-error", f"Cannot start: {exc}", "error")
            return
        try:
            plan = plan.reread(self.registry).on_rig(app.rig, strict=False)
            session = RunSession(
                plan, self.registry, app.rig, app.clock, path, hold=hold, shared_rig=True, extras=self.run_extras()
            )
            self.run_session = session  # read by run_procedure in its thread, set before it starts
            self.session_started(session)
            self.show_running(session.spec, path, plan.per_cycle_s)
            self.start_runner(self.protocol, lambda runner: self.run_procedure(runner, session), hold=hold, swap=False)
        except BaseException:
            hold.release()
            raise

    def run_extras(self) -> RunExtras:
        """What the screen adds to the run (the lift's camera, a resumed trial's end-of-test rule)."""
        return RunExtras()

    def session_started(self, session: RunSession) -> None:
        """Override: the session exists and holds the bundle; the procedure has not started."""

    def show_running(self, spec: TrialSpec, path, per_cycle_s: float) -> None:
        """The panel for a run of ``spec`` (also how tests show a run without a thread)."""
        self.spec, self.session_path = spec, path
        clock = self.app.clock
        simulated = clock.is_virtual or (isinstance(clock, HasSpeed) and clock.speed != 1.0)
        self.panel.begin(spec, path.name, RunProgress(spec.cycles, per_cycle_s), simulated)
        self.set_phase("running")
        self.set_focus(None)  # p and a must reach the screen, not a hidden field

    def run_listener(self, runner):
        """Who hears the run: the runner (the lift's screen hears the tracked tip too)."""
        return runner

    def run_procedure(self, runner, session: RunSession):
        """In the procedure thread (never touches widgets): the session starts, runs and records the outcome."""
        return session.run(self.run_listener(runner)).result

    def pull_live(self) -> None:
        recs = self.runner.drain() if self.runner else []
        self.show_records(recs)

    def show_records(self, recs) -> None:
        if recs:
            self.panel.show_records(recs)
            self.query_one(RigBar).show_step(recs[-1])

    def on_cycle_done(self, message: CycleDone) -> None:
        c = message.summary
        self.cycle_nums.append(c.cycle)
        self.f_max.append(c.f_max_n)
        self.panel.add_cycle(c)
        self.cycle_ended()

    def cycle_ended(self) -> None:
        """What the side panel shows after a cycle (the fit; the lift's peaks)."""

    def on_loop_event(self, message: LoopEvent) -> None:
        kind = message.kind
        if kind == "paused":
            self.paused = True
        elif kind == "resumed":
            self.paused = False
            self.pause_requested = False
        elif kind == "force_saturated":
            self.notify(message.text, severity="warning")
        elif kind not in BENIGN_EVENTS:
            # shown in a dialog once the run has stopped (heaters off)
            self.last_fault = message.fault or FaultRecord(kind, message.text, "")
        self.show_state()

    def show_state(self) -> None:
        if self.phase == "running":
            self.panel.state = "paused" if self.paused else "pausing" if self.pause_requested else "running"

    def action_pause(self) -> None:
        loop = self.runner.loop if self.runner else None
        if self.phase != "running" or loop is None:
            return
        if self.pause_requested or self.paused:
            loop.resume()
            self.pause_requested = False
        else:
            loop.request_pause()
            self.pause_requested = True
        self.show_state()

    def action_abort(self) -> None:
        self.ask_abort()

    def aborting(self) -> None:
        self.panel.state = "aborting"

    def procedure_finished(self, message: ProcedureFinished) -> None:
        self.set_phase("finished")
        self.result = result = message.result
        if message.error is not None:
            self.panel.finish("error", f"The run stopped on an error: {message.error}. Heaters are off.")
            self.app.push_screen(
                FaultDialog(
                    "Run stopped on an error",
                    str(message.error),
                    "note what was happening, check the rig connection, then start a new run",
                )
            )
            return
        outcome = self.run_session.outcome if self.run_session is not None else None
        problem = outcome.registry_problem if outcome is not None else ""  # recorded by the session, in its thread
        if problem:  # the session file is safe; only the registry entry is missing
            self.notify(problem, severity="error")
        duties = applied_duties(self.app.rig)
        off = "heaters off" + (f" (duties {', '.join(f'{d:g}' for d in duties)})" if duties is not None else "")
        what = (
            f"{result.cycles_completed} cycles"
            if result.status == RunStatus.COMPLETED
            else f"{result.reason}; {result.cycles_completed} cycles done"
        )
        said = {
            RunStatus.COMPLETED: "Run completed",
            RunStatus.ABORTED: "Run aborted",
            RunStatus.FAULT: "Run stopped by a fault",
        }.get(result.status, str(result.status))
        self.panel.finish(
            str(result.status),
            f"{said}: {what}, {off}. Saved to {self.session_path}.\nPress r for the report or escape for home.",
        )
        if result.status == RunStatus.FAULT:
            fault = self.last_fault or FaultRecord("", result.reason, "")
            title, what, todo = word_fault(fault.kind, fault.what, fault.todo, self.app.rig.info.backend)
            self.app.push_screen(
                FaultDialog(title, what, todo, "The run has stopped, heaters are off and the session is saved.")
            )

    def action_report(self) -> None:
        if self.phase == "finished":
            self.app.pop_screen()
            self.app.open_step("report")
