"""One typed settings object handed to the App: rig, folders, speed, the clock for displayed times.

Tests build it with a fake ``now``, animations off, the rig poll off and a rig factory of their own
(a SimulatedRig with injected faults), so snapshots see fixed data.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import cast

from ..core.clock import Clock
from ..core.limits import LIMITS
from ..procedures import bench
from ..procedures.checks import CheckParams
from ..rig.base import Rig


@dataclass
class TuiSettings:
    rig_kind: str = "sim"
    port: str | None = None
    sessions_dir: Path = Path("sessions")
    reports_dir: Path | None = None  # None: a "reports" folder beside the sessions folder
    speed: float | str | None = None  # simulated rig only: None or "max" = as fast as the CPU allows
    seed: int = cast(int, LIMITS["seed"].default)
    now: Callable[[], datetime] = datetime.now  # wall-clock time shown on screen and used in names
    animations: bool = True
    ui_hz: float = 8.0  # how often live views pull from the run's buffer
    rig_poll_hz: float = 2.0  # home screen's live rig reading; 0 = read once
    # The form's defaults are the command line's (core.limits).
    calibration_minutes: float = cast(float, LIMITS["minutes"].default)
    default_cycles: int = cast(int, LIMITS["cycles"].default)
    default_t_set_c: float = cast(float, LIMITS["t_set_c"].default)
    check_params: CheckParams = field(default_factory=CheckParams)
    lift_cycles: int = cast(int, LIMITS["lift_cycles"].default)  # the paper's validation ran 50 cycles
    camera: str | None = None  # validation lift: device index or video file; None = synthetic camera (simulated rig)
    offer_resume: bool = True  # at start-up, offer to resume runs whose session reads 'running' (a crash, a kill)
    confirm_heating: bool = True  # a summary of what will heat is confirmed before every run (tests may skip it)
    rig_factory: Callable[[Clock], Rig] | None = None  # tests: a rig with faults or swapped wires
    clock_factory: Callable[[], Clock] | None = None

    def __post_init__(self) -> None:
        self.sessions_dir = Path(self.sessions_dir)
        # Beside the sessions, not wherever the program was started; absolute, so the screen shows where.
        self.reports_dir = (
            Path(self.reports_dir) if self.reports_dir is not None else self.sessions_dir.absolute().parent / "reports"
        ).absolute()

    def make_clock(self) -> Clock:
        if self.clock_factory is not None:
            return self.clock_factory()
        return bench.make_clock(self.rig_kind, self.speed)

    def open_rig(self, clock: Clock) -> Rig:
        if self.rig_factory is not None:
            return self.rig_factory(clock)
        return bench.open_rig(self.rig_kind, clock, seed=self.seed, port=self.port)

    @property
    def speed_text(self) -> str:
        if self.rig_kind != "sim":
            return "real time"
        if self.speed in (None, "max"):
            return "full speed (simulated time)"
        return f"{float(self.speed):g}x real time"
