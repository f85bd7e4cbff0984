"""The form that plans a new campaign (``n`` on the campaign screen); ``procedures.campaign.new_campaign`` checks it.

The dialog dismisses the new campaign's name, or None; bad input stays on the form as one line saying what to do.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, VerticalScroll
from textual.markup import escape
from textual.screen import ModalScreen
from textual.widgets import Button, Checkbox, Input, Label, Select, Static

from ...core.errors import SmatuiError
from ...core.limits import LIMITS, LimitError
from ...procedures import campaign as cp
from ..fields import FieldError, initial, read

if TYPE_CHECKING:
    from textual import getters

    from ..app import SmaApp


def friendly(exc: BaseException) -> str:
    """The procedures' one-line message, in the form's words (the CLI's flag names become field names)."""
    return str(exc).replace("--grid", "Grid").replace("--controllers", "Controllers")


class NewCampaignDialog(ModalScreen[str | None]):
    """The campaign form; dismisses the new campaign's name, or None. Bad input: one line saying what to do."""

    BINDINGS = [Binding("ctrl+s", "create", "Create"), Binding("escape", "cancel", "Cancel")]

    if TYPE_CHECKING:
        app = getters.app(SmaApp)

    def __init__(self, sessions_dir, default_cycles: int = 100) -> None:
        super().__init__()
        self.sessions_dir = sessions_dir
        self.default_cycles = default_cycles

    def compose(self) -> ComposeResult:
        with VerticalScroll(id="dialog", classes="dialog new-campaign"):
            yield Static("[b]New campaign[/b]   Tab moves between fields; ctrl+s creates it.", classes="section")
            for fid, label, value, hint in (
                ("camp-name", "Name", "", "a plain name, e.g. paper14"),
                ("camp-grid", "Grid", "paper", "'paper' (14 trials) or temperatures 100,140,180 degC"),
                ("camp-cycles", "Cycles per trial", str(self.default_cycles), "100 in the paper"),
                ("camp-seed", "Seed", initial("seed"), f"the simulated bundles' draws ({LIMITS['seed'].describe()})"),
            ):
                with Horizontal(classes="field"):
                    yield Label(label, classes="field-label")
                    yield Input(value, placeholder=hint, id=fid, tooltip=hint)
            with Horizontal(classes="field"):
                yield Label("Generators", classes="field-label")
                yield Select(
                    [("C1 and C2", "C1,C2"), ("C1 only", "C1"), ("C2 only", "C2")],
                    value="C1,C2",
                    allow_blank=False,
                    id="camp-controllers",
                )
            yield Checkbox("Adaptive (each next T_SET chosen from the data; no grid)", id="camp-adaptive")
            yield Static("", id="camp-error", classes="line -error")
            with Horizontal(classes="buttons"):
                yield Button("Create (ctrl+s)", id="create", variant="primary")
                yield Button("Cancel (escape)", id="cancel")

    def on_mount(self) -> None:
        self.query_one("#camp-error").display = False
        for inp in self.query(Input):
            inp.cursor_blink = self.app.settings.animations
        self.query_one("#camp-name", Input).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        self.action_create() if event.button.id == "create" else self.action_cancel()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        self.focus_next()

    def value(self, fid: str) -> str:
        return self.query_one(f"#{fid}", Input).value.strip()

    def fail(self, message: str) -> None:
        line = self.query_one("#camp-error", Static)
        line.update(f"Cannot create: {escape(message)}")
        line.display = True

    def action_create(self) -> None:
        try:
            cycles = int(read("cycles", self.value("camp-cycles"), "Cycles per trial"))
            seed = int(read("seed", self.value("camp-seed"), "Seed"))
            if not self.value("camp-name"):
                raise FieldError("Name is empty: type a plain name such as paper14")
            plan = cp.new_campaign(
                self.value("camp-name"),
                self.sessions_dir,
                grid=self.value("camp-grid") or "paper",
                controllers=str(self.query_one("#camp-controllers", Select).value).split(","),
                cycles=cycles,
                adaptive=self.query_one("#camp-adaptive", Checkbox).value,
                seed=seed,
            )
        except (FieldError, LimitError, SmatuiError, OSError) as exc:
            self.fail(friendly(exc))
            return
        self.dismiss(plan.name)

    def action_cancel(self) -> None:
        self.dismiss(None)
