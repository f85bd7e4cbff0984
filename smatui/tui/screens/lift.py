"""The 50 g validation lift: its set-up checklist, then a C1 run with the tracked tip's displacement."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.widgets import Footer, Header, Input, Label, Static

from ...control.listener import ForwardingListener
from ...procedures.lift import LiftListener, LiftOptions, LiftOutcome
from ...procedures.run_service import RunExtras, RunSession
from ..fields import hint, initial, read
from ..widgets.rig_bar import RigBar
from ..widgets.run_panel import RunPanel
from ..widgets.trace import Trace
from .checklist import MARK
from .run_base import RunScreen


class _LiftScreenListener(ForwardingListener, LiftListener):
    """The runner hears the run; the lift screen's buffer hears the tracked tip."""

    def __init__(self, runner, screen: LiftScreen) -> None:
        super().__init__(runner)
        self.screen = screen

    def on_displacement(self, point, cycle: int) -> None:
        self.screen.add_displacement([(point.t_s, point.d_mm, cycle)])


LIFT_STEPS = [
    "Limb laid on its side so the tip moves freely in the camera's view",
    "50 g mass fixed at the limb's tip",
    "Camera aimed at the limb, whole travel in view, focus and exposure set",
    "AprilTags on the limb visible (not glared, not covered)",
    "Generator C1 at T_SET 140 degC (set by this screen)",
    "50 cycles (set by this screen)",
]


class LiftScreen(RunScreen):
    """The 50 g validation lift: its set-up checklist, then a C1 run with a displacement view.

    The run is ``procedures.lift.run_lift``: the AprilTag tracker runs in its own process (the synthetic
    camera on the simulated rig, whose limb then moves freely against the 50 g load) and feeds
    ``add_displacement`` (thread-safe); until the first sample arrives the area says "waiting for tracker".
    """

    protocol = "lift"
    AUTO_FOCUS = None  # enter ticks the set-up steps
    LIFT_T_SET_C = 140.0
    BINDINGS = [Binding("enter", "tick", "Tick step")] + RunScreen.BINDINGS

    def __init__(self, bundle_id: str) -> None:
        super().__init__(bundle_id)
        self.ticked = [False] * len(LIFT_STEPS)
        self.displacement: deque[tuple] = deque(maxlen=2048)
        self.tracker_seen = False
        self.peaks: dict[int, float] = {}  # cycle -> largest tracked displacement so far (mm)
        self.lift_outcome: LiftOutcome | None = None

    def compose(self) -> ComposeResult:
        yield Header(show_clock=False)
        yield RigBar(id="rig-bar")
        with VerticalScroll(id="fatigue"):
            yield Static(
                f"[b]Validation lift for bundle {self.bundle_id}[/b]: 50 g at the tip, C1 at 140 degC, "
                f"{self.settings.lift_cycles} cycles, tip tracked with AprilTags.",
                classes="section",
            )
            with Vertical(id="setup"):
                yield Static(id="lift-steps", classes="panel")
                yield Static(
                    f"Fixed by the method: generator C1, T_SET {self.LIFT_T_SET_C:g} degC, "
                    f"{self.settings.lift_cycles} cycles.",
                    id="lift-fixed",
                    classes="hint",
                )
                with Horizontal(classes="field"):
                    yield Label("Channel", classes="field-label")
                    yield Input(initial("channel"), id="channel", placeholder=hint("channel"))
                yield Static(id="setup-error", classes="line")
                yield Static(id="bundle-line", classes="line")
                yield Static(id="estimate", classes="hint")
                yield Static(id="model-line", classes="line")
            yield RunPanel(
                Trace("Tip displacement", "mm", ".1f", id="tr-disp"),
                Static(
                    "waiting for tracker: the AprilTag tracker is starting (a few seconds)",
                    id="disp-status",
                    classes="line -warning",
                ),
                id="run",
            )
            yield from self.buttons()
        yield Footer()

    def form_values(self) -> tuple[str, float, int, int]:
        channel = int(read("channel", self.query_one("#channel", Input).value, "Channel"))
        return "C1", self.LIFT_T_SET_C, self.settings.lift_cycles, channel

    def on_mount(self) -> None:
        super().on_mount()
        self.query_one("#tr-disp").display = False
        self.draw_steps()

    def draw_steps(self) -> None:
        nxt = next((i for i, t in enumerate(self.ticked) if not t), None)
        lines = [
            (MARK["done"] if t else (MARK["current"] if i == nxt else MARK["pending"])) + f" {i + 1}. {s}"
            for i, (s, t) in enumerate(zip(LIFT_STEPS, self.ticked))
        ]
        lines.append(
            "Press [b]enter[/b] to tick the marked step."
            if nxt is not None
            else "Set-up complete. Press [b]ctrl+s[/b] to start the lift."
        )
        self.query_one("#lift-steps", Static).update("\n".join(lines))

    def check_action(self, action: str, parameters) -> bool | None:
        if action == "tick":
            return self.phase == "setup" and not all(self.ticked)
        return super().check_action(action, parameters)

    def on_input_submitted(self, event: Input.Submitted) -> None:
        self.action_tick()

    def action_tick(self) -> None:
        nxt = next((i for i, t in enumerate(self.ticked) if not t), None)
        if nxt is not None and self.phase == "setup":
            self.ticked[nxt] = True
            self.draw_steps()
            self.refresh_bindings()

    def action_start(self) -> None:
        if not all(self.ticked):
            self.set_line("#setup-error", "Cannot start: tick every set-up step first (enter).", "error")
            return
        super().action_start()

    def run_extras(self) -> RunExtras:
        return RunExtras(lift=LiftOptions(camera=self.settings.camera))

    def run_listener(self, runner):
        return _LiftScreenListener(runner, self)

    def run_procedure(self, runner, session: RunSession):
        result = super().run_procedure(runner, session)
        self.lift_outcome = session.outcome.lift if session.outcome is not None else None
        return result

    # --- the tracker's hook -------------------------------------------------------------------------
    def add_displacement(self, samples: Iterable[tuple]) -> None:
        """(t_s, displacement_mm[, cycle]) from the tip tracker. Safe from any thread (a bounded deque)."""
        self.displacement.extend(samples)

    def cycle_ended(self) -> None:
        self.show_peaks()

    def show_peaks(self) -> None:
        """No force plate in the lift: the side panel shows each cycle's peak tip displacement."""
        done = [c for c in sorted(self.peaks) if c in set(self.cycle_nums)]
        if not done:
            self.panel.set_side("[b]Peak tip displacement[/b]\nshown per cycle once a cycle with tracking has ended")
            return
        values = [self.peaks[c] for c in done]
        mean = sum(values) / len(values)
        sd = (sum((v - mean) ** 2 for v in values) / (len(values) - 1)) ** 0.5 if len(values) > 1 else 0.0
        last = "  ".join(f"{c}: {self.peaks[c]:.1f}" for c in done[-6:])
        self.panel.set_side(
            f"[b]Peak tip displacement[/b] over {len(values)} cycles\nmean [b]{mean:.1f} mm[/b], "
            f"sd {sd:.1f} mm\n[dim]last cycles (mm): {last}[/dim]"
        )

    def pull_live(self) -> None:
        super().pull_live()
        new = []
        while self.displacement:
            new.append(self.displacement.popleft())
        if new:
            if not self.tracker_seen:
                self.tracker_seen = True
                self.query_one("#tr-disp").display = True
                status = self.query_one("#disp-status", Static)
                status.update("tracker connected")
                status.set_class(False, "-warning")
            self.query_one("#tr-disp", Trace).push(item[1] for item in new)
            for item in new:
                if len(item) > 2 and item[2] >= 1 and math.isfinite(item[1]):
                    self.peaks[item[2]] = max(self.peaks.get(item[2], 0.0), item[1])
            self.show_peaks()  # tracking lags the loop a little: peaks keep growing after a cycle's end
