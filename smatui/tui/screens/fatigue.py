"""Fatigue run (and the validation lift): set-up with the expected duration, then the live run.

The control loop runs in a procedure thread; this screen pulls its bounded buffer at the UI rate and
receives rare messages (cycle done, loop event, finished). The decay fit after each cycle runs in a
worker thread too, never in the UI thread.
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
from textual.widgets import Button, DataTable, Footer, Header, Input, Label, ProgressBar, Select, Static

from ...analysis.fits import MIN_CYCLES, fit_decay
from ...control.calibration import extrapolation_warning
from ...control.generators import make_generator
from ...control.listener import ForwardingListener
from ...core.clock import HasSpeed
from ...core.faults import FaultRecord
from ...core.limits import LimitError, parse
from ...core.phases import Phase
from ...core.status import RunStatus
from ...procedures import bench
from ...procedures.bench import ModelChoice
from ...procedures.fatigue import TrialError, TrialOptions, TrialSpec, resolve_session_path, run_trial
from ...procedures.lift import LiftListener, LiftOptions, run_lift
from ...rig.capabilities import applied_duties
from ...store.session import default_session_name
from ..messages import CycleDone, FitUpdated, LoopEvent, ProcedureFinished
from ..widgets.trace import Trace
from .base import StepScreen, fmt_duration
from .dialogs import FaultDialog

FAULT_KINDS = {"sensor_fault", "overtemp", "sensor_stuck", "force_fault", "lost_link", "heat_timeout", "cool_timeout"}
FAULT_TITLES = {
    "sensor_fault": "Thermocouple fault", "overtemp": "Over-temperature", "sensor_stuck": "Frozen temperature reading",
    "force_fault": "Load cell saturated", "lost_link": "Link to the rig lost", "heat_timeout": "Setpoint never reached",
    "cool_timeout": "Wire did not cool down", "firmware_cutoff": "The board switched a heater off",
    "watchdog": "The board's link watchdog tripped", "stale_data": "No fresh data from the rig",
}
BENIGN_EVENTS = {"start", "end", "heaters_off", "paused", "resumed", "force_saturated"}


class FatigueScreen(StepScreen):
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
        self.spec: TrialSpec | None = None
        self.session_path = None
        self.cycle_nums: list[int] = []
        self.f_max: list[float] = []
        self.last_cycle_end_s = 0.0
        self.expected_cycle_s = 0.0
        self.last_record = None
        self.pause_requested = False
        self.paused = False
        self.fault_text = ""
        self.fit_shown_n = 0
        self.last_fault: FaultRecord | None = None
        self._fit_busy = False
        self._fit_pending = False

    # --- layout -------------------------------------------------------------------------------------
    def setup_fields(self) -> ComposeResult:
        s = self.settings
        with Horizontal(classes="field"):
            yield Label("Generator", classes="field-label")
            yield Select([("C1: temperature setpoint", "C1"), ("C2: fixed time", "C2")], value="C1",
                         allow_blank=False, id="controller")
        with Horizontal(classes="field"):
            yield Label("T_SET (degC)", classes="field-label")
            yield Input(f"{s.default_t_set_c:g}", id="t-set", type="number")
        with Horizontal(classes="field"):
            yield Label("Cycles", classes="field-label")
            yield Input(str(s.default_cycles), id="cycles", type="integer")
        with Horizontal(classes="field"):
            yield Label("Channel", classes="field-label")
            yield Input("0", id="channel", type="integer")

    def title_text(self) -> str:
        return (f"[b]Fatigue run for bundle {self.bundle_id}[/b]: blocked-force cycles under the predictive "
                "temperature supervisor.")

    def compose(self) -> ComposeResult:
        yield Header(show_clock=False)
        with VerticalScroll(id="fatigue"):
            yield Static(self.title_text(), classes="section")
            with Vertical(id="setup"):
                yield from self.setup_fields()
                yield Static(id="estimate", classes="hint")
                yield Static(id="model-line", classes="hint")
                yield Static(id="setup-error", classes="error")
            with Vertical(id="run"):
                yield Static(id="run-status", classes="panel")
                yield ProgressBar(id="progress", show_eta=False)
                yield Trace("Temperature", "degC", id="tr-temp", ref_label="T_SET")
                yield Trace("Force", "N", ".3f", id="tr-force")
                yield Trace("Duty", "", ".2f", id="tr-duty", lo=0.0, hi=1.0)
                yield from self.extra_run_widgets()
                with Horizontal(id="run-lower"):
                    yield DataTable(id="cycle-table", zebra_stripes=True)
                    yield Static(id="fit", classes="panel")
            with Horizontal(classes="buttons"):
                yield Button("Start (ctrl+s)", id="start", variant="primary")
                yield Button("Pause/resume (p)", id="pause")
                yield Button("Abort (a)", id="abort", variant="error")
        yield Footer()

    def extra_run_widgets(self) -> ComposeResult:
        return iter(())

    def on_mount(self) -> None:
        for b in self.query(Button):
            b.can_focus = False
        for inp in self.query(Input):
            inp.cursor_blink = self.settings.animations
        table = self.query_one("#cycle-table", DataTable)
        table.add_columns("Cycle", "F_max N", "T_max degC", "Limited %")
        self.set_phase("setup")
        self.update_estimate()

    def set_phase(self, phase: str) -> None:
        self.phase = phase
        self.query_one("#setup").display = phase == "setup"
        self.query_one("#run").display = phase != "setup"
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
    def read_spec(self) -> TrialSpec:
        try:
            t_set = float(self.query_one("#t-set", Input).value)
        except ValueError:
            raise TrialError("T_SET must be a number of degrees Celsius, e.g. 140") from None
        try:  # the same ranges as the command line (core.limits)
            cycles = parse("cycles", self.query_one("#cycles", Input).value, "cycles")
            channel = parse("channel", self.query_one("#channel", Input).value, "channel")
        except LimitError as exc:
            raise TrialError(str(exc)) from None
        controller = self.query_one("#controller", Select).value
        spec = TrialSpec(controller=str(controller), t_set_c=t_set, cycles=cycles, bundle=self.bundle_id,
                         channel=channel, seed=self.settings.seed, protocol=self.protocol)
        spec.validate(self.app.rig.info.n_channels)
        return spec

    def choose_model(self, channel: int) -> tuple[ModelChoice, str]:
        """The bench's choice of model, and the line that tells the technician about it."""
        choice = bench.choose_model(self.app.rig, self.registry.get(self.bundle_id), channel=channel, strict=False)
        m = choice.model
        if choice.problem:
            line = f"[red]The {choice.problem}.[/red]"
        elif choice.kind == "bundle":
            line = (f"Model: bundle {self.bundle_id}'s accepted calibration "
                    f"(T_amb {m.t_amb_c:.1f} degC, alpha1 {m.alpha1:.4f} /s, alpha2 {m.alpha2:.1f} degC/s).")
        elif choice.kind == "nominal":
            line = "[yellow]Model: the rig's nominal model: this bundle is not calibrated yet (home: k).[/yellow]"
        else:
            line = "[yellow]Model: the paper's coefficients: calibrate this bundle first (home: k).[/yellow]"
        return choice, line

    def on_input_changed(self, event: Input.Changed) -> None:
        self.update_estimate()

    def on_select_changed(self, event: Select.Changed) -> None:
        self.update_estimate()

    def update_estimate(self) -> None:
        if self.phase != "setup":
            return
        err = self.query_one("#setup-error", Static)
        est = self.query_one("#estimate", Static)
        try:
            spec = self.read_spec()
        except TrialError as exc:
            err.update(f"[b]Cannot start:[/b] {exc}")
            est.update("")
            return
        err.update("")
        gen = make_generator(spec.controller, spec.t_set_c, spec.cycles, **spec.generator_params)
        per = gen.expected_cycle_s()
        total = per * spec.cycles
        clock = self.app.clock
        wall = ""
        if clock.is_virtual:
            wall = " of simulated time (the simulated rig runs it as fast as it can)"
        elif isinstance(clock, HasSpeed) and clock.speed != 1.0:
            wall = f" of rig time, {fmt_duration(total / clock.speed)} at {clock.speed:g}x"
        est.update(f"Expected duration: about [b]{fmt_duration(total)}[/b]{wall} "
                   f"({spec.cycles} cycles x about {per:.0f} s; hard limit {spec.hard_limit_c:g} degC). "
                   "Press [b]ctrl+s[/b] to start.")
        choice, line = self.choose_model(spec.channel)
        warning = extrapolation_warning(choice.doc, spec.t_set_c)
        self.query_one("#model-line", Static).update(f"{line}\n[yellow]Warning: {warning}.[/yellow]" if warning else line)

    # --- running ------------------------------------------------------------------------------------
    def action_start(self) -> None:
        if self.phase != "setup":
            return
        try:
            spec = self.read_spec()
            name = default_session_name(spec.bundle, f"{spec.protocol}_{spec.controller}", spec.t_set_c,
                                        now=self.settings.now())
            path = resolve_session_path(self.settings.sessions_dir, name, spec)
        except TrialError as exc:
            self.query_one("#setup-error", Static).update(f"[b]Cannot start:[/b] {exc}")
            return
        choice, _ = self.choose_model(spec.channel)
        model, source = choice.model, choice.source
        rec = self.registry.get(self.bundle_id)
        self.spec, self.session_path = spec, path
        self.expected_cycle_s = make_generator(spec.controller, spec.t_set_c, spec.cycles).expected_cycle_s()
        app = self.app

        def work(runner):
            return self.run_procedure(runner, app.rig, app.clock, spec, model, source, path, rec)

        self.query_one("#tr-temp", Trace).set_ref(spec.t_set_c, "T_SET")
        self.query_one("#progress", ProgressBar).update(total=spec.cycles, progress=0)
        self.set_phase("running")
        self.set_focus(None)  # p and a must reach the screen, not a hidden field
        self.show_status()
        self.start_runner(self.protocol, work)

    def run_procedure(self, runner, rig, clock, spec, model, source, path, rec):
        """In the procedure thread (never touches widgets): the trial itself."""
        options = TrialOptions(model_source=source, bundle_record=rec.to_dict() if rec else None)
        result, _ = run_trial(spec, rig, clock, model, path, options=options, listener=runner)
        return result

    def pull_live(self) -> None:
        recs = self.runner.drain() if self.runner else []
        if recs:
            self.show_records(recs)

    def show_records(self, recs) -> None:
        """Redraw from control steps (the UI pull; tests call it with fixed data)."""
        ch = self.spec.channel if self.spec else 0
        self.query_one("#tr-temp", Trace).push(r.temps_c[ch] for r in recs)
        self.query_one("#tr-force", Trace).push(r.force_n for r in recs)
        self.query_one("#tr-duty", Trace).push(r.u for r in recs)
        self.last_record = recs[-1]
        self.show_status()

    def time_left_s(self) -> float:
        spec, rec = self.spec, self.last_record
        if spec is None:
            return math.nan
        t = rec.t_s if rec is not None else 0.0
        done = len(self.cycle_nums)
        per = self.last_cycle_end_s / done if done else self.expected_cycle_s
        return max(0.0, per * spec.cycles - t)

    def show_status(self) -> None:
        spec, rec = self.spec, self.last_record
        if spec is None:
            return
        state = {"running": "[green]running[/green]", "finished": "finished"}.get(self.phase, self.phase)
        if self.phase == "running" and self.paused:
            state = "[yellow]paused, heaters off: p resumes[/yellow]"
        elif self.phase == "running" and self.pause_requested:
            state = "[yellow]pausing at the end of this cycle (p cancels)[/yellow]"
        cycle = rec.cycle if rec is not None else 1
        phase = Phase(rec.phase).name if rec is not None else "-"
        temp = f"{rec.temps_c[spec.channel]:.1f} degC" if rec is not None else "-"
        sim = " (simulated time)" if self.app.clock.is_virtual else ""
        lines = [f"{spec.controller} at T_SET {spec.t_set_c:g} degC on ch{spec.channel}   cycle [b]{min(cycle, spec.cycles)}[/b] of "
                 f"{spec.cycles}   phase [b]{phase}[/b]   {temp}   {state}",
                 f"elapsed {fmt_duration(rec.t_s if rec else 0)}   time left about {fmt_duration(self.time_left_s())}{sim}   "
                 f"session {self.session_path.name if self.session_path else '-'}"]
        if self.phase == "running":
            lines.append("[dim]p pause at the end of the cycle / resume   a abort (heaters off at once)   ctrl+q quit[/dim]")
        elif self.fault_text:
            lines.append(self.fault_text)
        self.query_one("#run-status", Static).update("\n".join(lines))

    def on_cycle_done(self, message: CycleDone) -> None:
        c = message.summary
        self.cycle_nums.append(c.cycle)
        self.f_max.append(c.f_max_n)
        self.last_cycle_end_s = c.t_end_s
        self.query_one("#cycle-table", DataTable).add_row(
            str(c.cycle), "-" if not math.isfinite(c.f_max_n) else f"{c.f_max_n:.3f}", f"{c.max_temp_c:.1f}",
            f"{100 * c.limited_fraction:.0f}")
        self.query_one("#cycle-table", DataTable).move_cursor(row=len(self.cycle_nums) - 1)
        self.query_one("#progress", ProgressBar).update(progress=len(self.cycle_nums))
        self.after_cycle()
        self.show_status()

    def after_cycle(self) -> None:
        """The panel beside the cycle table: the decay fit (the lift shows its displacement peaks instead)."""
        n_ok = sum(1 for f in self.f_max if math.isfinite(f))
        if n_ok < MIN_CYCLES:
            self.query_one("#fit", Static).update(
                f"[b]Decay fit[/b]\nneeds {MIN_CYCLES} cycles with a force peak ({n_ok} so far)")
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
        box = self.query_one("#fit", Static)
        if fit.ok:
            lo, hi = fit.f_inf_ci_n
            box.update(f"[b]Decay fit after {message.n_cycles} cycles[/b] ({fit.model} exponential)\n"
                       f"F_inf = c = [b]{fit.f_inf_n:.3f} N[/b]\n95 % interval [{lo:.3f}, {hi:.3f}] N\n"
                       f"RMSE {fit.rmse_n:.4f} N" + (f"\n[dim]{escape(fit.message)}[/dim]" if fit.message else ""))
        elif fit.has_fit:  # numbers exist but are not to be trusted yet: say so first
            lo, hi = fit.f_inf_ci_n
            box.update(f"[b]Decay fit after {message.n_cycles} cycles[/b] ({fit.model} exponential)\n"
                       f"[b]{fit.status.replace('_', ' ')}[/b]: {escape(fit.message)}\n"
                       f"[dim]F_inf so far {fit.f_inf_n:.3f} N, 95 % interval [{lo:.3f}, {hi:.3f}] N[/dim]")
        else:
            box.update(f"[b]Decay fit after {message.n_cycles} cycles[/b]\n{escape(fit.message)}")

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
        self.show_status()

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
        self.show_status()

    def action_abort(self) -> None:
        self.ask_abort()

    def aborting(self) -> None:
        self.fault_text = "[yellow]Aborting: heaters off...[/yellow]"
        self.show_status()

    def procedure_finished(self, message: ProcedureFinished) -> None:
        self.set_phase("finished")
        result = message.result
        spec = self.spec
        if message.error is not None:
            self.fault_text = f"[red]The run stopped on an error: {message.error}[/red] Heaters are off."
            self.app.push_screen(FaultDialog("Run stopped on an error", str(message.error),
                                             "note what was happening, check the rig connection, then start a new run"))
            self.show_status()
            return
        problem = bench.record_outcome(self.registry, self.bundle_id, self.session_path, result.cycles_completed,
                                       spec.t_set_c, spec.protocol)
        if problem:  # the session file is safe; only the registry entry is missing
            self.notify(problem, severity="error")
        outcome = {RunStatus.COMPLETED: "[green]Run completed[/green]", RunStatus.ABORTED: "[yellow]Run aborted[/yellow]",
                   RunStatus.FAULT: "[red]Run stopped by a fault[/red]"}.get(result.status, result.status)
        duties = applied_duties(self.app.rig)
        off = "heaters off" + (f" (duties {', '.join(f'{d:g}' for d in duties)})" if duties is not None else "")
        what = (f"{result.cycles_completed} cycles" if result.status == RunStatus.COMPLETED
                else f"{result.reason}; {result.cycles_completed} cycles done")
        self.fault_text = (f"{outcome}: {what}, {off}. Saved to "
                           f"{self.session_path}.\nPress [b]r[/b] for the report or escape for home.")
        self.show_status()
        if result.status == RunStatus.FAULT:
            fault = self.last_fault or FaultRecord("", result.reason, "")
            self.app.push_screen(FaultDialog(FAULT_TITLES.get(fault.kind, "Run stopped by a fault"), fault.what, fault.todo,
                                             "The run has stopped, heaters are off and the session is saved."))

    def action_report(self) -> None:
        if self.phase == "finished":
            self.app.pop_screen()
            self.app.open_step("report")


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


class LiftScreen(FatigueScreen):
    """The 50 g validation lift: its set-up checklist, then a C1 run with a displacement view.

    The run is ``procedures.lift.run_lift``: the AprilTag tracker runs in its own process (the synthetic
    camera on the simulated rig, whose limb then moves freely against the 50 g load) and feeds
    ``add_displacement`` (thread-safe); until the first sample arrives the area says "waiting for tracker".
    """

    protocol = "lift"
    AUTO_FOCUS = None  # enter ticks the set-up steps
    LIFT_T_SET_C = 140.0
    BINDINGS = [Binding("enter", "tick", "Tick step")] + FatigueScreen.BINDINGS

    def __init__(self, bundle_id: str) -> None:
        super().__init__(bundle_id)
        self.ticked = [False] * len(LIFT_STEPS)
        self.displacement: deque[tuple] = deque(maxlen=2048)
        self.tracker_seen = False
        self.peaks: dict[int, float] = {}  # cycle -> largest tracked displacement so far (mm)

    def title_text(self) -> str:
        return (f"[b]Validation lift for bundle {self.bundle_id}[/b]: 50 g at the tip, C1 at 140 degC, "
                f"{self.settings.lift_cycles} cycles, "
                "tip tracked with AprilTags.")

    def setup_fields(self) -> ComposeResult:
        yield Static(id="lift-steps", classes="panel")
        yield Select([("C1: temperature setpoint", "C1")], value="C1", allow_blank=False, id="controller", disabled=True)
        with Horizontal(classes="field"):
            yield Label("T_SET (degC)", classes="field-label")
            yield Input(f"{self.LIFT_T_SET_C:g}", id="t-set", disabled=True)
            yield Label("Cycles", classes="field-label")
            yield Input(str(self.settings.lift_cycles), id="cycles", disabled=True)
            yield Label("Channel", classes="field-label")
            yield Input("0", id="channel", type="integer")

    def extra_run_widgets(self) -> ComposeResult:
        yield Trace("Tip displacement", "mm", ".1f", id="tr-disp")
        yield Static("[yellow]waiting for tracker[/yellow]: the AprilTag tracker is starting (a few seconds)",
                     id="disp-status")

    def on_mount(self) -> None:
        super().on_mount()
        self.query_one("#tr-disp").display = False
        self.draw_steps()

    def draw_steps(self) -> None:
        nxt = next((i for i, t in enumerate(self.ticked) if not t), None)
        lines = [("[green][x][/green]" if t else ("[b]>[/b]  " if i == nxt else "[dim][ ][/dim]")) + f" {i + 1}. {s}"
                 for i, (s, t) in enumerate(zip(LIFT_STEPS, self.ticked))]
        lines.append("Press [b]enter[/b] to tick the marked step." if nxt is not None
                     else "[green]Set-up complete.[/green] Press [b]ctrl+s[/b] to start the lift.")
        self.query_one("#lift-steps", Static).update("\n".join(lines))

    def check_action(self, action: str, parameters) -> bool | None:
        if action == "tick":
            return self.phase == "setup" and not all(self.ticked)
        if action == "start":
            return self.phase == "setup"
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
            self.query_one("#setup-error", Static).update("[b]Cannot start:[/b] tick every set-up step first (enter).")
            return
        super().action_start()

    def run_procedure(self, runner, rig, clock, spec, model, source, path, rec):
        with bench.lift_load(rig):  # the limb on its side: free motion, no force plate
            result, _, outcome = run_lift(
                spec, rig, clock, model, path, lift=LiftOptions(camera=self.settings.camera),
                options=TrialOptions(model_source=source, bundle_record=rec.to_dict() if rec else None),
                listener=_LiftScreenListener(runner, self))
        self.lift_outcome = outcome
        return result

    # --- the tracker's hook -------------------------------------------------------------------------
    def add_displacement(self, samples: Iterable[tuple]) -> None:
        """(t_s, displacement_mm[, cycle]) from the tip tracker. Safe from any thread (a bounded deque)."""
        self.displacement.extend(samples)

    def after_cycle(self) -> None:
        self.show_peaks()

    def show_peaks(self) -> None:
        """No force plate in the lift: the panel shows each cycle's peak tip displacement."""
        done = [c for c in sorted(self.peaks) if c in set(self.cycle_nums)]
        box = self.query_one("#fit", Static)
        if not done:
            box.update("[b]Peak tip displacement[/b]\nshown per cycle once a cycle with tracking has ended")
            return
        values = [self.peaks[c] for c in done]
        mean = sum(values) / len(values)
        sd = (sum((v - mean) ** 2 for v in values) / (len(values) - 1)) ** 0.5 if len(values) > 1 else 0.0
        last = "  ".join(f"{c}: {self.peaks[c]:.1f}" for c in done[-6:])
        box.update(f"[b]Peak tip displacement[/b] over {len(values)} cycles\nmean [b]{mean:.1f} mm[/b], sd {sd:.1f} mm\n"
                   f"[dim]last cycles (mm): {last}[/dim]")

    def pull_live(self) -> None:
        super().pull_live()
        new = []
        while self.displacement:
            new.append(self.displacement.popleft())
        if new:
            if not self.tracker_seen:
                self.tracker_seen = True
                self.query_one("#tr-disp").display = True
                self.query_one("#disp-status", Static).update("tracker connected")
            self.query_one("#tr-disp", Trace).push(item[1] for item in new)
            for item in new:
                if len(item) > 2 and item[2] >= 1 and math.isfinite(item[1]):
                    self.peaks[item[2]] = max(self.peaks.get(item[2], 0.0), item[1])
            self.show_peaks()  # tracking lags the loop a little: peaks keep growing after a cycle's end
