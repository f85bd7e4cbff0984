"""Fatigue run and validation lift: each its own set-up, then the same live RunPanel.

The control loop runs in a procedure thread; the screen pulls its bounded buffer at the UI rate and
receives rare messages (cycle done, loop event, finished). ``RunScreen`` holds what both runs share
(start, pause, abort, the outcome and its fault dialog); each screen composes its own set-up and passes
its extra views to the panel. The decay fit after each cycle runs in a worker thread, never in the UI.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable

from textual import work
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.markup import escape
from textual.widgets import Button, Footer, Header, Input, Label, Select, Static

from ...analysis.fits import MIN_CYCLES, fit_decay
from ...control.calibration import extrapolation_warning
from ...control.listener import ForwardingListener
from ...control.planning import planned_cycle_s
from ...core.clock import HasSpeed
from ...core.faults import FaultRecord
from ...core.limits import LimitError
from ...core.status import RunStatus
from ...procedures import bench
from ...procedures.bench import ModelChoice
from ...procedures.fatigue import TrialError, TrialOptions, TrialSpec, resolve_session_path, run_trial
from ...procedures.lift import LiftListener, LiftOptions, run_lift
from ...procedures.progress import RunProgress
from ...procedures.resume import ResumePoint, resumed_session_path, run_resumed_trial
from ...rig.capabilities import applied_duties
from ...store.session import default_session_name
from ..faults import word_fault
from ..fields import FieldError, hint, initial, number, read
from ..messages import CycleDone, FitUpdated, LoopEvent, ProcedureFinished
from ..widgets.rig_bar import RigBar
from ..widgets.run_panel import RunPanel, fmt_duration
from ..widgets.trace import Trace
from .base import StepScreen
from .checklist import MARK
from .dialogs import ConfirmDialog, FaultDialog, OverrideDialog

BENIGN_EVENTS = {"start", "end", "heaters_off", "paused", "resumed", "force_saturated", "heat_held", "heat_released"}


class RunScreen(StepScreen):
    """A trial on one bundle. Subclasses give ``read_spec`` (their form) and ``run_procedure`` (the trial)."""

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
        self.session_meta: dict = {}  # the interlock's override, stored in the session
        self.loop_options: dict = {}  # from the model choice (its measured error sets the response check)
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
        {"start": self.action_start, "pause": self.action_pause, "abort": self.action_abort}[event.button.id]()

    # --- set-up -------------------------------------------------------------------------------------
    def form_values(self) -> tuple[str, float, int, int]:
        raise NotImplementedError

    def read_spec(self) -> TrialSpec:
        try:
            controller, t_set, cycles, channel = self.form_values()
        except (FieldError, LimitError) as exc:
            raise TrialError(str(exc)) from None
        spec = TrialSpec(
            controller=controller,
            t_set_c=t_set,
            cycles=cycles,
            bundle=self.bundle_id,
            channel=channel,
            seed=self.settings.seed,
            protocol=self.protocol,
        )
        spec.validate(self.app.rig.info.n_channels)
        return spec

    def choose_model(self, channel: int) -> tuple[ModelChoice, str, str]:
        """The bench's choice of model, the line that tells the technician about it, and that line's CSS class."""
        choice = bench.choose_model(self.app.rig, self.registry.get(self.bundle_id), channel=channel, strict=False)
        m = choice.model
        if choice.problem:
            return choice, f"The {choice.problem}.", "error"
        if choice.kind == "bundle":
            return (
                choice,
                (
                    f"Model: bundle {self.bundle_id}'s accepted calibration (T_amb {m.t_amb_c:.1f} degC, "
                    f"alpha1 {m.alpha1:.4f} /s, alpha2 {m.alpha2:.1f} degC/s)."
                ),
                "ok",
            )
        if choice.kind == "nominal":
            return choice, "Model: the rig's nominal model: this bundle is not calibrated yet (home: k).", "warning"
        return choice, "Model: the paper's coefficients: calibrate this bundle first (home: k).", "warning"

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
            spec = self.read_spec()
        except TrialError as exc:
            self.set_line("#setup-error", f"Cannot start: {exc}", "error")
            self.set_line("#estimate", "")
            return
        self.set_line("#setup-error", "")
        choice, model_text, model_kind = self.choose_model(spec.channel)
        per = planned_cycle_s(spec.controller, spec.t_set_c, choice.model, **spec.generator_params)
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
        warning = extrapolation_warning(choice.doc, spec.t_set_c)
        if warning:
            model_text, model_kind = f"{model_text}\nWarning: {warning}.", "warning"
        self.set_line("#model-line", model_text, model_kind)
        self.set_line("#bundle-line", *self.bundle_warning())

    def bundle_warning(self) -> tuple[str, str]:
        """Each trial uses a fresh bundle: say so when this one has already run cycles."""
        rec = self.registry.get(self.bundle_id)
        if rec is None or rec.cycles_done == 0:
            return "", ""
        return (
            f"Bundle {self.bundle_id} has already run {rec.cycles_done} cycles ({rec.state}): the method uses a "
            "fresh bundle per trial, so this run will not be comparable with a fresh one.",
            "warning",
        )

    # --- running ------------------------------------------------------------------------------------
    def action_start(self) -> None:
        if self.phase != "setup":
            return
        try:
            spec = self.read_spec()
            path = self.session_path_for(spec)
        except TrialError as exc:
            self.set_line("#setup-error", f"Cannot start: {exc}", "error")
            return
        warning, _ = self.bundle_warning()
        if not warning:
            self.gate(spec, path)
            return

        def answer(yes: bool | None) -> None:
            if yes and self.phase == "setup":
                self.gate(spec, path)

        self.app.push_screen(ConfirmDialog(f"{warning} Run it anyway?", "Run anyway", "Cancel", danger=False), answer)

    def session_path_for(self, spec: TrialSpec):
        """Where the run's session goes; TrialError when it exists already (nothing is ever overwritten)."""
        name = default_session_name(
            spec.bundle, f"{spec.protocol}_{spec.controller}", spec.t_set_c, now=self.settings.now()
        )
        return resolve_session_path(self.settings.sessions_dir, name, spec)

    def gate(self, spec: TrialSpec, path) -> None:
        """The bench's interlock (the real rig heats only a checked bundle, or with an override), then the
        summary of what will heat, confirmed, then the run."""
        from ...procedures.interlocks import InterlockError, heating_interlock, parse_override

        rec = self.registry.get(self.bundle_id)
        what = "the lift" if self.protocol == "lift" else "a fatigue run"
        try:
            warning, stored = heating_interlock(rec, self.bundle_id, self.settings.rig_kind, what)
        except InterlockError as refusal:

            def overridden(text: str | None) -> None:
                if text is None or self.phase != "setup":
                    return
                try:
                    again = heating_interlock(rec, self.bundle_id, self.settings.rig_kind, what, parse_override(text))
                except InterlockError as exc:
                    self.set_line("#setup-error", f"Cannot start: {exc}", "error")
                    return
                self.confirm_heating(spec, path, *again)

            self.app.push_screen(OverrideDialog(str(refusal)), overridden)
            return
        self.confirm_heating(spec, path, warning, stored)

    def confirm_heating(self, spec: TrialSpec, path, warning: str | None, override: dict | None) -> None:
        from ...procedures.interlocks import heating_summary

        meta = {"override": override} if override else {}
        if not self.settings.confirm_heating:
            self.begin(spec, path, meta)
            return
        choice, _, _ = self.choose_model(spec.channel)
        per = planned_cycle_s(spec.controller, spec.t_set_c, choice.model, **spec.generator_params)
        summary = heating_summary(
            bundle=spec.bundle,
            controller=spec.controller,
            t_set_c=spec.t_set_c,
            cycles=spec.cycles,
            expected_s=per * spec.cycles,
            model_source=choice.source,
            rig_kind=self.settings.rig_kind,
        )
        note = f"\n\nNote: {warning}." if warning else ""

        def answer(yes: bool | None) -> None:
            if yes and self.phase == "setup":
                self.begin(spec, path, meta)

        self.app.push_screen(
            ConfirmDialog(f"Start heating?\n\n{summary}.{note}", "Start heating", "Cancel", danger=False), answer
        )

    def begin(self, spec: TrialSpec, path, session_meta: dict | None = None) -> None:
        choice, _, _ = self.choose_model(spec.channel)
        rec = self.registry.get(self.bundle_id)
        app = self.app
        self.session_meta = dict(session_meta or {})  # read by run_procedure in its thread, set before it starts
        self.loop_options = choice.loop_options()

        def work(runner):
            return self.run_procedure(runner, app.rig, app.clock, spec, choice.model, choice.source, path, rec)

        try:  # one run per bundle and sessions folder, as on the command line: the runner lets it go at its end
            hold = bench.hold_bundle(self.registry, self.bundle_id)
        except bench.BenchError as exc:
            self.set_line("#setup-error", f"Cannot start: {exc}", "error")
            return
        try:
            self.show_running(spec, path, planned_cycle_s(spec.controller, spec.t_set_c, choice.model))
            self.start_runner(self.protocol, work, hold=hold)
        except BaseException:
            hold.release()
            raise

    def show_running(self, spec: TrialSpec, path, per_cycle_s: float) -> None:
        """The panel for a run of ``spec`` (also how tests show a run without a thread)."""
        self.spec, self.session_path = spec, path
        clock = self.app.clock
        simulated = clock.is_virtual or (isinstance(clock, HasSpeed) and clock.speed != 1.0)
        self.panel.begin(spec, path.name, RunProgress(spec.cycles, per_cycle_s), simulated)
        self.set_phase("running")
        self.set_focus(None)  # p and a must reach the screen, not a hidden field

    def run_procedure(self, runner, rig, clock, spec, model, source, path, rec):
        """In the procedure thread (never touches widgets)."""
        raise NotImplementedError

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
        spec = self.spec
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
        problem = bench.record_outcome(
            self.registry, self.bundle_id, self.session_path, result.cycles_completed, spec.t_set_c, spec.protocol
        )
        if problem:  # the session file is safe; only the registry entry is missing
            self.notify(problem, severity="error")
        duties = applied_duties(self.app.rig)
        off = "heaters off" + (f" (duties {', '.join(f'{d:g}' for d in duties)})" if duties is not None else "")
        what = (
            f"{result.cycles_completed} cycles"
            if result.status == RunStatus.COMPLETED
            else f"{result.reason}; {result.cycles_completed} cycles done"
        )
        outcome = {
            RunStatus.COMPLETED: "Run completed",
            RunStatus.ABORTED: "Run aborted",
            RunStatus.FAULT: "Run stopped by a fault",
        }.get(result.status, str(result.status))
        self.panel.finish(
            str(result.status),
            f"{outcome}: {what}, {off}. Saved to {self.session_path}.\nPress r for the report or escape for home.",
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


class FatigueScreen(RunScreen):
    protocol = "fatigue"

    def __init__(self, bundle_id: str) -> None:
        super().__init__(bundle_id)
        self.fit_shown_n = 0
        self._fit_busy = False
        self._fit_pending = False

    def compose(self) -> ComposeResult:
        s = self.settings
        yield Header(show_clock=False)
        yield RigBar(id="rig-bar")
        with VerticalScroll(id="fatigue"):
            yield Static(
                f"[b]Fatigue run for bundle {self.bundle_id}[/b]: blocked-force cycles under the "
                "predictive temperature supervisor.",
                classes="section",
            )
            with Vertical(id="setup"):
                with Horizontal(classes="field"):
                    yield Label("Generator", classes="field-label")
                    yield Select(
                        [("C1: temperature setpoint", "C1"), ("C2: fixed time", "C2")],
                        value="C1",
                        allow_blank=False,
                        id="controller",
                    )
                with Horizontal(classes="field"):
                    yield Label("T_SET (degC)", classes="field-label")
                    yield Input(f"{s.default_t_set_c:g}", id="t-set", type="number", placeholder=hint("t_set_c"))
                with Horizontal(classes="field"):
                    yield Label("Cycles", classes="field-label")
                    # not type="integer": that drops a typed "."
                    yield Input(str(s.default_cycles), id="cycles", placeholder=hint("cycles"))
                with Horizontal(classes="field"):
                    yield Label("Channel", classes="field-label")
                    yield Input(initial("channel"), id="channel", placeholder=hint("channel"))
                yield Static(id="setup-error", classes="line")
                yield Static(id="bundle-line", classes="line")
                yield Static(id="estimate", classes="hint")
                yield Static(id="model-line", classes="line")
            yield RunPanel(id="run")
            yield from self.buttons()
        yield Footer()

    def form_values(self) -> tuple[str, float, int, int]:
        """(controller, T_SET degC, cycles, channel) as typed; FieldError says what to fix."""
        # T_SET's range is the trial's (TrialSpec.validate: above 40 degC, at most the run's hard limit).
        t_set = number(self.query_one("#t-set", Input).value, "T_SET", initial("t_set_c"))
        # Strict whole numbers (core.limits reads "1e2" as 100), then the command line's ranges.
        cycles = read("cycles", self.query_one("#cycles", Input).value, "Cycles")
        channel = read("channel", self.query_one("#channel", Input).value, "Channel")
        return str(self.query_one("#controller", Select).value), t_set, cycles, channel

    def run_procedure(self, runner, rig, clock, spec, model, source, path, rec):
        options = TrialOptions(
            model_source=source,
            bundle_record=rec.to_dict() if rec else None,
            extra_metadata=self.session_meta or None,
            loop_options=self.loop_options,
        )
        result, _ = run_trial(spec, rig, clock, model, path, options=options, listener=runner)
        return result

    # --- the decay fit beside the cycle table -------------------------------------------------------
    def cycle_ended(self) -> None:
        n_ok = sum(1 for f in self.f_max if math.isfinite(f))
        if n_ok < MIN_CYCLES:
            self.panel.set_side(f"[b]Decay fit[/b]\nneeds {MIN_CYCLES} cycles with a force peak ({n_ok} so far)")
        else:
            self.request_fit()

    def request_fit(self) -> None:
        """One fit at a time; cycles that end meanwhile are folded into the next fit (full speed: many per fit)."""
        if self._fit_busy:
            self._fit_pending = True
            return
        self._fit_busy, self._fit_pending = True, False
        self.fit_in_thread(list(self.cycle_nums), list(self.f_max))

    @work(thread=True, group="fit", exit_on_error=False)
    def fit_in_thread(self, cycles: list[int], f_max: list[float]) -> None:
        try:
            fit = fit_decay(cycles, f_max)
        except Exception as exc:  # a fit failure must not end the run: show it instead
            from ...analysis.fits import DecayFit

            fit = DecayFit("no_convergence", f"fit failed: {exc}", "rmse", len(cycles))
        self.post_message(FitUpdated(len(cycles), fit))

    def on_fit_updated(self, message: FitUpdated) -> None:
        self._fit_busy = False
        if self._fit_pending:
            self.request_fit()
        if message.n_cycles < self.fit_shown_n:
            return  # an older fit finishing late
        self.fit_shown_n = message.n_cycles
        fit = message.fit
        if fit.ok:
            lo, hi = fit.f_inf_ci_n
            self.panel.set_side(
                f"[b]Decay fit after {message.n_cycles} cycles[/b] ({fit.model} exponential)\n"
                f"F_inf = c = [b]{fit.f_inf_n:.3f} N[/b]\n95 % interval [{lo:.3f}, {hi:.3f}] N\n"
                f"RMSE {fit.rmse_n:.4f} N" + (f"\n[dim]{escape(fit.message)}[/dim]" if fit.message else "")
            )
        elif fit.has_fit:  # numbers exist but are not to be trusted yet: say so first
            lo, hi = fit.f_inf_ci_n
            self.panel.set_side(
                f"[b]Decay fit after {message.n_cycles} cycles[/b] ({fit.model} exponential)\n"
                f"[b]{fit.status.replace('_', ' ')}[/b]: {escape(fit.message)}\n"
                f"[dim]F_inf so far {fit.f_inf_n:.3f} N, 95 % interval [{lo:.3f}, {hi:.3f}] N[/dim]"
            )
        else:
            self.panel.set_side(f"[b]Decay fit after {message.n_cycles} cycles[/b]\n{escape(fit.message)}")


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
        spec = self.point.resumed_spec()
        spec.validate(self.app.rig.info.n_channels)
        return spec

    def session_path_for(self, spec: TrialSpec):
        return resumed_session_path(self.point, self.settings.sessions_dir)

    def bundle_warning(self) -> tuple[str, str]:
        return "", ""  # the same bundle goes on: that is the point of resuming

    def begin(self, spec: TrialSpec, path, session_meta: dict | None = None) -> None:
        if not self._dead_run_recorded:  # the dead run never reached the registry: its cycles go in now, once
            self._dead_run_recorded = True
            problem = bench.record_outcome(
                self.registry, spec.bundle, self.point.path, self.point.cycles_done_here, spec.t_set_c, "fatigue"
            )
            if problem:
                self.notify(problem, severity="warning", markup=False)
        super().begin(spec, path, session_meta)

    def run_procedure(self, runner, rig, clock, spec, model, source, path, rec):
        options = TrialOptions(
            model_source=source,
            bundle_record=rec.to_dict() if rec else None,
            extra_metadata=self.session_meta or None,
            loop_options=self.loop_options,
            stop_rule=self.point.stop_rule(),  # the trial keeps the end-of-test rule it ran with
        )
        # The bundle's run lock is held by ``begin`` for the runner's whole life, as for every fatigue run.
        result, _ = run_resumed_trial(self.point, rig, clock, model, path, options=options, listener=runner)
        return result


class _LiftScreenListener(ForwardingListener, LiftListener):
    """The runner hears the run; the lift screen's buffer hears the tracked tip."""

    def __init__(self, runner, screen: LiftScreen) -> None:
        super().__init__(runner)
        self.screen = screen

    def on_displacement(self, point, cycle: int) -> None:
        self.screen.add_displacement([(point.t_s, point.d_mm, cycle)])


LIFT_STEPS = [
    "Limb laid on its side so the tip moves freely in the camera's view",
    "50 g mass fixed at the limb's tip",
    "Camera aimed at the limb, whole travel in view, focus and exposure set",
    "AprilTags on the limb visible (not glared, not covered)",
    "Generator C1 at T_SET 140 degC (set by this screen)",
    "50 cycles (set by this screen)",
]


class LiftScreen(RunScreen):
    """The 50 g validation lift: its set-up checklist, then a C1 run with a displacement view.

    The run is ``procedures.lift.run_lift``: the AprilTag tracker runs in its own process (the synthetic
    camera on the simulated rig, whose limb then moves freely against the 50 g load) and feeds
    ``add_displacement`` (thread-safe); until the first sample arrives the area says "waiting for tracker".
    """

    protocol = "lift"
    AUTO_FOCUS = None  # enter ticks the set-up steps
    LIFT_T_SET_C = 140.0
    BINDINGS = [Binding("enter", "tick", "Tick step")] + RunScreen.BINDINGS

    def __init__(self, bundle_id: str) -> None:
        super().__init__(bundle_id)
        self.ticked = [False] * len(LIFT_STEPS)
        self.displacement: deque[tuple] = deque(maxlen=2048)
        self.tracker_seen = False
        self.peaks: dict[int, float] = {}  # cycle -> largest tracked displacement so far (mm)
        self.lift_outcome = None

    def compose(self) -> ComposeResult:
        yield Header(show_clock=False)
        yield RigBar(id="rig-bar")
        with VerticalScroll(id="fatigue"):
            yield Static(
                f"[b]Validation lift for bundle {self.bundle_id}[/b]: 50 g at the tip, C1 at 140 degC, "
                f"{self.settings.lift_cycles} cycles, tip tracked with AprilTags.",
                classes="section",
            )
            with Vertical(id="setup"):
                yield Static(id="lift-steps", classes="panel")
                yield Static(
                    f"Fixed by the method: generator C1, T_SET {self.LIFT_T_SET_C:g} degC, "
                    f"{self.settings.lift_cycles} cycles.",
                    id="lift-fixed",
                    classes="hint",
                )
                with Horizontal(classes="field"):
                    yield Label("Channel", classes="field-label")
                    yield Input(initial("channel"), id="channel", placeholder=hint("channel"))
                yield Static(id="setup-error", classes="line")
                yield Static(id="bundle-line", classes="line")
                yield Static(id="estimate", classes="hint")
                yield Static(id="model-line", classes="line")
            yield RunPanel(
                Trace("Tip displacement", "mm", ".1f", id="tr-disp"),
                Static(
                    "waiting for tracker: the AprilTag tracker is starting (a few seconds)",
                    id="disp-status",
                    classes="line -warning",
                ),
                id="run",
            )
            yield from self.buttons()
        yield Footer()

    def form_values(self) -> tuple[str, float, int, int]:
        channel = read("channel", self.query_one("#channel", Input).value, "Channel")
        return "C1", self.LIFT_T_SET_C, self.settings.lift_cycles, channel

    def bundle_warning(self) -> tuple[str, str]:
        rec = self.registry.get(self.bundle_id)
        if rec is None or not any("_lift_" in str(p) for p in rec.sessions):
            return "", ""
        return f"Bundle {self.bundle_id} has already been lifted: a second lift ages it further.", "warning"

    def on_mount(self) -> None:
        super().on_mount()
        self.query_one("#tr-disp").display = False
        self.draw_steps()

    def draw_steps(self) -> None:
        nxt = next((i for i, t in enumerate(self.ticked) if not t), None)
        lines = [
            (MARK["done"] if t else (MARK["current"] if i == nxt else MARK["pending"])) + f" {i + 1}. {s}"
            for i, (s, t) in enumerate(zip(LIFT_STEPS, self.ticked))
        ]
        lines.append(
            "Press [b]enter[/b] to tick the marked step."
            if nxt is not None
            else "Set-up complete. Press [b]ctrl+s[/b] to start the lift."
        )
        self.query_one("#lift-steps", Static).update("\n".join(lines))

    def check_action(self, action: str, parameters) -> bool | None:
        if action == "tick":
            return self.phase == "setup" and not all(self.ticked)
        return super().check_action(action, parameters)

    def on_input_submitted(self, event: Input.Submitted) -> None:
        self.action_tick()

    def action_tick(self) -> None:
        nxt = next((i for i, t in enumerate(self.ticked) if not t), None)
        if nxt is not None and self.phase == "setup":
            self.ticked[nxt] = True
            self.draw_steps()
            self.refresh_bindings()

    def action_start(self) -> None:
        if not all(self.ticked):
            self.set_line("#setup-error", "Cannot start: tick every set-up step first (enter).", "error")
            return
        super().action_start()

    def run_procedure(self, runner, rig, clock, spec, model, source, path, rec):
        with bench.lift_load(rig):  # the limb on its side: free motion, no force plate
            result, _, outcome = run_lift(
                spec,
                rig,
                clock,
                model,
                path,
                lift=LiftOptions(camera=self.settings.camera),
                options=TrialOptions(
                    model_source=source,
                    bundle_record=rec.to_dict() if rec else None,
                    extra_metadata=self.session_meta or None,
                    loop_options=self.loop_options,
                ),
                listener=_LiftScreenListener(runner, self),
            )
        self.lift_outcome = outcome
        return result

    # --- the tracker's hook -------------------------------------------------------------------------
    def add_displacement(self, samples: Iterable[tuple]) -> None:
        """(t_s, displacement_mm[, cycle]) from the tip tracker. Safe from any thread (a bounded deque)."""
        self.displacement.extend(samples)

    def cycle_ended(self) -> None:
        self.show_peaks()

    def show_peaks(self) -> None:
        """No force plate in the lift: the side panel shows each cycle's peak tip displacement."""
        done = [c for c in sorted(self.peaks) if c in set(self.cycle_nums)]
        if not done:
            self.panel.set_side("[b]Peak tip displacement[/b]\nshown per cycle once a cycle with tracking has ended")
            return
        values = [self.peaks[c] for c in done]
        mean = sum(values) / len(values)
        sd = (sum((v - mean) ** 2 for v in values) / (len(values) - 1)) ** 0.5 if len(values) > 1 else 0.0
        last = "  ".join(f"{c}: {self.peaks[c]:.1f}" for c in done[-6:])
        self.panel.set_side(
            f"[b]Peak tip displacement[/b] over {len(values)} cycles\nmean [b]{mean:.1f} mm[/b], "
            f"sd {sd:.1f} mm\n[dim]last cycles (mm): {last}[/dim]"
        )

    def pull_live(self) -> None:
        super().pull_live()
        new = []
        while self.displacement:
            new.append(self.displacement.popleft())
        if new:
            if not self.tracker_seen:
                self.tracker_seen = True
                self.query_one("#tr-disp").display = True
                status = self.query_one("#disp-status", Static)
                status.update("tracker connected")
                status.set_class(False, "-warning")
            self.query_one("#tr-disp", Trace).push(item[1] for item in new)
            for item in new:
                if len(item) > 2 and item[2] >= 1 and math.isfinite(item[1]):
                    self.peaks[item[2]] = max(self.peaks.get(item[2], 0.0), item[1])
            self.show_peaks()  # tracking lags the loop a little: peaks keep growing after a cycle's end
