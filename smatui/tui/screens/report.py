"""Report: the analysis over chosen fatigue sessions, with terminal plots; export to the report folder."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from textual import work
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, VerticalScroll
from textual.message import Message
from textual.widgets import Button, Footer, Header, Input, Label, SelectionList, Static
from textual_plotext import PlotextPlot

from ...analysis.report import analyse, render_text, to_json, write_report
from ...analysis.sessions import load_trials
from ...store.catalog import recent_sessions
from ..messages import ReportReady
from .base import StepScreen


class ExportDone(Message):
    def __init__(self, paths: list[Path] | None, error: str = "") -> None:
        super().__init__()
        self.paths, self.error = paths, error


class ReportScreen(StepScreen):
    BINDINGS = [
        Binding("ctrl+r", "analyse", "Analyse"),
        Binding("ctrl+e", "export", "Export"),
        Binding("escape", "back", "Back"),
    ]

    def __init__(self) -> None:
        super().__init__(None)
        self.report = None

    def compose(self) -> ComposeResult:
        yield Header(show_clock=False)
        with VerticalScroll(id="report"):
            yield Static("[b]Report[/b]: decay fit per trial, F_inf against T_SET, the maximum-life temperature. "
                         "Space ticks sessions; ctrl+r analyses the ticked ones.", classes="section")
            yield SelectionList[str](id="session-list")
            yield Static(id="report-status", classes="hint")
            yield Static(id="recommend", classes="panel")
            with Horizontal(id="plots"):
                yield PlotextPlot(id="plot-force")
                yield PlotextPlot(id="plot-finf")
            yield Static(id="report-text", classes="report-text")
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
        infos = [i for i in recent_sessions(self.settings.sessions_dir, limit=500) if i.protocol == "fatigue"]
        for info in sorted(infos, key=lambda i: i.name):
            t = "-" if info.t_set_c is None else f"{info.t_set_c:g} degC"
            sl.add_option((f"{info.name}  ({info.controller}, {t}, {info.cycles} cycles, {info.status})", str(info.path),
                           info.status != "running"))
        self.query_one("#plots").display = False
        status = self.query_one("#report-status", Static)
        if not infos:
            status.update("No fatigue sessions in the sessions folder yet: run a fatigue trial first (home: f).")
        else:
            status.update(f"{len(infos)} fatigue sessions found. Press [b]ctrl+r[/b] to analyse the ticked ones.")

    def on_button_pressed(self, event: Button.Pressed) -> None:
        {"analyse": self.action_analyse, "export": self.action_export}[event.button.id]()

    # --- analysis in a worker thread (fits can take a moment) ------------------------------------------
    def action_analyse(self) -> None:
        paths = list(self.query_one("#session-list", SelectionList).selected)
        if not paths:
            self.query_one("#report-status", Static).update("[red]Tick at least one session (space), then ctrl+r.[/red]")
            return
        self.query_one("#report-status", Static).update(f"Analysing {len(paths)} sessions...")
        self.analyse_in_thread(paths)

    @work(thread=True, exclusive=True, group="report", exit_on_error=False)
    def analyse_in_thread(self, paths: list[str]) -> None:
        trials, skipped, _others = load_trials(paths)
        report = analyse(trials)
        self.post_message(ReportReady(report, render_text(report), skipped))

    def on_report_ready(self, message: ReportReady) -> None:
        self.show_report(message.report, message.text, message.skipped)

    def show_report(self, report, text: str, skipped=()) -> None:
        self.report = report
        ml = report.max_life
        rec = (f"[b][green]Recommended maximum-life temperature: {ml.recommended_c:g} degC[/green][/b] (from "
               f"{ml.recommended_from})" if ml.recommended_c is not None
               else "[b]No maximum-life temperature can be recommended yet.[/b]")
        self.query_one("#recommend", Static).update(f"{rec}\n{ml.message}")
        note = "".join(f"\nskipped {Path(s.path).name}: {s.why}" for s in skipped)
        self.query_one("#report-status", Static).update(
            f"{len(report.trials)} trials analysed. Press [b]ctrl+e[/b] to export report.md, report.json and figures.{note}")
        self.query_one("#report-text", Static).update(text)
        self.query_one("#plots").display = True
        self.draw_plots(report)

    def draw_plots(self, report) -> None:
        pf = self.query_one("#plot-force", PlotextPlot)
        plt = pf.plt
        plt.clear_figure()
        for ta in report.trials:
            r, f = ta.record, ta.fit
            v = np.asarray(r.cycles, float)
            y = np.asarray(r.f_max_n, float)
            ok = np.isfinite(v) & np.isfinite(y)
            label = f"{r.controller} {r.t_set_c:g}C"
            if ok.any():
                plt.scatter(v[ok].tolist(), y[ok].tolist(), label=label, marker="dot")
            if f.ok and ok.any():
                vv = np.linspace(v[ok].min(), v[ok].max(), 60)
                plt.plot(vv.tolist(), f.predict(vv).tolist(), marker="braille")
        plt.title("Max force per cycle, with fits")
        plt.xlabel("cycle")
        plt.ylabel("N")
        pf.refresh()
        pi = self.query_one("#plot-finf", PlotextPlot)
        plt = pi.plt
        plt.clear_figure()
        any_point = False
        for gen in sorted({ta.record.controller for ta in report.trials}):
            good = sorted((ta for ta in report.trials if ta.record.controller == gen and ta.fit.ok),
                          key=lambda ta: ta.record.t_set_c)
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
            self.query_one("#report-status", Static).update("[red]Analyse first (ctrl+r), then export.[/red]")
            return
        out = Path(self.query_one("#out-dir", Input).value.strip() or self.settings.reports_dir)
        self.query_one("#report-status", Static).update(f"Exporting to {out}...")
        self.export_in_thread(self.report, out)

    @work(thread=True, exclusive=True, group="export", exit_on_error=False)
    def export_in_thread(self, report, out: Path) -> None:
        try:
            paths = write_report(report, out)
            js = out / "report.json"
            js.write_text(json.dumps(to_json(report), indent=2, allow_nan=False) + "\n")
            self.post_message(ExportDone(paths + [js]))
        except OSError as exc:
            self.post_message(ExportDone(None, f"cannot write the report to {out}: {exc.strerror or exc}; choose another folder"))

    def on_export_done(self, message: ExportDone) -> None:
        status = self.query_one("#report-status", Static)
        if message.paths is None:
            status.update(f"[red]{message.error}[/red]")
        else:
            status.update("[green]Exported:[/green] " + ", ".join(str(p) for p in message.paths))
