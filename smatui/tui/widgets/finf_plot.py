"""F_inf against T_SET, one marker per settled trial and generator, drawn with characters.

``plot_lines`` is a pure function (points in, lines of text out), so what the campaign screen draws can be
tested without a terminal; ``FinfPlot`` draws it at the widget's size and again on every resize. The x axis
spans the campaign's whole temperature range from the start, so each trial lands where it will stay and
the curve grows as trials finish.
"""

from __future__ import annotations

import math

from rich.text import Text
from textual.widgets import Static

MARKERS = {"C1": "o", "C2": "x"}
BOTH = "*"  # two generators in one cell
SPREAD = ":"  # the 95 % interval above and below a marker
Y_LABEL_W = 7  # " 1.600 " then the axis


def _marker(gen: str) -> str:
    return MARKERS.get(gen, gen[:1].lower() or "?")


def plot_lines(
    points: dict,
    t_lo: float,
    t_hi: float,
    width: int,
    height: int,
    recommended_c: float | None = None,
) -> list[str]:
    """``points``: generator -> [(T_SET, F_inf, half-width)]. ``width`` x ``height`` characters in all."""
    width, height = max(int(width), Y_LABEL_W + 12), max(int(height), 5)
    plot_w, plot_h = width - Y_LABEL_W - 1, height - 3  # legend row, axis row, labels row
    finite = [
        (g, t, f, hw if hw is not None and math.isfinite(hw) else 0.0)
        for g, pts in points.items()
        for t, f, hw in pts
        if math.isfinite(t) and math.isfinite(f)
    ]
    if t_hi <= t_lo:
        t_lo, t_hi = t_lo - 10.0, t_lo + 10.0
    gens = "  ".join(f"{_marker(g)} {g}" for g in sorted(points) or MARKERS)
    rec = "  ^ recommended" if recommended_c is not None else ""
    legends = [f"F_inf (N)  {gens}  {SPREAD} 95 % interval{rec}", f"F_inf (N)  {gens}  {SPREAD} 95 %{rec}"]
    legend = next((t for t in legends if len(t) <= width), legends[-1])
    if finite:
        f_lo = min(f - hw for _, _, f, hw in finite)
        f_hi = max(f + hw for _, _, f, hw in finite)
    else:
        f_lo, f_hi = 0.0, 1.0
    pad = max((f_hi - f_lo) * 0.1, 0.02)
    f_lo, f_hi = f_lo - pad, f_hi + pad
    grid = [[" "] * plot_w for _ in range(plot_h)]

    def col(t: float) -> int:
        return min(plot_w - 1, max(0, round((t - t_lo) / (t_hi - t_lo) * (plot_w - 1))))

    def row(f: float) -> int:
        return min(plot_h - 1, max(0, round((f_hi - f) / (f_hi - f_lo) * (plot_h - 1))))

    for _, t, f, hw in finite:  # intervals first, so markers stay on top
        c = col(t)
        for r in range(row(f + hw), row(f - hw) + 1):
            if grid[r][c] == " ":
                grid[r][c] = SPREAD
    for g, t, f, _ in finite:
        c, r = col(t), row(f)
        m = _marker(g)
        grid[r][c] = m if grid[r][c] in (" ", SPREAD, m) else BOTH
    if not finite:
        note = "no settled trial yet"[:plot_w]
        r = plot_h // 2
        start = max(0, (plot_w - len(note)) // 2)
        grid[r][start : start + len(note)] = list(note)
    lines = [legend[:width]]
    for r in range(plot_h):
        label = f"{f_hi - (f_hi - f_lo) * r / max(plot_h - 1, 1):6.3f} " if r in (0, plot_h - 1) and finite else ""
        lines.append(f"{label:>{Y_LABEL_W}}|" + "".join(grid[r]))
    axis = ["-"] * plot_w
    if recommended_c is not None and math.isfinite(recommended_c):
        axis[col(recommended_c)] = "^"
    lines.append(" " * Y_LABEL_W + "+" + "".join(axis))
    labels = [" "] * (plot_w + 1)
    for t in (t_lo, (t_lo + t_hi) / 2.0, t_hi):
        s = f"{t:g}"
        start = min(max(0, col(t) + 1 - len(s) // 2), plot_w + 1 - len(s))
        labels[start : start + len(s)] = list(s)
    lines.append(f"{'degC':>{Y_LABEL_W - 1}} " + "".join(labels).rstrip())
    return lines


class FinfPlot(Static):
    """The campaign's long-life curve so far; ``show`` hands it new points, a resize redraws it."""

    DEFAULT_CSS = "FinfPlot { height: 12; width: 1fr; margin: 0 1; }"

    def __init__(self, **kwargs) -> None:
        super().__init__(markup=False, **kwargs)
        self.points: dict = {}
        self.t_range = (100.0, 240.0)
        self.recommended_c: float | None = None

    def show(self, points: dict, t_range: tuple[float, float], recommended_c: float | None = None) -> None:
        self.points, self.t_range, self.recommended_c = dict(points), t_range, recommended_c
        self.redraw()

    def redraw(self) -> None:
        w, h = self.content_size
        if w <= 0 or h <= 0:
            w, h = 60, 12  # not laid out yet: the next resize draws it at its real size
        self.update(Text("\n".join(plot_lines(self.points, *self.t_range, w, h, self.recommended_c))))

    def on_resize(self, event) -> None:
        self.redraw()
