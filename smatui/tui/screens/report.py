"""Report: the analysis over chosen fatigue and lift sessions, with terminal plots; export beside the sessions.

The work is ``analysis.commands.build_report``, the same as ``smatui report``: decay fits per fatigue
trial, the maximum-life temperature, and the validation lift's comparison when lift sessions are ticked.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from textual import work
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, VerticalScroll
from textual.widgets import Button, DataTable, Footer, Header, Input, Label, SelectionList, Static
from textual_plotext import PlotextPlot

from ...analysis.report import render_text, to_json
from ...core.errors import InputError
from ...store.catalog import recent_sessions
from ..messages import ExportDone, ReportReady
from .base import StepScreen

PROTOCOLS = ("fatigue", "lift")
MAX_LEGEND = 4  # more trials than this: the legend would cover the plot; the table names them instead


def default_ticked(info) -> bool:
    """Ticked at first: finished sessions with at least one completed cycle (a 0-cycle abort is no trial)."""
    return info.status != "running" and info.cycles > 0


def prose_of(text: str) -> str:
    """render_text's lines after its table (the table itself is shown as a DataTable that scrolls)."""
    return text.split("\n\n", 1)[1].strip() if "\n\n" in text else ""


class ReportScreen(StepScreen):
    BINDINGS = [
        Binding("ctrl+r", "analyse", "Analyse"),
        Binding("ctrl+e", "export", "Export"),
        Binding("escape", "back", "Back"),
    ]

    def __init__(self) -> None:
        super().__init__(None)
        self.report = None
        self.selected_paths: list[str] = []

    def compose(self) -> ComposeResult:
        yield Header(show_clock=False)
        with VerticalScroll(id="report"):
            yield Static(
                "[b]Report[/b]: decay fit per fatigue trial, F_inf against T_SET, the maximum-life temperature, "
                "and the validation lift. Space ticks sessions; ctrl+r analyses the ticked ones.",
                classes="section",
            )
            yield SelectionList[str](id="session-list")
            yield Static(id="report-status", classes="line")
            yield Static(id="recommend", classes="panel")
            with Horizontal(id="plots"):
                yield PlotextPlot(id="plot-force")
                yield PlotextPlot(id="plot-finf")
            yield DataTable(id="trial-table", zebra_stripes=True, cursor_type="row")
            yield Static(id="report-text", classes="report-text")
            yield Static(id="lift-text", classes="report-text")
            with Horizontal(classes="field"):
                yield Label("Export to", classes="field-label")
                yield Input(str(self.settings.reports_dir), id="out-dir")
            with Horizontal(classes="buttons"):
                yield Button("Analyse (ctrl+r)", id="analyse", variant="primary")
                yield Button("Export (ctrl+e)", id="export")
        yield Footer()

    def on_mount(self) -> None:
        for b in self.query(Button):
            b.can_focus = False
        self.query_one("#out-dir", Input).cursor_blink = self.settings.animations
        sl = self.query_one("#session-list", SelectionList)
        infos = [i for i in recent_sessions(self.settings.sessions_dir, limit=500) if i.protocol in PROTOCOLS]
        for info in sorted(infos, key=lambda i: (i.protocol, i.name)):
            t = "-" if info.t_set_c is None else f"{info.t_set_c:g} degC"
            kind = "lift, " if info.protocol == "lift" else ""
            sl.add_option(
                (
                    f"{info.name}  ({kind}{info.controller}, {t}, {info.cycles} cycles, {info.status})",
                    str(info.path),
                    default_ticked(info),
                )
            )
        self.query_one("#plots").display = False
        self.query_one("#trial-table").display = False
        n_fatigue = sum(1 for i in infos if i.protocol == "fatigue")
        n_lift = len(infos) - n_fatigue
        if not infos:
            self.set_status(
                "No fatigue or lift sessions in the sessions folder yet: run a fatigue trial first (home: f)."
            )
        else:
            unticked = sum(1 for i in infos if not default_ticked(i))
            self.set_status(
                f"{n_fatigue} fatigue and {n_lift} lift sessions found"
                + (f" ({unticked} without a completed cycle left unticked)" if unticked else "")
                + ". Press ctrl+r to analyse the ticked ones."
            )

    def set_status(self, text: str, kind: str = "") -> None:
        line = self.query_one("#report-status", Static)
        line.update(text)
        for k in ("ok", "warning", "error"):
            line.set_class(k == kind, f"-{k}")

    def on_button_pressed(self, event: Button.Pressed) -> None:
        assert event.button.id is not None  # every button here has an id
        {"analyse": self.action_analyse, "export": self.action_export}[event.button.id]()

    # --- analysis in a worker thread (fits can take a moment) ------------------------------------------
    def action_analyse(self) -> None:
        paths = list(self.query_one("#session-list", SelectionList).selected)
        if not paths:
            self.set_status("Tick at least one session (space), then ctrl+r.", "error")
            return
        self.set_status(f"Analysing {len(paths)} sessions...")
        self.analyse_in_thread(paths)

    @work(thread=True, exclusive=True, group="report", exit_on_error=False)
    def analyse_in_thread(self, paths: list[str]) -> None:
        from ...analysis.commands import build_report

        try:
            outcome = build_report(paths)
        except InputError as exc:
            self.post_message(ReportReady(None, "", [], error=str(exc)))
            return
        lift_text = outcome.lift.render_text() if outcome.lift is not None else ""
        self.selected_paths = paths  # what an export analyses again
        self.post_message(ReportReady(outcome.report, render_text(outcome.report), outcome.skipped, lift_text))

    def on_report_ready(self, message: ReportReady) -> None:
        if message.report is None:
            self.set_status(f"Nothing to analyse: {message.error}.", "error")
            return
        self.show_report(message.report, message.text, message.skipped, message.lift_text)

    def show_report(self, report, text: str, skipped=(), lift_text: str = "") -> None:
        self.report = report
        ml = report.max_life
        rec = (
            f"[b]Recommended maximum-life temperature: {ml.recommended_c:g} degC[/b] (from {ml.recommended_from})"
            if ml.recommended_c is not None
            else "[b]No maximum-life temperature can be recommended yet.[/b]"
        )
        self.query_one("#recommend", Static).update(f"{rec}\n{ml.message}")
        note = "".join(f"\nskipped {Path(s.path).name}: {s.why}" for s in skipped)
        lifts = " and the validation lift" if lift_text else ""
        self.set_status(
            f"{len(report.trials)} fatigue trials analysed{lifts}. Press ctrl+e to export report.md, "
            f"report.json and figures.{note}",
            "ok",
        )
        self.fill_table(report)
        self.query_one("#report-text", Static).update(prose_of(text))
        lift = self.query_one("#lift-text", Static)
        lift.update(lift_text)
        lift.display = bool(lift_text)
        self.query_one("#plots").display = bool(report.trials)
        self.draw_plots(report)

    def fill_table(self, report) -> None:
        table = self.query_one("#trial-table", DataTable)
        table.clear(columns=True)
        table.add_columns("Session", "Gen", "T_SET C", "Cycles", "Fit", "F_inf N", "95% CI N", "RMSE N", "Outl.")
        for ta in report.trials:
            r, f = ta.record, ta.fit
            ok = f.ok and math.isfinite(f.f_inf_n)
            ci = f"{f.f_inf_ci_n[0]:.3f}..{f.f_inf_ci_n[1]:.3f}" if ok else "-"
            table.add_row(
                Path(r.session).stem,
                r.controller,
                f"{r.t_set_c:g}",
                str(f.n_cycles),
                f.model if f.ok else "none",
                f"{f.f_inf_n:.3f}" if ok else "-",
                ci,
                f"{f.rmse_n:.4f}" if f.ok else "-",
                str(r.n_removed),
            )
        table.display = bool(report.trials)

    def draw_plots(self, report) -> None:
        pf = self.query_one("#plot-force", PlotextPlot)
        plt = pf.plt
        plt.clear_figure()
        legend = len(report.trials) <= MAX_LEGEND
        for ta in report.trials:
            r, f = ta.record, ta.fit
            v = np.asarray(r.cycles, float)
            y = np.asarray(r.f_max_n, float)
            ok = np.isfinite(v) & np.isfinite(y)
            label = f"{r.controller} {r.t_set_c:g}C" if legend else None
            if ok.any():
                plt.scatter(v[ok].tolist(), y[ok].tolist(), label=label, marker="dot")
            if f.ok and ok.any():
                vv = np.linspace(v[ok].min(), v[ok].max(), 60)
                plt.plot(vv.tolist(), f.predict(vv).tolist(), marker="braille")
        plt.title("Max force per cycle, with fits" + ("" if legend else " (trials: see the table)"))
        plt.xlabel("cycle")
        plt.ylabel("N")
        pf.refresh()
        pi = self.query_one("#plot-finf", PlotextPlot)
        plt = pi.plt
        plt.clear_figure()
        any_point = False
        for gen in sorted({ta.record.controller for ta in report.trials}):
            good = sorted(
                (ta for ta in report.trials if ta.record.controller == gen and ta.fit.ok),
                key=lambda ta: ta.record.t_set_c,
            )
            if good:
                any_point = True
                plt.plot([ta.record.t_set_c for ta in good], [ta.fit.f_inf_n for ta in good], label=gen, marker="hd")
        curve = getattr(report, "curve", None)
        if curve is not None and curve.t_grid_c is not None:
            plt.plot(curve.t_grid_c[::4].tolist(), curve.f_grid_n[::4].tolist(), label="curve", marker="braille")
        if report.max_life.recommended_c is not None:
            plt.vline(report.max_life.recommended_c, "green")
        plt.title("F_inf vs T_SET" + ("" if any_point else " (no fitted trial yet)"))
        plt.xlabel("T_SET (degC)")
        plt.ylabel("F_inf (N)")
        pi.refresh()

    # --- export ---------------------------------------------------------------------------------------
    def action_export(self) -> None:
        if self.report is None:
            self.set_status("Analyse first (ctrl+r), then export.", "error")
            return
        typed = self.query_one("#out-dir", Input).value.strip()
        out = (Path(typed).expanduser() if typed else self.settings.reports_dir).absolute()
        self.set_status(f"Exporting to {out}...")
        self.export_in_thread(self.selected_paths, self.report, out)

    @work(thread=True, exclusive=True, group="export", exit_on_error=False)
    def export_in_thread(self, paths: list[str], report, out: Path) -> None:
        from ...analysis.commands import build_report
        from ...analysis.report import write_report

        try:
            if paths:  # the same analysis again, writing report.md, the figures and the lift's files
                outcome = build_report(paths, out=str(out))
                written, doc = list(outcome.written), outcome.doc
            else:  # a report shown without sessions behind it (tests)
                written, doc = write_report(report, out), to_json(report)
            js = out / "report.json"
            js.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
            self.post_message(ExportDone(written + [js]))
        except (OSError, InputError) as exc:
            why = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
            self.post_message(ExportDone(None, f"cannot write the report to {out}: {why}; choose another folder"))

    def on_export_done(self, message: ExportDone) -> None:
        if message.paths is None:
            self.set_status(message.error, "error")
        else:
            folder = message.paths[0].parent if message.paths else ""
            self.set_status(f"Exported to {folder}: " + ", ".join(p.name for p in message.paths), "ok")
