"""Calibration: a random-PWM run on one wire, then the fitted model; accept (stored) or repeat.

A fit that fails a plausibility check (``control.calibration.check_plausible``) is refused: the screen says why and
what to record instead, and offers only a repeat.
"""

from __future__ import annotations

import numpy as np
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, VerticalScroll
from textual.markup import escape
from textual.widgets import Button, Footer, Header, Input, Label, ProgressBar, Static
from textual_plotext import PlotextPlot

from ...control.generators import RandomPWMParams
from ...control.records import StepRecord
from ...core.errors import CalibrationError
from ...core.status import RunStatus
from ...procedures import bench
from ...procedures.calibration import room_temperature_c, run_calibration, wait_for_room_temperature
from ...procedures.interlocks import InterlockError, parse_override
from ...procedures.run_service import BundleSession, HeatingPlan, prepare_heating
from ...store.session import SessionError, default_session_name, read_session
from ..fields import FieldError, hint, initial, read
from ..messages import ProcedureFinished
from ..widgets.rig_bar import RigBar
from ..widgets.trace import Trace
from .base import StepScreen, fmt_duration
from .dialogs import OverrideDialog

PLOT_POINTS = 240


def measured_vs_predicted(session_path, model, channel: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_s, measured, free-run predicted) on at most PLOT_POINTS points, for the plot."""
    s = read_session(session_path).samples
    temp = s["temp_c"][:, channel].astype(float)
    pred = model.simulate(temp[0], s["u"].astype(float)[:-1])
    step = max(1, len(temp) // PLOT_POINTS)
    return s["t_s"][::step].astype(float), temp[::step], pred[::step]


class CalibrationScreen(StepScreen):
    bundle_id: str  # opened on a bundle: SmaApp.open_step needs one
    BINDINGS = [
        Binding("ctrl+s", "start", "Start"),
        Binding("a", "accept", "Accept model"),
        Binding("r", "repeat", "Repeat"),
        Binding("escape", "back", "Back / abort"),
    ]

    def __init__(self, bundle_id: str) -> None:
        super().__init__(bundle_id)
        self.fit = None
        self.session_path = None
        self.duration_s = 0.0
        self.channel = 0
        self.plot_data = None
        self.registry_problem = ""  # why the registry did not take the finished run ('' when it did)

    def compose(self) -> ComposeResult:
        yield Header(show_clock=False)
        yield RigBar(id="rig-bar")
        with VerticalScroll(id="calibration"):
            yield Static(
                f"[b]Calibrate bundle {self.bundle_id}[/b]: random PWM on one wire (duty 0-0.6, held below "
                f"the ceiling), then a fit of T\\[k+1] = a1 T\\[k] + a2 u\\[k] + a3.",  # [k] escaped: it is markup
                classes="section",
            )
            with Horizontal(classes="field", id="cal-setup"):
                yield Label("Minutes", classes="field-label")
                yield Input(
                    str(self.settings.calibration_minutes), id="minutes", type="number", placeholder=hint("minutes")
                )
                yield Label("Channel", classes="field-label")
                # not type="integer": that drops a typed "."
                yield Input(initial("channel"), id="channel", placeholder=hint("channel"))
                yield Label("Ceiling degC", classes="field-label")
                yield Input(initial("temp_limit_c"), id="ceiling", type="number", placeholder=hint("temp_limit_c"))
            yield Static(
                "Start with the wire at room temperature. Press [b]ctrl+s[/b] to start.",
                id="cal-status",
                classes="hint",
            )
            yield ProgressBar(id="cal-progress", show_eta=False)
            yield Trace("Temperature", "degC", id="cal-temp")
            yield Trace("Duty", "", ".2f", id="cal-duty", lo=0.0, hi=1.0)
            yield Static(id="cal-result", classes="panel")
            yield PlotextPlot(id="cal-plot")
            with Horizontal(classes="buttons"):
                yield Button("Start (ctrl+s)", id="start", variant="primary")
                yield Button("Accept model (a)", id="accept", variant="success")
                yield Button("Repeat (r)", id="repeat")
        yield Footer()

    def on_mount(self) -> None:
        for b in self.query(Button):
            b.can_focus = False
        for inp in self.query(Input):
            inp.cursor_blink = self.settings.animations
        self.set_phase("setup")
        self.query_one("#minutes", Input).focus()  # typed text goes to the form, not nowhere

    def set_phase(self, phase: str) -> None:
        self.phase = phase
        self.refresh_bindings()
        self.query_one("#cal-setup").display = phase == "setup"
        self.query_one("#start", Button).display = phase == "setup"
        self.query_one("#accept", Button).display = phase == "fitted"
        self.query_one("#repeat", Button).display = phase in ("fitted", "refused", "failed")
        self.query_one("#cal-plot").display = phase in ("fitted", "refused")
        self.query_one("#cal-result").display = phase in ("fitted", "refused", "failed", "accepted")
        live = phase in ("running", "fitted", "refused", "failed", "accepted")
        for wid in ("#cal-progress", "#cal-temp", "#cal-duty"):
            self.query_one(wid).display = live

    def on_button_pressed(self, event: Button.Pressed) -> None:
        assert event.button.id is not None  # every button here has an id
        {"start": self.action_start, "accept": self.action_accept, "repeat": self.action_repeat}[event.button.id]()

    # --- running ------------------------------------------------------------------------------------
    def action_start(self) -> None:
        if self.phase != "setup":
            return
        status = self.query_one("#cal-status", Static)
        try:  # the same ranges as the command line (core.limits), then the screen's own shorter choice
            minutes = read("minutes", self.query_one("#minutes", Input).value, "Minutes")
            channel = int(read("channel", self.query_one("#channel", Input).value, "Channel"))
            ceiling_c = read("temp_limit_c", self.query_one("#ceiling", Input).value, "Ceiling")
        except FieldError as exc:
            status.update(f"[$error]{exc}[/]")
            return
        n = self.app.rig.info.n_channels
        if not 0.5 <= minutes <= 60:
            status.update("[$error]Choose 0.5 to 60 minutes (10 is the usual length).[/]")
            return
        if not 0 <= channel < n:
            status.update(f"[$error]Channel {channel} does not exist: this rig has channels 0-{n - 1}.[/]")
            return
        self.duration_s, self.channel = minutes * 60.0, channel
        params = RandomPWMParams(duration_s=self.duration_s, temp_limit_c=ceiling_c)
        name = default_session_name(self.bundle_id, "calibration", None, now=self.settings.now())
        path = self.settings.sessions_dir / f"{name}.h5"
        if path.exists():
            status.update(f"[$error]Session {path} already exists: wait a second and start again.[/]")
            return
        self.gate(params, channel, path)

    def gate(self, params: RandomPWMParams, channel: int, path) -> None:
        """The run service's interlock, as ``smatui calibrate`` asks it: on the real rig an unchecked bundle is
        refused unless overridden with who and why (kept in the session); elsewhere it is a warning."""
        status = self.query_one("#cal-status", Static)
        try:
            plan = prepare_heating(self.bundle_id, self.registry, rig_kind=self.settings.rig_kind)
        except SessionError as exc:  # an unreadable registry: nothing is heated
            status.update(f"[$error]Cannot start: {escape(str(exc))}[/]")
            return
        refusal = plan.refusal
        if refusal is None:
            self.begin(params, channel, path, plan)
            return

        def overridden(text: str | None) -> None:
            if self.phase != "setup":
                return
            if text is None:
                status.update(f"[$error]Cannot start: {escape(refusal)}.[/]")
                return
            try:
                allowed = plan.allow(parse_override(text))
            except InterlockError as exc:
                status.update(f"[$error]Cannot start: {escape(str(exc))}[/]")
                return
            self.begin(params, channel, path, allowed)

        self.app.push_screen(OverrideDialog(refusal), overridden)

    def begin(self, params: RandomPWMParams, channel: int, path, plan: HeatingPlan) -> None:
        """The calibration in a procedure thread, in a ``BundleSession`` under the bundle's run lock."""
        status = self.query_one("#cal-status", Static)
        self.session_path = path
        app = self.app
        try:  # one run per bundle, as `smatui calibrate`: the runner lets the lock go when its thread ends
            hold = bench.hold_bundle(self.registry, self.bundle_id)
        except bench.BenchError as exc:
            status.update(f"[$error]Cannot start: {escape(str(exc))}[/]")
            return
        session = BundleSession(self.registry, app.rig, self.bundle_id, hold=hold, shared_rig=True)
        self.registry_problem = ""

        def work(runner):
            # The bundle's own simulated wires for the run; a finished run is recorded with their aging.
            with session.on_rig():
                fit, run_status, plot = self.run_and_fit(runner, path, params, channel, plan.session_metadata)
                if fit is not None:
                    self.registry_problem = session.record_calibration(path)
                return fit, run_status, plot

        if plan.interlock_warning:
            self.notify(plan.interlock_warning, severity="warning")
        bar = self.query_one("#cal-progress", ProgressBar)
        bar.update(total=self.duration_s, progress=0)
        self.query_one("#cal-temp", Trace).clear()
        self.query_one("#cal-duty", Trace).clear()
        self.set_phase("running")
        self.set_focus(None)
        status.update(
            f"[$warning]Calibrating channel {channel} for {fmt_duration(self.duration_s)}[/] "
            "(escape aborts; heaters off at once)"
        )
        try:
            self.start_runner("calibration", work, hold=hold, swap=False)
        except BaseException:
            hold.release()
            raise

    def run_and_fit(self, runner, path, params: RandomPWMParams, channel: int, metadata: dict | None = None):
        """In the procedure thread: wait for the wire to cool, then the run and its fit (fit or None, run status
        or why it never started, the plot's data)."""
        app = self.app
        # The fit needs the wire to start at room temperature: wait for it, heaters off, showing the reading.
        cool = wait_for_room_temperature(
            app.rig, app.clock, channel, on_sample=runner.on_step, stop=runner.stop_requested
        )
        if not cool.ready:
            return (
                None,
                (
                    "stopped while waiting for the wire to cool"
                    if runner.stop_requested()
                    else f"the wire was still at {cool.temp_c:.1f} degC after {fmt_duration(cool.t_s)}"
                ),
                None,
            )
        fit, run_status, p = run_calibration(
            app.rig,
            app.clock,
            path,
            channel=channel,
            params=params,
            seed=self.settings.seed,
            bundle=self.bundle_id,
            listener=runner,
            extra_metadata=metadata or None,  # an override of the interlock: who and why
        )
        plot = measured_vs_predicted(p, fit.model, channel) if fit is not None else None
        return fit, run_status, plot

    def pull_live(self) -> None:
        recs = self.runner.drain() if self.runner else []
        if not recs:
            return
        self.show_records(recs)

    def show_records(self, recs) -> None:
        """Live view from control steps (also used by tests with fixed data)."""
        ch = self.channel
        self.query_one(RigBar).show_step(recs[-1])
        steps = [r for r in recs if isinstance(r, StepRecord)]
        if not steps:  # still waiting for the wire to cool: bare rig samples
            temp = recs[-1].temps_c[ch]
            room = room_temperature_c(recs[-1].temps_c, ch)
            room_text = (
                f"room {room:.1f} degC (the other channels)" if room is not None else "no other channel to compare"
            )
            self.query_one("#cal-status", Static).update(
                f"Waiting for the wire to cool to room temperature before calibrating: ch{ch} {temp:.1f} degC, "
                f"{room_text}; heaters off (escape aborts)"
            )
            return
        self.query_one("#cal-temp", Trace).push(r.temps_c[ch] for r in steps)
        self.query_one("#cal-duty", Trace).push(r.u for r in steps)
        t = steps[-1].t_s
        self.query_one("#cal-progress", ProgressBar).update(progress=min(t, self.duration_s))
        if self.phase == "running":
            self.query_one("#cal-status", Static).update(
                f"[$warning]Calibrating channel {ch}[/]: {fmt_duration(t)} of {fmt_duration(self.duration_s)}, "
                f"time left {fmt_duration(self.duration_s - t)}   (escape aborts; heaters off at once)"
            )

    def aborting(self) -> None:
        self.query_one("#cal-status", Static).update("[$warning]Stopping: heaters off...[/]")

    def procedure_finished(self, message: ProcedureFinished) -> None:
        status = self.query_one("#cal-status", Static)
        result = self.query_one("#cal-result", Static)
        if message.error is not None:
            self.set_phase("failed")
            status.update("[$error]Calibration did not finish.[/] Heaters are off.")
            result.update(f"[$error]{type(message.error).__name__}: {message.error}[/]\nPress [b]r[/b] to repeat.")
            return
        fit, run_status, plot = message.result
        if fit is None and run_status not in set(RunStatus):  # never started: the wire did not cool
            self.set_phase("failed")
            status.update(f"[$error]Calibration not started: {run_status}.[/] Heaters are off.")
            result.update("Press [b]r[/b] to try again once the wire has cooled (check the airflow).")
            return
        if fit is None:
            self.set_phase("failed")
            status.update(
                f"[$error]Calibration run ended '{run_status}' before it finished.[/] Heaters are off; the "
                f"partial run is kept in {self.session_path}."
            )
            result.update("Press [b]r[/b] to repeat (let the wire cool first).")
            return
        self.record_session()
        self.show_fit(fit, plot)

    def record_session(self) -> None:
        """The registry's word on the recorded session (recorded in the procedure thread, with the rig's aging)."""
        if self.registry_problem:  # the session file is safe; only the registry entry is missing
            self.notify(self.registry_problem, severity="error")

    def show_fit(self, fit, plot) -> None:
        self.fit, self.plot_data = fit, plot
        m = fit.model
        self.set_phase("fitted" if fit.accepted else "refused")
        self.query_one("#cal-progress", ProgressBar).update(total=self.duration_s or 1, progress=self.duration_s or 1)
        failed = [c for c in fit.checks if not c.ok]
        self.query_one("#cal-status", Static).update(
            f"[$error]Calibration refused: {failed[0].detail}.[/] Heaters are off. Press [b]r[/b] to repeat: "
            f"{failed[0].todo}."
            if failed
            else "[$success]Calibration finished.[/] Heaters are off. Check the fit, then [b]a[/b] accepts it or "
            "[b]r[/b] repeats the run."
        )
        lines = [
            f"[b]Fitted model[/b] ({fit.method}, {fit.samples} samples, scored on {fit.test_samples} held out)",
            f"  T_amb {m.t_amb_c:.2f} degC   alpha1 {m.alpha1:.4f} /s   alpha2 {m.alpha2:.2f} degC/s   "
            f"(a1 {m.a1:.5f}, a2 {m.a2:.4f}, a3 {m.a3:.4f}, dt {m.dt_s:g} s)",
            f"  one-step error {fit.one_step_rmse_c:.3f} degC RMS   free-run error {fit.free_run_rmse_c:.3f} degC RMS, "
            f"{_c(fit.free_run_rmse_heating_c)} while heating",
            f"  peaks: worst predicted {_c(fit.peak_underprediction_c)} too cool ({fit.peaks_scored} peaks); "
            f"hottest sample {_c(fit.t_max_seen_c)}",
        ]
        lines += [f"  [$error]x {c.name}[/]: {c.detail}" for c in failed]
        self.query_one("#cal-result", Static).update("\n".join(lines))
        plot_widget = self.query_one("#cal-plot", PlotextPlot)
        plt = plot_widget.plt
        plt.clear_data()
        plt.clear_figure()
        if plot is not None:
            t, meas, pred = plot
            plt.plot(list(map(float, t)), list(map(float, meas)), label="measured", marker="braille")
            plt.plot(list(map(float, t)), list(map(float, pred)), label="model (free run)", marker="braille")
        plt.title("Measured vs predicted temperature")
        plt.xlabel("t (s)")
        plt.ylabel("degC")
        plot_widget.refresh()

    def action_accept(self) -> None:
        if self.phase != "fitted" or self.fit is None or not self.fit.accepted:
            return
        try:
            bench.accept_calibration(
                self.registry, self.bundle_id, self.fit, self.session_path, self.channel, now=self.settings.now()
            )
        except CalibrationError as exc:  # the screen offers no accept for a refused fit; this guards the guard
            self.notify(f"{exc}", severity="error")
            return
        except SessionError as exc:
            self.notify(str(exc), severity="error")
            return
        self.set_phase("accepted")
        self.query_one("#cal-status", Static).update(
            f"[$success]Model accepted and stored with bundle {self.bundle_id}[/]; the supervisor uses it from now "
            "on. "
            "Next: a fatigue run (press [b]f[/b]) or escape for home."
        )

    def action_repeat(self) -> None:
        if self.phase in ("fitted", "refused", "failed"):
            self.fit = None
            self.set_phase("setup")
            self.query_one("#cal-status", Static).update("Let the wire cool, then press [b]ctrl+s[/b] to start again.")

    def check_action(self, action: str, parameters) -> bool | None:
        allowed = {
            "fatigue": ("accepted",),
            "start": ("setup",),
            "accept": ("fitted",),
            "repeat": ("fitted", "refused", "failed"),
        }
        return self.phase in allowed[action] if action in allowed else True

    BINDINGS = BINDINGS + [Binding("f", "fatigue", "Fatigue run")]

    def action_fatigue(self) -> None:
        if self.phase == "accepted":
            self.app.pop_screen()
            self.app.open_step("fatigue", self.bundle_id)


def _c(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.2f} degC"
