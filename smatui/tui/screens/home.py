"""Home: rig status with a live reading, the bundle registry, recent sessions, and the way to every step."""

from __future__ import annotations

import math
import threading
import time
from typing import TYPE_CHECKING

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Vertical
from textual.screen import Screen
from textual.widgets import DataTable, Footer, Header, Static

from ...procedures import bench
from ...rig.base import LinkLost, RigError
from ...rig.capabilities import Reconnects, applied_duties
from ...store.catalog import recent_sessions
from ...store.session import SessionError
from ..alarm import MeasuredHeat
from ..layout import fit_to_terminal

if TYPE_CHECKING:
    from textual import getters

    from ..app import SmaApp

NEXT_STEP = {
    "registered": ("the hot-swap checklist", "c"),
    "checked": ("calibration", "k"),
    "calibrated": ("a fatigue run", "f"),
    "lifted": ("the report with its lift results; a fatigue trial needs a fresh bundle", "r"),
    "fatigued": ("the report; another trial needs a fresh bundle", "r"),
    "retired": ("nothing: this bundle is retired", ""),
}


BACKEND_NAMES = {
    "sim": "simulated rig (no hardware)",
    "serial": "Arduino board over USB serial",
    "emulated": "emulated firmware (simavr)",
}


def latest_checks(checks: list[dict]) -> dict[str, dict]:
    """Each checked item's latest outcome (a retried check is recorded twice; only the last one counts)."""
    return {c.get("step", "?"): c for c in checks}


def checks_cell(checks: list[dict]) -> str:
    """The bundle table's Checks cell: 'passed', '2 failed' or '-' (not a count of stored records)."""
    latest = latest_checks(checks)
    if not latest:
        return "-"
    failed = sum(1 for c in latest.values() if not c.get("ok"))
    return f"{failed} failed" if failed else "passed"


def checks_sentence(checks: list[dict]) -> str:
    latest = latest_checks(checks)
    if not latest:
        return ""
    failed = [step for step, c in latest.items() if not c.get("ok")]
    if failed:
        return f"Checklist: {len(latest) - len(failed)} of {len(latest)} items passed; failing: {', '.join(failed)}."
    return f"Checklist: all {len(latest)} items passed (manual steps and rig measurements)."


class HomeScreen(Screen):
    BINDINGS = [
        Binding("n", "step('register')", "New"),  # short words: Quit, HEAT OFF and Help must fit at 80 columns
        Binding("c", "step('checklist')", "Checks"),
        Binding("k", "step('calibrate')", "Calib"),
        Binding("f", "step('fatigue')", "Fatigue"),
        Binding("l", "step('lift')", "Lift"),
        Binding("r", "step('report')", "Report"),
        Binding("m", "step('campaign')", "Campaigns", show=False),  # no room left at 80 columns: help and palette
    ]

    if TYPE_CHECKING:
        app = getters.app(SmaApp)

    def compose(self) -> ComposeResult:
        yield Header(show_clock=False)
        with Vertical(id="home"):
            yield Static(id="rig-status", classes="panel")
            yield Static("[b]Bundles[/b]  (arrow keys select; the steps act on the selected bundle)", classes="section")
            yield DataTable(id="bundles", cursor_type="row", zebra_stripes=True)
            yield Static(id="next-step", classes="hint")
            yield Static("[b]Recent sessions[/b]", classes="section")
            yield DataTable(id="sessions", cursor_type="row", zebra_stripes=True)
        yield Footer(compact=True)  # compact: every key, HEAT OFF included, fits at 80 columns

    def on_mount(self) -> None:
        self._measured = MeasuredHeat()
        t = self.query_one("#bundles", DataTable)
        t.add_columns("Bundle", "State", "Cycles done", "Highest T_SET", "Sessions", "Checks", "Model", "Registered")
        s = self.query_one("#sessions", DataTable)
        s.add_columns("Session", "Protocol", "Gen", "T_SET", "Status", "Cycles")
        self.reload()
        self.poll_rig(first=True)
        hz = self.app.settings.rig_poll_hz
        if hz > 0:
            self.set_interval(1.0 / hz, self.poll_rig)

    def on_screen_resume(self) -> None:
        fit_to_terminal(self)
        self.reload()

    def on_resize(self, event) -> None:
        fit_to_terminal(self)

    # --- live rig reading (only while no procedure holds the rig) ----------------------------------
    def poll_rig(self, first: bool = False) -> None:
        app = self.app
        info = app.rig.info
        head = (
            f"[b]Rig:[/b] {BACKEND_NAMES.get(info.backend, info.backend)}"
            + (f" on {info.port}" if info.port else "")
            + (f", firmware {info.firmware_version}" if info.firmware_version else "")
            + f", {info.n_channels} channels, {app.settings.speed_text}"
        )
        if self._reconnecting:
            self.query_one("#rig-status", Static).update(
                head + f"\n[$warning]link lost ({self._link_error}); reconnecting...[/]"
            )
            return
        if not app.rig_lock.acquire(blocking=False):
            self._measured.reset()
            self.query_one("#rig-status", Static).update(head + "\n[$warning]a procedure is using the rig[/]")
            return
        try:
            if not first:
                bench.advance_idle(app.clock, 1.0 / max(app.settings.rig_poll_hz, 1e-9))
            s = app.rig.read_sample()
            temps = "  ".join(
                f"ch{i} {t:5.1f} degC" if math.isfinite(t) else f"ch{i} [$error]fault[/]"
                for i, t in enumerate(s.temps_c)
            )
            duties = applied_duties(app.rig)
            heat = "heaters off" if duties is None or not any(duties) else "[$error]heating[/]"
            uncommanded = self._measured.observe(app, app.clock.now(), s)  # nobody commands heat here
            if uncommanded:
                wires = ", ".join(str(i + 1) for i in uncommanded)
                heat = f"[$error]wire {wires} heating with duty 0[/] (commanded: heaters off)"
            line = f"{temps}   force {s.force_n:+.3f} N   {heat}"
        except LinkLost as exc:
            line = f"[$error]link lost: {exc}[/]"
            self._link_error = str(exc)
            if isinstance(app.rig, Reconnects):
                reconnect = app.rig.reconnect
                line += "; reconnecting..."
                self._reconnecting = True
                threading.Thread(
                    target=self._reconnect, args=(reconnect,), name="smatui-reconnect", daemon=True
                ).start()
        except RigError as exc:
            line = f"[$error]rig not answering: {exc}[/]"
        finally:
            app.rig_lock.release()
        self.query_one("#rig-status", Static).update(f"{head}\n{line}")

    _reconnecting = False
    _link_error = ""
    _measured = MeasuredHeat()  # replaced per screen in on_mount

    def _reconnect(self, reconnect) -> None:
        """In a thread: a handshake can take seconds, the screen keeps drawing. The live view resumes after."""
        with self.app.rig_lock:
            try:
                reconnect()
            except RigError as exc:
                self._link_error = str(exc)
                time.sleep(1.0)  # the board may still be booting: try again at the next poll
            finally:
                self._reconnecting = False

    # --- tables -------------------------------------------------------------------------------------
    def reload(self) -> None:
        app = self.app
        t = self.query_one("#bundles", DataTable)
        t.clear()
        try:
            bundles = app.registry.load()
        except SessionError as exc:
            self.query_one("#next-step", Static).update(f"[$error]{exc}[/]")
            bundles = {}
        for bid, rec in bundles.items():
            t.add_row(
                bid,
                rec.state,
                str(rec.cycles_done),
                "-" if rec.highest_t_set_c is None else f"{rec.highest_t_set_c:g} degC",
                str(len(rec.sessions)),
                checks_cell(rec.checks),
                "accepted" if rec.model else "-",
                rec.registered_at[:10] or "-",
                key=bid,
            )
        if bundles:
            ids = list(bundles)
            want = app.selected_bundle if app.selected_bundle in bundles else ids[-1]
            t.move_cursor(row=ids.index(want))
            app.selected_bundle = want
        else:
            app.selected_bundle = None
        self.show_next_step()
        s = self.query_one("#sessions", DataTable)
        s.clear()
        infos = recent_sessions(app.settings.sessions_dir)
        for info in infos:
            s.add_row(
                info.name,
                info.protocol,
                info.controller,
                "-" if info.t_set_c is None else f"{info.t_set_c:g}",
                info.status,
                str(info.cycles),
            )
        if not infos:
            s.add_row("(no sessions yet)", "", "", "", "", "")

    def show_next_step(self) -> None:
        app = self.app
        hint = self.query_one("#next-step", Static)
        if app.selected_bundle is None:
            hint.update("No bundle registered yet. Press [b]n[/b] to register the bundle you are fitting.")
            return
        rec = app.registry.get(app.selected_bundle)
        assert rec is not None  # the selection is a row of the registry's table
        what, key = NEXT_STEP.get(rec.state, ("", ""))
        checked = checks_sentence(rec.checks)
        hint.update(
            f"Selected [b]{rec.id}[/b] ({rec.state}). Next: {what}"
            + (f" (press [b]{key}[/b])" if key else "")
            + ".  n registers another bundle; ctrl+p lists every step."
            + (f"\n{checked}" if checked else "")
        )

    def on_data_table_row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        if event.data_table.id == "bundles" and event.row_key is not None and event.row_key.value:
            self.app.selected_bundle = event.row_key.value
            self.show_next_step()

    def action_step(self, step: str) -> None:
        self.app.open_step(step)
