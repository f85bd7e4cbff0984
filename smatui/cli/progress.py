"""Progress of a headless run on stderr: one line per cycle, or a bar redrawn in place on a terminal.

stdout stays for the result (``--json`` is unchanged); ``--quiet`` leaves stderr silent. Time left
comes from the cycles already run (procedures.progress), with the wall-clock time left when the
simulated rig runs faster than real time.
"""

from __future__ import annotations

import math
import shutil
import sys
from typing import TextIO

from ..procedures.progress import RunProgress
from .common import LoopHolder

BAR_WIDTH = 24


def fmt_duration(seconds: float) -> str:
    if seconds != seconds:
        return "-"
    seconds = max(0, int(round(seconds)))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class ProgressPrinter(LoopHolder):
    """The run's listener: keeps the loop (signals stop it) and reports each cycle on ``stream``."""

    def __init__(
        self,
        cycles_total: int,
        planned_cycle_s: float,
        *,
        simulated: bool = False,
        stream: TextIO | None = None,
        bar: bool | None = None,
    ) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.bar = self.stream.isatty() if bar is None else bar
        self.progress = RunProgress(cycles_total, planned_cycle_s)
        self.simulated = simulated
        self._drawn = False

    def on_loop(self, loop) -> None:
        super().on_loop(loop)
        self.progress.observe(0.0)

    def on_cycle(self, summary) -> None:
        p = self.progress
        p.cycle_done(summary.t_start_s, summary.t_end_s)
        p.observe(summary.t_end_s)
        f_max = f"{summary.f_max_n:.3f} N" if math.isfinite(summary.f_max_n) else "-"
        left = p.time_left_s(summary.t_end_s)
        when = f"time left {fmt_duration(left)}"
        wall = p.wall_left_s(summary.t_end_s)
        if self.simulated and math.isfinite(wall):
            when += f" (wall clock {fmt_duration(wall)})"
        text = f"cycle {summary.cycle}/{p.cycles_total}  F_max {f_max}  peak {summary.max_temp_c:.1f} degC  {when}"
        if self.bar:
            done = p.cycles_done / p.cycles_total if p.cycles_total else 1.0
            filled = int(round(BAR_WIDTH * min(done, 1.0)))
            line = f"[{'#' * filled}{'-' * (BAR_WIDTH - filled)}] {text}"
            width = shutil.get_terminal_size((120, 24)).columns - 1
            self.stream.write("\r" + line[:width].ljust(width))
            self._drawn = True
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def on_finish(self) -> None:
        if self._drawn:  # leave the bar's last state on its own line
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False
