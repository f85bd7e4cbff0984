"""The uncommanded-heat alarm of the TUI: a banner on every screen, dialogs included, until the operator has
acknowledged it (one key, F3) and every wire reads near the room again.

The alarm is raised by a run that ends as ``uncommanded_heat`` (the loop's rule), by the board's latch seen in a
reading, and by the live readings' own watch (``MeasuredHeat``: a wire heating while nobody commands heat). The
banner is a docked line mounted on the active screen (not a dialog: nothing waits on it, nothing hides it); the
acknowledgement releases the board's latches, through ``clear_faults(release_temperature_latches=True)``, only
once every wire is cool. Without an alarm nothing is mounted, so the screens look as they always did.
"""

from __future__ import annotations

from textual.widgets import Static

from ..control.heat_alarm import ALARM, NEAR_ROOM_C, hot_wires, release_latches, room_of
from ..control.heat_watch import UncommandedHeatWatch
from ..rig.base import ChannelStatus

ACK_KEY = "f3"
_UNCOMMANDED = int(ChannelStatus.UNCOMMANDED_HEAT)


class HeatAlarm:
    """The app's one alarm: what happened, which wires are hot, and whether the operator has acknowledged it."""

    def __init__(self) -> None:
        self.message: str | None = None
        self.acknowledged = False
        self.hot: list[int] = []
        self.temps: tuple[float, ...] = ()
        self.observed = False  # a reading came after the alarm (the wires' state is known)
        self.release_problem = ""

    @property
    def active(self) -> bool:
        return self.message is not None

    def raise_alarm(self, message: str) -> None:
        if self.message is None:
            self.message, self.acknowledged, self.observed, self.release_problem = message, False, False, ""

    def observe(self, temps: tuple[float, ...]) -> None:
        if self.active:
            self.temps, self.hot, self.observed = temps, hot_wires(temps, room_of(temps)), True

    def acknowledge(self) -> None:
        if self.active:
            self.acknowledged = True

    @property
    def cool(self) -> bool:
        return self.observed and not self.hot

    def try_release(self, rig) -> bool:
        """Acknowledged and cool: release the board's latches; True when the alarm is over."""
        if not (self.active and self.acknowledged and self.cool):
            return False
        problem = release_latches(rig)
        if problem is not None and not problem.startswith("this rig keeps no latches"):
            self.release_problem = problem
            return False
        self.__init__()  # type: ignore[misc]
        return True

    def text(self) -> str:
        hot = ", ".join(f"wire {i + 1} at {self.temps[i]:.0f} degC" for i in self.hot)
        state = f"still hot: {hot}" if self.hot else ("wires near the room" if self.observed else "wires not read yet")
        if self.acknowledged:
            ack = "acknowledged: the latches are released once every wire is cool"
        else:
            ack = f"{ACK_KEY.upper()}: acknowledge (releases the latches once cool)"
        tail = f"  {self.release_problem}" if self.release_problem else ""
        return f"{ALARM}\n{self.message}\n{state} (within {NEAR_ROOM_C:g} degC of the room: cool); {ack}{tail}"


class AlarmBanner(Static):
    DEFAULT_CSS = """
    AlarmBanner { dock: top; height: auto; max-height: 6; background: $error; color: $text; text-style: bold;
                  padding: 0 1; }
    """

    def __init__(self, content: str = "", **kwargs) -> None:
        super().__init__(content, markup=False, **kwargs)


class MeasuredHeat:
    """The heater state as measured, for a live reading taken while nobody commands heat (every duty 0)."""

    #: A longer gap between two readings: something else may have driven the rig meanwhile (a procedure).
    MAX_GAP_S = 1.5

    def __init__(self) -> None:
        self._watch: UncommandedHeatWatch | None = None
        self._last_t = 0.0

    def reset(self) -> None:
        """Someone else drove the rig meanwhile (a procedure): watch afresh, after the settle time."""
        self._watch = None

    def observe(self, app, t_s: float, sample) -> list[int]:
        """The wires (0-based) heating with duty 0; raises the app's alarm on a fault or the board's latch."""
        temps = tuple(sample.temps_c)
        n = len(temps)
        if self._watch is None or not 0.0 <= t_s - self._last_t <= self.MAX_GAP_S:
            self._watch = UncommandedHeatWatch(n, t_s)
        self._last_t = t_s
        fault = self._watch.update(t_s, [0.0] * n, temps)
        alarm = getattr(app, "heat_alarm", None)
        if alarm is None:
            return []
        latched = [i for i, bits in enumerate(sample.channel_status) if bits & _UNCOMMANDED]
        if fault is not None:
            app.raise_heat_alarm(fault.text)
        elif latched:
            app.raise_heat_alarm(f"the board latched uncommanded heat on wire {latched[0] + 1}")
        alarm.observe(temps)
        heating = self._watch.heating_with_duty_0()
        return sorted({*latched, *(i for i, h in enumerate(heating) if h)})


def events_of(result) -> list:
    """A procedure's result's events (a RunResult, or an outcome holding one), [] when it has none."""
    for candidate in (result, getattr(result, "result", None)):
        events = getattr(candidate, "events", None)
        if isinstance(events, list):
            return events
    return []
