"""What every step screen shares: a title line, the bundle it acts on, and a procedure thread to run.

A screen with a running procedure pulls its buffer at the app's UI rate (``set_interval``); leaving the
screen or quitting while it runs asks first and stops it (heaters off) before anything else happens.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from textual.binding import Binding
from textual.screen import Screen

from ...control.heat_alarm import uncommanded_fault
from ...procedures.bench import bundle_on_rig
from ..alarm import events_of
from ..layout import fit_to_terminal
from ..messages import ProcedureFinished
from ..runner import ProcedureRunner
from ..widgets.rig_bar import RigBar
from ..widgets.run_panel import fmt_duration  # noqa: F401  (the screens' one duration format)
from .dialogs import ConfirmDialog

if TYPE_CHECKING:
    from textual import getters
    from textual.timer import Timer

    from ..app import SmaApp


class StepScreen(Screen):
    BINDINGS = [Binding("escape", "back", "Back")]

    if TYPE_CHECKING:
        app = getters.app(SmaApp)  # the screens run in SmaApp: its rig, clock, settings, registry, runners

    def __init__(self, bundle_id: str | None = None, **kwargs) -> None:
        super().__init__(**kwargs)
        self.bundle_id = bundle_id
        self.runner: ProcedureRunner | None = None
        self._tick: Timer | None = None

    @property
    def settings(self):
        return self.app.settings

    @property
    def registry(self):
        return self.app.registry

    def on_resize(self, event) -> None:
        fit_to_terminal(self)

    def on_screen_resume(self) -> None:
        fit_to_terminal(self)

    def now_iso(self) -> str:
        return self.settings.now().isoformat(timespec="seconds")

    # --- the procedure thread -----------------------------------------------------------------------
    def start_runner(self, name: str, fn, hold=None, swap: bool = True) -> ProcedureRunner:
        """Run ``fn`` in a procedure thread; ``hold`` (``bench.hold_bundle``) is released when the thread ends.
        ``swap=False``: ``fn`` puts the bundle's wires on the rig itself (a ``run_service.RunSession`` does)."""
        app = self.app
        bundle_id = getattr(self, "bundle_id", None)
        registry = self.registry

        def with_bundle(runner):
            # On the simulated rig the wires are the bundle's own: swap them in, keep their aging afterwards.
            with bundle_on_rig(app.rig, registry, bundle_id):
                return fn(runner)

        runner = ProcedureRunner(app.rig, app.rig_lock, self, name, with_bundle if swap else fn, hold=hold)
        self.runner = runner
        app.runners.append(runner)
        runner.start()
        if self._tick is None:
            self._tick = self.set_interval(1.0 / self.settings.ui_hz, self.pull_live)
        return runner

    @property
    def running(self) -> bool:
        return self.runner is not None and self.runner.running

    def pull_live(self) -> None:
        """Override: take what the thread handed over and redraw (runs at the UI rate)."""

    def on_procedure_finished(self, message: ProcedureFinished) -> None:
        self.pull_live()
        if message.runner in self.app.runners:
            self.app.runners.remove(message.runner)
        if self._tick is not None:
            self._tick.stop()
            self._tick = None
        message_text = uncommanded_fault(events_of(message.result))
        if message_text is not None:
            self.app.raise_heat_alarm(message_text)
        for bar in self.query(RigBar):
            bar.poll()  # the rig is free again: live readings from the rig itself (a wire cooling after an abort)
        self.procedure_finished(message)

    def procedure_finished(self, message: ProcedureFinished) -> None:
        """Override."""

    def ask_abort(self, what: str = "run") -> None:
        if not self.running:
            return

        def answer(yes: bool | None) -> None:
            if yes and self.runner is not None:
                self.runner.stop("aborted by operator")
                self.aborting()

        self.app.push_screen(
            ConfirmDialog(
                f"Abort the {what}? Heaters go off at once; everything recorded so far is kept.",
                "Abort",
                "Keep running",
            ),
            answer,
        )

    def aborting(self) -> None:
        """Override: show that the stop was requested."""

    def action_back(self) -> None:
        if self.running:
            self.ask_abort()
            return
        self.app.pop_screen()
