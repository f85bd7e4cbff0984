"""What a run reports: one period (``StepRecord``), one cycle (``CycleSummary``), the whole run (``RunResult``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..core.status import RunStatus


@dataclass(frozen=True, slots=True)
class StepRecord:
    """What one period did; handed to listeners (the TUI's live view) and the session writer."""

    t_s: float
    temps_c: tuple[float, ...]
    force_n: float
    u_hat: float
    u: float
    limited: bool
    cycle: int
    phase: int
    lateness_s: float
    channel_status: tuple[int, ...]
    status: int
    seq: int


@dataclass(frozen=True)
class CycleSummary:
    cycle: int
    t_start_s: float
    t_end_s: float
    max_temp_c: float
    f_max_n: float
    t_f_max_s: float
    window_start_s: float
    window_end_s: float
    n_samples: int
    limited_fraction: float
    model_rmse_c: float = math.nan  # one-step error of the thermal model over the cycle (model-drift watchdog)
    model_max_err_c: float = math.nan
    hold_max_c: float = math.nan  # the highest reading of the hold (C1's HOLD, C2's heating); NaN without a T_SET
    hold_below_set: bool = False  # the hold never came within LoopConfig.hold_reach_c of T_SET
    heating_gain: float = math.nan  # the share of the model's heating the readings showed (1 as modelled)


@dataclass
class RunResult:
    status: RunStatus
    reason: str
    cycles_completed: int
    samples: int
    max_temp_c: float
    cycles: list[CycleSummary] = field(default_factory=list)
    events: list[tuple[float, str, str]] = field(default_factory=list)
    duration_s: float = 0.0
    lateness_s: list[float] = field(default_factory=list)
    room_c: float | None = None  # the room measured before the run (control/room.py), set by the run's set-up
    t_cool_target_c: float | None = None  # C1's effective cool-down target: max(t_cool_c, room + margin)
    holds_below_set: int = 0  # cycles whose hold never reached T_SET (CycleSummary.hold_below_set)
