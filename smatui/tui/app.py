"""The technician's TUI: one bundle's life at the rig, from registration to report.

The App owns the rig, its clock and a lock: a procedure thread holds the lock while it runs, the
home screen's live reading only takes it when nobody else does. Every way out (quit, Ctrl+Q, SIGTERM,
SIGHUP, an exception) stops the procedures, joins them and turns every heater off.
"""

from __future__ import annotations

import signal
import sys
import threading
from functools import partial
from pathlib import Path
from typing import cast

from textual.app import App
from textual.binding import Binding
from textual.command import DiscoveryHit, Hit, Provider

from ..core.errors import SmatuiError
from ..store.bundles import BundleRegistry
from .alarm import AlarmBanner, HeatAlarm
from .layout import HORIZONTAL_BREAKPOINTS, VERTICAL_BREAKPOINTS
from .screens.dialogs import ConfirmDialog
from .screens.help import HelpScreen
from .settings import TuiSettings

BUNDLE_STEPS = {
    "checklist": "Hot-swap checklist",
    "calibrate": "Calibrate the thermal model",
    "fatigue": "Fatigue run",
    "lift": "Validation lift (50 g)",
}


class StepCommands(Provider):
    """Command palette entries: every step by name."""

    def _commands(self):
        app = cast("SmaApp", self.app)
        yield "Register a new bundle", "bundle form, then the hot-swap checklist", partial(app.open_step, "register")
        for key, title in BUNDLE_STEPS.items():
            yield title, "for the bundle selected on the home screen", partial(app.open_step, key)
        yield "Report", "analysis over chosen sessions, export", partial(app.open_step, "report")
        yield "Campaigns", "plan, run and follow a campaign of trials", partial(app.open_step, "campaign")
        yield "Resume a stopped run", "sessions that read 'running' after a crash or kill", app.look_for_stopped_runs
        yield "Home", "rig status, bundles, sessions", app.go_home
        yield "Help", "the workflow and the keys", app.action_help

    async def discover(self):
        for name, help_text, callback in self._commands():
            yield DiscoveryHit(name, callback, help=help_text)

    async def search(self, query: str):
        matcher = self.matcher(query)
        for name, help_text, callback in self._commands():
            score = matcher.match(name)
            if score > 0:
                yield Hit(score, matcher.highlight(name), callback, help=help_text)


def _preload() -> None:
    from .screens import calibration, campaign, checklist, fatigue, register, report  # noqa: F401


class SmaApp(App):
    CSS_PATH = "smatui.tcss"
    TITLE = "smatui"
    SUB_TITLE = "SMA muscle fatigue bench"
    COMMANDS = App.COMMANDS | {StepCommands}
    HORIZONTAL_BREAKPOINTS = HORIZONTAL_BREAKPOINTS
    VERTICAL_BREAKPOINTS = VERTICAL_BREAKPOINTS
    BINDINGS = [
        # The one key that stops heating on every screen: no question first, the question comes after.
        Binding("f2", "heat_off", "HEAT OFF", priority=True),
        Binding("f1,question_mark", "help", "Help"),
        Binding("ctrl+q", "quit", "Quit", priority=True),
        # The uncommanded-heat banner's one key (tui/alarm.py); the banner says it, the footer keeps its room.
        Binding("f3", "acknowledge_alarm", "Acknowledge alarm", show=False, priority=True),
    ]

    def __init__(self, settings: TuiSettings | None = None) -> None:
        super().__init__()
        self.settings = settings or TuiSettings()
        if not self.settings.animations:
            self.animation_level = "none"
        self.clock = self.settings.make_clock()
        self.rig = self.settings.open_rig(self.clock)
        self.rig_lock = threading.Lock()
        self.registry = BundleRegistry(self.settings.sessions_dir)
        self.runners: list = []
        self.selected_bundle: str | None = None
        self._rig_closed = False
        self.heat_alarm = HeatAlarm()

    def on_mount(self) -> None:
        from .screens.home import HomeScreen

        self.push_screen(HomeScreen())
        self.set_interval(0.5, self.refresh_alarm)
        if self.settings.offer_resume:
            self.look_for_stopped_runs(asked=False)
        # Import the step screens (scipy, plotext) in the background so the first key press is quick; wait a
        # moment first so the import does not compete with drawing the first screen.
        self.set_timer(0.8, lambda: threading.Thread(target=_preload, name="smatui-preload", daemon=True).start())

    # --- navigation ---------------------------------------------------------------------------------
    def busy(self) -> bool:
        return any(r.running for r in self.runners)

    def open_step(self, step: str, bundle_id: str | None = None) -> None:
        from .screens.calibration import CalibrationScreen
        from .screens.checklist import ChecklistScreen
        from .screens.fatigue import FatigueScreen
        from .screens.lift import LiftScreen
        from .screens.register import RegisterScreen
        from .screens.report import ReportScreen

        if self.busy():
            self.notify("A procedure is running: finish or abort it first.", severity="warning")
            return
        if step == "register":
            self.push_screen(RegisterScreen())
            return
        if step == "report":
            self.push_screen(ReportScreen())
            return
        if step == "campaign":
            from .screens.campaign import CampaignScreen

            self.push_screen(CampaignScreen())
            return
        bundle_id = bundle_id or self.selected_bundle
        if bundle_id is None or self.registry.get(bundle_id) is None:
            self.notify("Select a bundle on the home screen first, or register one with n.", severity="warning")
            return
        screens = {
            "checklist": ChecklistScreen,
            "calibrate": CalibrationScreen,
            "fatigue": FatigueScreen,
            "lift": LiftScreen,
        }
        self.push_screen(screens[step](bundle_id))

    def go_home(self) -> None:
        if self.busy():
            self.notify("A procedure is running: finish or abort it first.", severity="warning")
            return
        while len(self.screen_stack) > 2:
            self.pop_screen()

    # --- runs that died: offered for resuming ------------------------------------------------------------
    def look_for_stopped_runs(self, asked: bool = True) -> None:
        """Sessions that read 'running' (a host crash, a kill), looked for in a thread; the answer comes back as
        a StoppedRunsFound message. ``asked``: the technician asked (the palette), so 'none found' is said too."""
        from .messages import StoppedRunsFound
        from .stopped_runs import find_stopped_runs

        folder, backend = self.settings.sessions_dir, self.rig.info.backend

        def scan() -> None:
            try:
                runs = find_stopped_runs(folder, backend)
            except Exception as exc:  # noqa: BLE001 - a folder that cannot be read must not end the program
                self.post_message(StoppedRunsFound([], asked, f"cannot look for stopped runs: {exc}"))
                return
            self.post_message(StoppedRunsFound(runs, asked))

        threading.Thread(target=scan, name="smatui-stopped-runs", daemon=True).start()

    def on_stopped_runs_found(self, message) -> None:
        if message.error:
            self.notify(message.error, severity="error", markup=False)
            return
        offers = [r for r in message.runs if r.offered]
        refused = [r for r in message.runs if not r.offered]
        if refused:
            self.notify(
                "\n".join(r.line for r in refused),
                title="Stopped runs that cannot be resumed",
                severity="warning",
                timeout=30,
                markup=False,
            )
        elif not offers and message.asked:
            self.notify("No stopped run to resume: every session in the folder was closed.", markup=False)
        self.offer_resume(offers)

    def offer_resume(self, offers: list) -> None:
        """One dialog per stopped run, until one is resumed or each is answered 'not now'."""
        if not offers:
            return
        if self.busy():
            self.notify("A procedure is running: resume the stopped run once it has ended.", severity="warning")
            return
        run, rest = offers[0], offers[1:]
        if run.campaign:
            question = (
                f"{run.text}.\n\nResume campaign {run.campaign}? It goes on where it stopped: this trial at its "
                "next cycle, in a new session linked to the first, then the trials after it."
            )
            yes = f"Resume campaign {run.campaign}"
        else:
            question = (
                f"{run.text}.\n\nResume it? The trial goes on at the next cycle, in a new session linked to this one."
            )
            yes = "Resume"

        def answer(resume: bool | None) -> None:
            if resume:
                self.resume_stopped(run)
            else:
                self.offer_resume(rest)

        self.push_screen(ConfirmDialog(question, yes, "Not now", danger=False), answer)

    def resume_stopped(self, run) -> None:
        if self.busy():
            self.notify("A procedure is running: finish or abort it first.", severity="warning")
            return
        if run.campaign:
            from .screens.campaign import CampaignScreen

            self.push_screen(CampaignScreen(select=run.campaign, autorun=True))
            return
        from .screens.resume import ResumeScreen

        self.push_screen(ResumeScreen(run.point, autostart=True))

    def action_help(self) -> None:
        if not isinstance(self.screen, HelpScreen):
            self.push_screen(HelpScreen())

    # --- leaving ------------------------------------------------------------------------------------
    async def action_quit(self) -> None:
        if not self.busy():
            self.shutdown_rig("quit")
            self.exit(0)
            return

        def answer(yes: bool | None) -> None:
            if yes:
                self.shutdown_rig("quit by operator during the run")
                self.exit(0)

        self.push_screen(
            ConfirmDialog(
                "A run is in progress. Stop it, turn every heater off, close the session and quit?",
                "Stop and quit",
                "Keep running",
            ),
            answer,
        )

    def action_heat_off(self) -> None:
        """F2: every heater off at once; a run then waits, heaters off, and is asked whether to end."""
        held = [r for r in self.runners if r.running and r.loop is not None]
        for r in list(self.runners):
            if r.running and r.loop is None:
                r.stop("heating stopped by the operator (F2)")  # a check or a set-up step: it just ends
        for r in held:
            r.loop.hold_heat()  # from its next period on, whatever happens, its duty is 0
        try:
            self.rig.all_off()  # and now, not only at the next period (every backend allows it from any thread)
        except Exception:  # noqa: BLE001 - all_off must never raise; the loop's own hold follows within a period
            pass
        if not held:
            self.notify("Every heater is off.", title="Heat off", severity="warning")
            return

        def answer(resume: bool | None) -> None:  # escape or "no" ends the run: the safe way out
            for r in held:
                if resume:
                    r.loop.release_heat()
                else:
                    r.stop("ended by the operator after the heat-off key (F2)")

        self.push_screen(
            ConfirmDialog(
                "Every heater is off. Resume heating (the interrupted cycle starts over)? "
                "No ends the run; everything recorded so far is kept.",
                "Resume heating",
                "End the run",
                danger=False,
            ),
            answer,
        )

    # --- the uncommanded-heat alarm (tui/alarm.py) -----------------------------------------------------
    def raise_heat_alarm(self, message: str) -> None:
        """A wire heats with its duty at 0: every heater off, and the banner on the screen now."""
        if not self.heat_alarm.active:
            self.stop_heating("uncommanded heat: " + message)
        self.heat_alarm.raise_alarm(message)
        self.refresh_alarm()

    def action_acknowledge_alarm(self) -> None:
        self.heat_alarm.acknowledge()
        self.refresh_alarm()

    def refresh_alarm(self) -> None:
        """The banner on the active screen while the alarm lasts; gone once acknowledged and cool (the latches
        released, with the rig free)."""
        alarm = self.heat_alarm
        if alarm.active and alarm.acknowledged and alarm.cool and self.rig_lock.acquire(blocking=False):
            try:
                alarm.try_release(self.rig)
            finally:
                self.rig_lock.release()
        if not alarm.active:
            for screen in self.screen_stack:
                screen.query(AlarmBanner).remove()
            return
        banners = self.screen.query(AlarmBanner)
        if banners:
            banners.first().update(alarm.text())
        else:
            self.screen.mount(AlarmBanner(alarm.text()))

    def stop_heating(self, reason: str) -> None:
        """Every heater off now, from any screen: running procedures stop (heaters off at their next period)
        and the rig is told directly. The place for issue 10's "one key stops heating on every screen":
        bind it here, at the App, so every screen has it."""
        for r in list(self.runners):
            r.stop(reason)  # the loop turns every heater off itself at its next period
        if self.rig_lock.acquire(blocking=False):  # nobody else is talking to the rig: tell it directly
            try:
                self.rig.all_off()
            finally:
                self.rig_lock.release()

    def stop_procedures(self, reason: str, timeout_s: float = 15.0) -> None:
        for r in list(self.runners):
            r.stop(reason)
        for r in list(self.runners):
            r.join(timeout_s)  # the threads never wait on the UI, so joining here cannot deadlock

    def shutdown_rig(self, reason: str) -> None:
        """Stop every procedure, then heaters off and the rig released. Safe to call twice."""
        self.stop_procedures(reason)
        try:
            self.rig.all_off()
        finally:
            if not self._rig_closed:
                self._rig_closed = True
                self.rig.close()

    def on_unmount(self) -> None:
        self.shutdown_rig("the program is closing")


def run_app(
    rig: str = "sim",
    port: str | None = None,
    sessions: str | Path = "sessions",
    speed=None,
    settings: TuiSettings | None = None,
    camera: str | None = None,
) -> int:
    """Start the TUI; returns the exit status (2 when the rig cannot be opened)."""
    settings = settings or TuiSettings(rig_kind=rig, port=port, sessions_dir=Path(sessions), speed=speed, camera=camera)
    try:
        app = SmaApp(settings)
    except SmatuiError as exc:  # the rig or the clock cannot be set up as asked
        print(f"smatui: error: {exc}", file=sys.stderr)
        return 2

    def on_signal(signum, frame):
        app.stop_procedures(f"stopped by {signal.Signals(signum).name}", timeout_s=0.0)
        app.exit(1)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        status = app.run()
    finally:
        app.shutdown_rig("the program is closing")
        for s, h in old.items():
            signal.signal(s, h)
        if app.heat_alarm.active:  # the screen is gone: the alarm stays on stderr
            print(f"smatui: {app.heat_alarm.text().splitlines()[0]} ({app.heat_alarm.message})", file=sys.stderr)
    return int(status or 0)
