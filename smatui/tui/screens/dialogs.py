"""Modal dialogs: a yes/no confirmation, a fault report, the help screen."""

from __future__ import annotations

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.screen import ModalScreen
from textual.widgets import Button, Input, Static


class ConfirmDialog(ModalScreen[bool]):
    """Dismisses True (yes) or False (no / Escape)."""

    BINDINGS = [Binding("y", "answer(True)", "Yes"), Binding("n,escape", "answer(False)", "No")]

    def __init__(self, question: str, yes: str = "Yes", no: str = "No", *, danger: bool = True) -> None:
        super().__init__()
        self.question, self.yes, self.no, self.danger = question, yes, no, danger

    def compose(self) -> ComposeResult:
        with Vertical(id="dialog", classes="dialog"):
            yield Static(self.question, id="question")
            with Horizontal(classes="buttons"):
                yield Button(f"{self.yes} (y)", id="yes", variant="error" if self.danger else "primary")
                yield Button(f"{self.no} (n)", id="no")

    def on_mount(self) -> None:
        self.query_one("#no", Button).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        self.dismiss(event.button.id == "yes")

    def action_answer(self, value: bool) -> None:
        self.dismiss(value)


class OverrideDialog(ModalScreen[str | None]):
    """The interlock refused a run on the real rig: dismisses 'NAME: REASON' to override it, or None."""

    BINDINGS = [Binding("escape", "cancel", "Cancel")]

    def __init__(self, refusal: str) -> None:
        super().__init__()
        self.refusal = refusal

    def compose(self) -> ComposeResult:
        with Vertical(id="dialog", classes="dialog"):
            yield Static(self.refusal, id="question", markup=False)
            yield Static("To heat it anyway, say who you are and why (kept in the session):")
            yield Input(placeholder="NAME: REASON", id="override")
            with Horizontal(classes="buttons"):
                yield Button("Override and continue", id="yes", variant="error")
                yield Button("Cancel (escape)", id="no")

    def on_mount(self) -> None:
        self.query_one("#override", Input).focus()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        self.dismiss(event.value.strip() or None)

    def on_button_pressed(self, event: Button.Pressed) -> None:
        self.dismiss(self.query_one("#override", Input).value.strip() or None if event.button.id == "yes" else None)

    def action_cancel(self) -> None:
        self.dismiss(None)


class FaultDialog(ModalScreen[None]):
    """What happened, what to do, and that the heaters are off."""

    BINDINGS = [Binding("enter,escape", "close", "OK")]

    def __init__(
        self, title: str, what: str, what_to_do: str = "", state: str = "Heaters are off and the session is saved."
    ) -> None:
        super().__init__()
        self.title_text, self.what, self.what_to_do, self.state = title, what, what_to_do, state

    def compose(self) -> ComposeResult:
        with Vertical(id="dialog", classes="dialog fault"):
            yield Static(f"[b]{self.title_text}[/b]", id="fault-title")
            yield Static(f"What happened: {self.what}", id="fault-what")
            if self.what_to_do:
                yield Static(f"What to do: {self.what_to_do}", id="fault-todo")
            yield Static(self.state, id="fault-state")
            with Horizontal(classes="buttons"):
                yield Button("OK (enter)", id="ok", variant="primary")

    def on_mount(self) -> None:
        self.query_one("#ok", Button).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        self.dismiss(None)

    def action_close(self) -> None:
        self.dismiss(None)
