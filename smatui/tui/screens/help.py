"""The help screen: how a bundle goes through the rig, with the keys read from the screens' own bindings.

Apart from the dialogs because it reads every step screen (which import the dialogs), so no import circle.
"""

from __future__ import annotations

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import VerticalScroll
from textual.screen import ModalScreen
from textual.widgets import Markdown, Static

HELP_TEMPLATE = """\
# smatui: how a bundle goes through the rig

1. **Register** a fresh bundle (home: `n`). Fill in the form; `{register_save}` saves.
2. **Hot-swap checklist** (home: `c`). Do each step and press `enter`. Steps marked *rig check* are
   measured by the rig: `enter` runs them. A failed check says why and what to do; fix it, press `r` to retry.
3. **Calibrate** (home: `k`). A random-PWM run heats one wire; then the fitted thermal model is shown.
   `{cal_start}` starts it; `{cal_accept}` accepts the fit (stored with the bundle, used by the supervisor),
   `{cal_repeat}` repeats.
4. **Fatigue run** (home: `f`). Choose C1 or C2, T_SET and cycles; the expected duration is shown.
   `{fatigue_start}` starts. While running: `{fatigue_pause}` pause at the end of the cycle / resume,
   `{fatigue_abort}` abort (heaters off).
5. **Validation lift** (home: `l`): the 50 g lift set-up checklist and run screen.
6. **Report** (home: `r`): tick sessions with `space`, `{report_analyse}` analyses, `{report_export}` exports report.md
   and figures.

## Keys everywhere
- `ctrl+p` command palette (every step by name) · `f1` or `?` this help · `escape` back · `ctrl+q` quit.
- `f2` (HEAT OFF, on every screen) switches every heater off at once; a run then waits and asks whether to
  resume or end.
- Quitting during a run asks first; every way out turns every heater off and closes the session file.
- Mouse works too: click buttons, rows and fields.

Home: select a bundle with the arrow keys in the bundle table; the steps act on the selected bundle.

## Campaigns and stopped runs
**Campaigns** (home: `{home_campaign}`): the trials that answer "which T_SET gives the longest life". `{camp_new}`
plans one (grid or adaptive), `{camp_run}` runs it: on the simulated rig every remaining trial, on a real rig one
trial and then the hot swap ("next: fit a fresh bundle for ..."). `{camp_abort}` aborts (heaters off; the next
run resumes the trial).

A run that died (a crash, a kill) leaves its session reading *running*: on start-up (or from `ctrl+p`, "Resume a
stopped run") it is offered for resuming at its next cycle, in a new session linked to the first; a campaign's
trial is resumed through its campaign.
"""


def key_for(screen_cls, action: str) -> str:
    """The key a screen binds to ``action``, so the help can never name a key the screen does not have."""
    for b in screen_cls.BINDINGS:
        if b.action == action:
            return b.key.split(",")[0]
    raise LookupError(f"{screen_cls.__name__} has no binding for {action}")


def help_text() -> str:
    from .calibration import CalibrationScreen
    from .campaign import CampaignScreen
    from .fatigue import FatigueScreen
    from .home import HomeScreen
    from .register import RegisterScreen
    from .report import ReportScreen

    return HELP_TEMPLATE.format(
        register_save=key_for(RegisterScreen, "save"),
        cal_start=key_for(CalibrationScreen, "start"),
        cal_accept=key_for(CalibrationScreen, "accept"),
        cal_repeat=key_for(CalibrationScreen, "repeat"),
        fatigue_start=key_for(FatigueScreen, "start"),
        fatigue_pause=key_for(FatigueScreen, "pause"),
        fatigue_abort=key_for(FatigueScreen, "abort"),
        report_analyse=key_for(ReportScreen, "analyse"),
        report_export=key_for(ReportScreen, "export"),
        home_campaign=key_for(HomeScreen, "step('campaign')"),
        camp_new=key_for(CampaignScreen, "new"),
        camp_run=key_for(CampaignScreen, "run"),
        camp_abort=key_for(CampaignScreen, "abort"),
    )


class HelpScreen(ModalScreen[None]):
    BINDINGS = [Binding("escape,q,f1,question_mark", "close", "Close help")]

    def compose(self) -> ComposeResult:
        with VerticalScroll(id="help", classes="dialog"):
            yield Markdown(help_text())
            yield Static("[dim]escape closes this help[/dim]")

    def action_close(self) -> None:
        self.dismiss(None)
