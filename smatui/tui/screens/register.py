"""Bundle registration: a validated form; a saved bundle goes straight on to the hot-swap checklist."""

from __future__ import annotations

from datetime import date

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, VerticalScroll
from textual.widgets import Button, Footer, Header, Input, Label, Static

from ...store.bundles import DEFAULT_WIRE, BundleRecord
from ...store.session import SessionError, check_plain_name
from .base import StepScreen

FIELDS = [
    # id, label, help
    ("bundle-id", "Bundle id", "a plain name written on the bracket, e.g. B07"),
    ("wire", "Wire", "type, diameter and form of the SMA"),
    ("thermocouples", "Thermocouple per wire", "one label per wire, comma-separated; wire i is on rig channel i"),
    ("limb", "Limb", "which limb body the bundle goes into"),
    ("fabricated", "Fabrication date", "YYYY-MM-DD"),
    ("operator", "Operator", "who fabricated and fitted the bundle"),
    ("notes", "Notes", "optional"),
]


class RegisterScreen(StepScreen):
    AUTO_FOCUS = "#bundle-id"  # the cursor starts in the first field
    BINDINGS = [Binding("ctrl+s", "save", "Save and continue"), Binding("escape", "back", "Cancel")]

    def compose(self) -> ComposeResult:
        n = self.app.rig.info.n_channels
        defaults = {
            "wire": DEFAULT_WIRE,
            "thermocouples": ", ".join(f"TC{i}" for i in range(n)),
            "fabricated": self.settings.now().date().isoformat(),
        }
        yield Header(show_clock=False)
        with VerticalScroll(id="form"):
            yield Static(
                "[b]Register a new bundle[/b]   Tab moves between fields; ctrl+s saves and opens the hot-swap "
                "checklist.",
                classes="section",
            )
            for fid, label, help_text in FIELDS:
                with Horizontal(classes="field"):
                    yield Label(label, classes="field-label")
                    yield Input(value=defaults.get(fid, ""), placeholder=help_text, id=fid, tooltip=help_text)
            with Horizontal(classes="buttons"):
                yield Button("Save and continue (ctrl+s)", id="save", variant="primary")
                yield Button("Cancel (esc)", id="cancel")
        # Outside the scrolling form, just above the footer: seen whatever the terminal's height.
        yield Static("", id="form-error", classes="error")
        yield Footer()

    def on_mount(self) -> None:
        for inp in self.query(Input):
            inp.cursor_blink = self.settings.animations
        self.query_one("#form-error").display = False

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "save":
            self.action_save()
        else:
            self.app.pop_screen()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        self.focus_next()

    def value(self, fid: str) -> str:
        return self.query_one(f"#{fid}", Input).value.strip()

    def fail(self, fid: str, message: str) -> None:
        error = self.query_one("#form-error", Static)
        error.update(f"[b]Cannot save:[/b] {message}")
        error.display = True
        self.query_one(f"#{fid}", Input).focus()

    def validate(self) -> BundleRecord | None:
        bid = self.value("bundle-id")
        try:
            check_plain_name(bid)
        except SessionError as exc:
            self.fail("bundle-id", str(exc) if bid else "enter the bundle id written on the bracket (e.g. B07)")
            return None
        if self.registry.get(bid) is not None:
            self.fail("bundle-id", f"bundle '{bid}' is already registered: a new bundle needs a new id")
            return None
        if not self.value("wire"):
            self.fail("wire", "describe the wire (the default is the paper's Flexinol 90 degC, 0.020 in, coiled)")
            return None
        tcs = [t.strip() for t in self.value("thermocouples").split(",") if t.strip()]
        n = self.app.rig.info.n_channels
        if not 1 <= len(tcs) <= n:
            self.fail("thermocouples", f"give one thermocouple label per wire, 1 to {n} (this rig has {n} channels)")
            return None
        if len(set(tcs)) != len(tcs):
            self.fail("thermocouples", "each wire needs its own thermocouple: the labels repeat")
            return None
        fab = self.value("fabricated")
        try:
            fab_date = date.fromisoformat(fab)
        except ValueError:
            self.fail("fabricated", f"'{fab}' is not a date: write it as YYYY-MM-DD")
            return None
        if fab_date > self.settings.now().date():
            self.fail("fabricated", f"{fab} is in the future: check the fabrication date")
            return None
        if not self.value("operator"):
            self.fail("operator", "enter the operator's name or initials (kept with every check)")
            return None
        return BundleRecord(
            id=bid,
            wire=self.value("wire"),
            thermocouples=tcs,
            limb=self.value("limb"),
            fabricated=fab,
            operator=self.value("operator"),
            notes=self.value("notes"),
            registered_at=self.now_iso(),
        )

    def action_save(self) -> None:
        record = self.validate()
        if record is None:
            return
        try:
            self.registry.register(record)
        except SessionError as exc:
            self.fail("bundle-id", str(exc))
            return
        self.app.selected_bundle = record.id
        self.app.notify(f"Bundle {record.id} registered. Now the hot-swap checklist.")
        self.app.pop_screen()
        self.app.open_step("checklist", record.id)
