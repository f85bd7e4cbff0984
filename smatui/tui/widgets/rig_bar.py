"""One line of live rig readings (temperatures, force, heaters on/off) for every step screen.

While no procedure holds the rig it reads the rig itself at the settings' poll rate (and lets an idle
simulated clock move on, so a wire seen cooling keeps cooling). While a procedure runs, the screen
hands it the run's latest control step instead, so the line never freezes on an old value.
The heater state is the measured one too: reading the rig itself (nobody commands heat then) it watches every
wire (tui/alarm.py's MeasuredHeat), and a wire that warms by itself reads "wire 2 heating with duty 0".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from textual.reactive import reactive
from textual.widgets import Static

from ...control.records import StepRecord
from ...procedures import bench
from ...rig.base import RigError
from ...rig.capabilities import applied_duties
from ..alarm import MeasuredHeat

if TYPE_CHECKING:
    from textual import getters

    from ..app import SmaApp


@dataclass(frozen=True)
class RigReading:
    temps_c: tuple[float, ...]
    force_n: float
    heating: bool
    source: str  # "rig" (read now) or "run" (the running procedure's latest step)
    uncommanded: tuple[int, ...] = ()  # wires (0-based) heating with duty 0, as measured


def advance_idle_clock(clock, poll_hz: float) -> None:
    """Simulated time follows the screen while nobody drives it. ``poll_hz`` 0 means a single reading
    (tests): time stays where it is."""
    if poll_hz > 0:
        bench.advance_idle(clock, 1.0 / poll_hz)


class RigBar(Static):
    DEFAULT_CSS = """
    RigBar { height: 1; margin: 0 1; color: $text-muted; }
    RigBar.-heating { color: $warning; text-style: bold; }
    RigBar.-error { color: $error; }
    """

    reading: reactive[RigReading | None] = reactive(None)
    error: reactive[str] = reactive("")

    if TYPE_CHECKING:
        app = getters.app(SmaApp)

    def __init__(self, **kwargs) -> None:
        super().__init__(markup=False, **kwargs)  # an error text may hold brackets
        self.measured = MeasuredHeat()

    def on_mount(self) -> None:
        self.poll()
        hz = self.app.settings.rig_poll_hz
        if hz > 0:
            self.set_interval(1.0 / hz, self.poll)

    def poll(self) -> None:
        app = self.app
        if not app.rig_lock.acquire(blocking=False):
            self.measured.reset()  # someone else drives the rig: its duties are not 0
            return  # a procedure holds the rig: its screen calls show_step
        try:
            advance_idle_clock(app.clock, app.settings.rig_poll_hz)
            s = app.rig.read_sample()
            duties = applied_duties(app.rig)
            heating = duties is not None and any(duties)
            self.error = ""
            uncommanded = tuple(self.measured.observe(app, app.clock.now(), s))
            self.reading = RigReading(tuple(s.temps_c), s.force_n, heating, "rig", uncommanded)
        except RigError as exc:
            self.error = str(exc)
        finally:
            app.rig_lock.release()

    def show_step(self, record) -> None:
        """The running procedure's latest step: a control step (with its duty u) or a bare rig sample."""
        self.measured.reset()
        if isinstance(record, StepRecord):
            heating = record.u > 0
        else:  # a check's rig sample carries no duty
            duties = applied_duties(self.app.rig)
            heating = duties is not None and any(duties)
        self.error = ""
        self.reading = RigReading(tuple(record.temps_c), record.force_n, heating, "run")

    def watch_reading(self, reading: RigReading | None) -> None:
        self._draw()

    def watch_error(self, error: str) -> None:
        self._draw()

    def _draw(self) -> None:
        r = self.reading
        self.set_class(bool(self.error) or (r is not None and bool(r.uncommanded)), "-error")
        self.set_class(r is not None and r.heating and not self.error, "-heating")
        if self.error:
            self.update(f"rig: not answering ({self.error})")
            return
        if r is None:
            self.update("rig: -")
            return
        temps = "  ".join(f"ch{i} {t:5.1f}" if math.isfinite(t) else f"ch{i} fault" for i, t in enumerate(r.temps_c))
        if r.uncommanded:  # measured next to commanded: every duty is 0 here
            wires = ", ".join(str(i + 1) for i in r.uncommanded)
            self.update(f"rig: {temps} degC   wire {wires} heating with duty 0 (commanded: heaters off)")
            return
        self.update(f"rig: {temps} degC   force {r.force_n:+.3f} N   {'HEATING' if r.heating else 'heaters off'}")
