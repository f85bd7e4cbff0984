"""Fitting every screen into a small terminal (80x24 must work): compact fields, no palette hint.

The app's breakpoints put ``-short``/``-narrow`` classes on the screen (smatui.tcss uses them for the
rest: no button row, shorter traces); here the widgets that have their own compact form get it.
"""

from __future__ import annotations

from textual.widgets import Footer, Input, Select

SHORT_ROWS = 32  # below this many rows the bordered (3-line) fields do not fit with the rest
NARROW_COLS = 100  # below this many columns the footer drops the command-palette hint

VERTICAL_BREAKPOINTS = [(0, "-short"), (SHORT_ROWS, "-tall")]
HORIZONTAL_BREAKPOINTS = [(0, "-narrow"), (NARROW_COLS, "-wide")]


def fit_to_terminal(screen) -> None:
    width, height = screen.app.size
    short, narrow = height < SHORT_ROWS, width < NARROW_COLS
    for field in screen.query(Input):
        field.compact = short
    for field in screen.query(Select):
        field.compact = short
    for footer in screen.query(Footer):
        footer.show_command_palette = not narrow
