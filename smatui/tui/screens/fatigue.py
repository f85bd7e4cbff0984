"""The fatigue run: its set-up form, then the live RunPanel with the decay fit beside the cycle table.

The decay fit after each cycle runs in a worker thread, never in the UI.
"""

from __future__ import annotations

import math

from textual import work
from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.markup import escape
from textual.widgets import Footer, Header, Input, Label, Select, Static

from ...analysis.fits import MIN_CYCLES, fit_decay
from ..fields import hint, initial, number, read
from ..messages import FitUpdated
from ..widgets.rig_bar import RigBar
from ..widgets.run_panel import RunPanel
from .run_base import RunScreen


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
        cycles = int(read("cycles", self.query_one("#cycles", Input).value, "Cycles"))
        channel = int(read("channel", self.query_one("#channel", Input).value, "Channel"))
        return str(self.query_one("#controller", Select).value), t_set, cycles, channel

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
