"""The hot-swap checklist (paper, Hardware section), with the steps the rig can verify measured by it.

Steps go in order. A manual step is confirmed with Enter; a rig check runs with Enter in a procedure
thread. A failed check blocks the next step and says why and what to do; r retries it. Every outcome,
manual or measured, is stored in the bundle's record. On the load-cell step, t tares the load cell first
(``procedures.tare``, as ``smatui tare``); what it measured is shown on the step.
"""

from __future__ import annotations

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, VerticalScroll
from textual.markup import escape
from textual.widgets import Button, Footer, Header, Static

from ...procedures.checks import CheckResult, check_heat_pulse, check_load_cell, check_thermocouples
from ...procedures.tare import TareError, TareResult, tare_load_cell
from ..messages import CheckDone, ProcedureFinished
from ..widgets.rig_bar import RigBar
from .base import StepScreen

STEPS = [
    # key, text, rig check?
    ("bracket", "SMA coils attached to the bracket (module)", False),
    ("crimp", "Each SMA crimped to its lead wire on the module", False),
    ("tc_bonded", "A thermocouple bonded to each SMA at the rear of the bundle (conductive, insulating epoxy)", False),
    ("threaded", "Bundle threaded through the limb together with the ground (pink) wire", False),
    ("tip", "SMAs and ground wire crimped at the limb's tip", False),
    ("limb_bracket", "Limb placed in the 3D-printed bracket above the force plate", False),
    ("foot", "Foot fitted at the limb's end, just touching the force plate", False),
    ("rig_tc", "Every thermocouple reads a steady room temperature", True),
    ("rig_lc", "Load cell zeroed and steady", True),
    ("rig_pulse", "A short heat pulse on each wire warms only that wire; force shown", True),
]
#: The safe fault drills, on rigs that run in real time: a hung control loop and a silent host each get every
#: heater off within 0.6 s (procedures/drills.py; the outcome is kept with the bundle's checks).
DRILL_STEP = ("rig_drills", "Safety drills: a stalled control loop and a silent host switch the heaters off", True)
DRILL_RIGS = ("serial", "emulated")

RIG_HINT = {
    "rig_tc": "Heaters stay off; each thermocouple is read for a few seconds.",
    "rig_lc": "Heaters stay off; the load cell is read for a few seconds. Do not touch the limb or the plate.",
    "rig_pulse": "Each wire in turn is heated briefly (low duty, stopped early if it gets warm); keep hands clear.",
    "rig_drills": "Wire 0 is heated to 140 degC twice; each time the control loop is made to stall or go silent, and "
    "the heaters must be off within 0.6 s. About a minute; keep hands clear.",
}

#: On the load-cell step, before its check: the tare (procedures/tare.py, as `smatui tare`).
TARE_HINT = "Press [b]t[/b] to tare it first (limb unloaded, wires cold)."

# The marks are escaped: "[x]" unescaped is a markup tag and would vanish.
MARK = {
    "pending": r"[dim]\[ ][/dim]",
    "current": "[b]>[/b]  ",
    "done": r"[$success]\[x][/]",
    "failed": r"[$error]\[!][/]",
    "running": r"[$warning]\[~][/]",
}


class ChecklistScreen(StepScreen):
    bundle_id: str  # opened on a bundle: SmaApp.open_step needs one
    BINDINGS = [
        Binding("enter", "confirm", "Done / run check"),
        Binding("r", "retry", "Retry check"),
        Binding("k", "calibrate", "Calibrate"),
        Binding("t", "tare", "Tare load cell"),
        Binding("escape", "back", "Back"),
    ]

    def __init__(self, bundle_id: str) -> None:
        super().__init__(bundle_id)
        self._steps: list | None = None
        self._status: list[str] | None = None
        self.index = 0
        self.results: list[str] = []
        self.failure: CheckResult | None = None
        self.taring = False
        self.tare_note = ""  # the last tare's outcome, shown on the load-cell step

    @property
    def steps(self) -> list:
        """The checklist; on a rig that runs in real time (the board, the emulator) the safe fault drills are a
        step of their own (read once the screen belongs to the app, which knows the rig)."""
        if self._steps is None:
            self._steps = STEPS + ([DRILL_STEP] if self.settings.rig_kind in DRILL_RIGS else [])
        return self._steps

    @property
    def status(self) -> list[str]:
        if self._status is None:
            self._status = ["pending"] * len(self.steps)
        return self._status

    def compose(self) -> ComposeResult:
        rec = self.registry.get(self.bundle_id)
        yield Header(show_clock=False)
        yield RigBar(id="rig-bar")
        with VerticalScroll(id="checklist"):
            yield Static(
                f"[b]Hot-swap checklist for bundle {self.bundle_id}[/b]  ({len(rec.thermocouples)} wires: "
                f"{', '.join(f'ch{i} {tc}' for i, tc in enumerate(rec.thermocouples))})",
                classes="section",
            )
            yield Static(id="steps", classes="panel")
            yield Static(id="current", classes="panel current")
            yield Static(id="results", classes="panel")
            with Horizontal(classes="buttons"):
                yield Button("Done (enter)", id="confirm", variant="primary")
                yield Button("Retry (r)", id="retry")
                yield Button("Calibrate (k)", id="calibrate", variant="success")
        yield Footer()

    def on_mount(self) -> None:
        for b in self.query(Button):
            b.can_focus = False  # Enter belongs to the checklist, not to a focused button
        self.status[0] = "current"
        self.redraw()

    # --- drawing ------------------------------------------------------------------------------------
    def redraw(self) -> None:
        self.refresh_bindings()
        lines = []
        for i, (_key, text, rig) in enumerate(self.steps):
            tag = " [cyan](rig check)[/cyan]" if rig else ""
            lines.append(f"{MARK[self.status[i]]} {i + 1:2d}. {text}{tag}")
        self.query_one("#steps", Static).update("\n".join(lines))
        cur = self.query_one("#current", Static)
        confirm = self.query_one("#confirm", Button)
        retry = self.query_one("#retry", Button)
        calib = self.query_one("#calibrate", Button)
        retry.display = self.failure is not None
        calib.display = self.complete
        confirm.display = not self.complete and self.failure is None
        cur.remove_class("failed")
        if self.complete:
            cur.update(
                "[$success][b]All steps passed.[/b][/] The checks are stored with the bundle, which is now "
                "'checked'. Next: calibrate its thermal model (press [b]k[/b]), or escape for home."
            )
        elif self.failure is not None:
            f = self.failure
            cur.add_class("failed")
            tare = ""
            if self.on_load_cell_step:  # the tare's outcome, or how to tare
                tare = f"{self.tare_note}\n" if self.tare_note else "Press [b]t[/b] to tare the load cell first.\n"
            cur.update(
                f"[$error][b]Check failed: {f.step}[/b][/]: {f.detail}\n[b]What to do:[/b] {f.what_to_do}\n{tare}"
                "The next step stays blocked until this check passes. Press [b]r[/b] to run it again."
            )
        elif self.taring:
            cur.update(
                "[$warning]Taring the load cell[/]: heaters off, a few seconds of readings. Do not touch the limb "
                "or the plate."
            )
        elif self.status[self.index] == "running":
            cur.update(
                f"[$warning]Running: {self.steps[self.index][1]}[/]\n{RIG_HINT[self.steps[self.index][0]]}  "
                "(escape aborts, heaters off)"
            )
        else:
            key, text, rig = self.steps[self.index]
            if rig:
                confirm.label = "Run check (enter)"
                hint = RIG_HINT[key]
                if key == "rig_lc":  # the tare's outcome first, where it is seen at 80x24
                    hint = f"{self.tare_note}\n{hint}\n{TARE_HINT}" if self.tare_note else f"{hint}\n{TARE_HINT}"
                cur.update(
                    f"Step {self.index + 1} (rig check): [b]{text}[/b]\n{hint}\nPress [b]enter[/b] to run the check."
                )
            else:
                confirm.label = "Done (enter)"
                cur.update(
                    f"Step {self.index + 1}: [b]{text}[/b]\nDo this step, then press [b]enter[/b] to confirm it."
                )
        self.query_one("#results", Static).update(
            "\n".join(self.results) or "[dim]Rig check results appear here.[/dim]"
        )

    def check_action(self, action: str, parameters) -> bool | None:
        if action == "retry":
            return self.failure is not None
        if action == "calibrate":
            return self.complete
        if action == "confirm":
            return not self.complete and self.failure is None
        if action == "tare":
            return self.on_load_cell_step and not self.running
        return True

    @property
    def on_load_cell_step(self) -> bool:
        """The current step is the load-cell check (passed or not yet): the tare belongs there."""
        return not self.complete and self.steps[self.index][0] == "rig_lc"

    @property
    def complete(self) -> bool:
        return all(s == "done" for s in self.status)

    # --- actions ------------------------------------------------------------------------------------
    def on_button_pressed(self, event: Button.Pressed) -> None:
        assert event.button.id is not None  # every button here has an id
        {"confirm": self.action_confirm, "retry": self.action_retry, "calibrate": self.action_calibrate}[
            event.button.id
        ]()

    def action_confirm(self) -> None:
        if self.running or self.complete:
            return
        if self.failure is not None:
            self.action_retry()
            return
        key, text, rig = self.steps[self.index]
        if rig:
            self.start_check(key)
        else:
            self.store(
                [CheckResult(text, True, f"confirmed by {self.registry.get(self.bundle_id).operator or 'operator'}")]
            )
            self.advance()

    def action_retry(self) -> None:
        if self.failure is None or self.running:
            return
        self.failure = None
        self.start_check(self.steps[self.index][0])

    def action_tare(self) -> None:
        """Tare the load cell (the limb unloaded), in a procedure thread like the checks; the step stays current."""
        if self.running or not self.on_load_cell_step:
            return
        app = self.app
        self.taring = True
        self.start_runner("tare", lambda runner: tare_load_cell(app.rig))
        self.redraw()

    def _tare_finished(self, message: ProcedureFinished) -> None:
        self.taring = False
        result = message.result
        if isinstance(result, TareResult):
            self.tare_note = f"[$success]Tared.[/] {escape(result.line())}"
            self.results.append(f"  [$success]tare[/]  load cell: {escape(result.line())}")
            self.store([CheckResult("load cell tare", True, result.line(), "", result.to_json())])
        else:
            error = message.error
            why = escape(str(error) if isinstance(error, TareError) else f"the tare stopped: {error}")
            self.tare_note = f"[$error]Not tared:[/] {why}"
            self.results.append(f"  [$error]tare refused[/]  load cell: {why}")
        self.redraw()

    def action_calibrate(self) -> None:
        if self.complete:
            self.app.pop_screen()
            self.app.open_step("calibrate", self.bundle_id)

    def advance(self) -> None:
        self.status[self.index] = "done"
        if self.index + 1 < len(self.steps):
            self.index += 1
            self.status[self.index] = "current"
        else:
            rec = self.registry.get(self.bundle_id)
            if rec.state == "registered":
                rec.state = "checked"
                self.registry.save(rec)
        self.redraw()

    def store(self, results: list[CheckResult]) -> None:
        rec = self.registry.get(self.bundle_id)
        at = self.now_iso()
        rec.checks.extend(r.to_record(at) for r in results)
        self.registry.save(rec)

    # --- rig checks in a procedure thread ----------------------------------------------------------
    def start_check(self, key: str) -> None:
        from ...procedures import bench

        app = self.app
        params = self.settings.check_params
        channels = list(range(len(self.registry.get(self.bundle_id).thermocouples)))
        hold = None
        if key not in ("rig_tc", "rig_lc"):  # the heat pulse and the drills heat the bundle: one run at a time
            try:
                hold = bench.hold_bundle(self.registry, self.bundle_id)
            except bench.BenchError as exc:
                self.results.append(f"  [$error]Cannot start: {escape(str(exc))}[/]")
                self.redraw()
                return
        self.status[self.index] = "running"
        self.results.append(f"[b]{self.steps[self.index][1]}[/b]")

        def work(runner) -> list[CheckResult]:
            stop, on_sample = runner.stop_requested, runner.on_step
            if key == "rig_tc":
                return check_thermocouples(app.rig, app.clock, channels, params, on_sample, stop)
            if key == "rig_lc":
                return [check_load_cell(app.rig, app.clock, params, on_sample, stop)]
            if key == "rig_drills":
                return self._drills(runner)
            out = []
            for ch in channels:
                if stop():
                    break
                r = check_heat_pulse(app.rig, app.clock, ch, params, on_sample, stop)
                runner.target.post_message(CheckDone(r))
                out.append(r)
                if not r.ok:
                    break
            return out

        try:
            self.start_runner(f"check-{key}", work, hold=hold)  # the runner lets the hold go when its thread ends
        except BaseException:
            if hold is not None:
                hold.release()
            raise
        self.redraw()

    def _drills(self, runner) -> list[CheckResult]:
        """The safe drills (procedures/drills.py) on this bundle, each a check result kept with the bundle."""
        from ...procedures import bench
        from ...procedures.drills import DRILLS, run_drill
        from ...procedures.fatigue import TrialSpec, resolve_session_path

        app = self.app
        record = self.registry.get(self.bundle_id)
        model = bench.choose_model(app.rig, record, strict=False).model
        out = []
        for fault in (name for name, info in DRILLS.items() if info.safe_on_board):
            if runner.stop_requested():
                break
            spec = TrialSpec("C1", 140.0, 3, self.bundle_id, protocol="drill")
            path = resolve_session_path(self.settings.sessions_dir, None, spec)
            res = run_drill(
                fault,
                app.rig,
                app.clock,
                model,
                path,
                bundle=self.bundle_id,
                rig_kind=self.settings.rig_kind,
                bundle_record=record.to_dict() if record else None,
            )
            r = CheckResult(
                f"drill {fault}",
                res.passed,
                res.why,
                "" if res.passed else "do not leave the rig unattended until this drill passes",
                res.to_json(),
            )
            runner.target.post_message(CheckDone(r))
            out.append(r)
            if not r.ok:
                break
        return out

    def on_check_done(self, message: CheckDone) -> None:
        self.results.append(self._line(message.result))
        self.redraw()

    @staticmethod
    def _line(r: CheckResult) -> str:
        return f"  {'[$success]pass[/]' if r.ok else '[$error]FAIL[/]'}  {r.step}: {r.detail}"

    def pull_live(self) -> None:
        samples = self.runner.drain() if self.runner else []
        if samples:
            self.query_one(RigBar).show_step(samples[-1])  # the bar reads the rig itself again once the check ends

    def aborting(self) -> None:
        self.query_one("#current", Static).update("[$warning]Stopping the check: heaters off...[/]")

    def procedure_finished(self, message: ProcedureFinished) -> None:
        if self.taring:
            self._tare_finished(message)
            return
        key = self.steps[self.index][0]
        if message.error is not None:
            results = [
                CheckResult(
                    self.steps[self.index][1],
                    False,
                    f"the check stopped: {message.error}",
                    "check the rig connection (cable, power), then retry",
                )
            ]
        else:
            results = list(message.result or [])
            if message.runner.stop_requested():
                results.append(
                    CheckResult(
                        self.steps[self.index][1],
                        False,
                        "stopped by the operator before it finished",
                        "press r to run the check again",
                    )
                )
        stepwise = ("rig_pulse", "rig_drills")  # these post each result as it comes
        if key not in stepwise or message.error is not None or message.runner.stop_requested():
            new = results if key not in stepwise else results[-1:]
            self.results.extend(self._line(r) for r in new)
        if (
            key == "rig_pulse"
            and len(results) < len(self.registry.get(self.bundle_id).thermocouples)
            and all(r.ok for r in results)
        ):
            results.append(
                CheckResult(self.steps[self.index][1], False, "not every wire was pulsed", "press r to run it again")
            )
        self.store(results)
        failed = next((r for r in results if not r.ok), None)
        if failed is None and results:
            self.advance()
        else:
            self.failure = failed
            self.status[self.index] = "failed"
            self.redraw()
