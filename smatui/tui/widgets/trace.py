"""A live trace: label with the latest value, then a block-character sparkline over a bounded history.

Unlike Textual's Sparkline it can draw a reference line (T_SET) and keeps its own bounded history
(``deque(maxlen)``), so a 3-hour run costs the same memory as a 3-minute one.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable

from rich.text import Text
from textual.widget import Widget

BLOCKS = " ▁▂▃▄▅▆▇█"


class Trace(Widget):
    # Colours come from the theme through component classes, not from colour names in the code.
    COMPONENT_CLASSES = {"trace--ref", "trace--line"}
    DEFAULT_CSS = """
    Trace { height: 4; }
    Trace > .trace--ref { color: $warning; }
    Trace > .trace--line { color: $accent; }
    """

    def __init__(
        self,
        label: str,
        unit: str,
        fmt: str = ".1f",
        *,
        maxlen: int = 300,
        ref: float | None = None,
        ref_label: str = "",
        lo: float | None = None,
        hi: float | None = None,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        self.label, self.unit, self.fmt = label, unit, fmt
        self.values: deque[float] = deque(maxlen=maxlen)
        self.ref, self.ref_label = ref, ref_label
        self.lo, self.hi = lo, hi

    def push(self, values: Iterable[float]) -> None:
        self.values.extend(v for v in values if math.isfinite(v))
        self.refresh()

    def clear(self) -> None:
        self.values.clear()
        self.refresh()

    def set_ref(self, ref: float | None, label: str = "") -> None:
        self.ref, self.ref_label = ref, label or self.ref_label
        self.refresh()

    def _columns(self, width: int) -> list[float]:
        vals = list(self.values)
        if len(vals) <= width:
            return vals
        # Keep each bucket's maximum so short force peaks stay visible.
        step = len(vals) / width
        return [max(vals[int(i * step) : max(int((i + 1) * step), int(i * step) + 1)]) for i in range(width)]

    def render(self) -> Text:
        width = max(self.size.width, 1)
        rows = max(self.size.height - 1, 1)
        ref_style = self.get_component_rich_style("trace--ref", partial=True)
        line_style = self.get_component_rich_style("trace--line", partial=True)
        head = Text()
        head.append(f"{self.label} ", style="bold")
        if self.values:
            head.append(f"{format(self.values[-1], self.fmt)} {self.unit}")
        else:
            head.append("waiting for data", style="dim")
        if self.ref is not None:
            head.append(f"   {self.ref_label or 'ref'} {format(self.ref, self.fmt)} {self.unit}", style=ref_style)
        cols = self._columns(width)
        if cols:
            lo = min(cols) if self.lo is None else self.lo
            hi = max(cols) if self.hi is None else self.hi
            if self.ref is not None:
                lo, hi = min(lo, self.ref), max(hi, self.ref * 1.02 if self.ref > 0 else self.ref + 1)
            head.append(f"   range {format(min(cols), self.fmt)}..{format(max(cols), self.fmt)}", style="dim")
        else:
            lo, hi = 0.0, 1.0
        span = hi - lo if hi > lo else 1.0
        levels = [(v - lo) / span * rows * 8 for v in cols]
        ref_row = None
        if self.ref is not None:
            ref_row = min(rows - 1, max(0, int((self.ref - lo) / span * rows)))
        out = Text()
        out.append_text(head)
        for r in range(rows - 1, -1, -1):
            out.append("\n")
            line = []
            for lvl in levels:
                fill = int(min(8, max(0, lvl - r * 8)))
                line.append(BLOCKS[fill])
            line += [" "] * (width - len(line))
            if ref_row == r:
                for ch in line:
                    if ch == " ":
                        out.append("┈", style=ref_style)
                    else:
                        out.append(ch, style="bold")
            else:
                out.append("".join(line), style=line_style)
        return out
