"""Calibration run: random PWM on one wire (no supervisor yet, a conservative limit instead), then the fit."""

from __future__ import annotations

import math
import statistics
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .. import __version__
from ..control.calibration import CalibrationError, CalibrationResult, calibrate, room_reading
from ..control.generators import RandomPWMGenerator, RandomPWMParams
from ..control.listener import RunListener
from ..control.loop import ControlLoop, LoopConfig
from ..core.clock import Clock
from ..core.limits import FIRMWARE_CUTOFF_C
from ..core.status import RunStatus
from ..rig.base import Rig, RigError
from ..store.annotate import add_session_attrs
from ..store.session import SessionWriter, read_session


def run_calibration(
    rig: Rig,
    clock: Clock,
    session_path: Path,
    *,
    channel: int = 0,
    params: RandomPWMParams = RandomPWMParams(),
    seed: int = 0,
    bundle: str = "unregistered",
    method: str = "output_error",
    listener: RunListener | None = None,
    room_temp_c: float | None = None,
    extra_metadata: dict | None = None,
) -> tuple[CalibrationResult | None, str, Path]:
    """Record a random-PWM run into a session and fit the model on it.

    Returns (result or None when the run did not finish, run status, session path). The fit, with its
    plausibility checks and whether it was accepted, is also stored in the session's ``calibration`` attribute;
    storing it with the bundle is the caller's decision, and only an accepted fit (``result.accepted``) may be.
    ``params.temp_limit_c`` is the ceiling the run holds the wire under.
    """
    generator = RandomPWMGenerator(params, seed=seed)
    info = rig.info
    if not 0 <= channel < info.n_channels:  # before the session exists: a refused run leaves no file
        raise RigError(f"channel {channel} does not exist: this rig has channels 0-{info.n_channels - 1}")
    meta = {
        "protocol": "calibration",
        "controller": "RANDOM",
        "t_set_c": None,
        "channel": channel,
        "seed": seed,
        "bundle_id": bundle,
        "bundle": {"id": bundle},
        "generator": generator.to_dict(),
        "rig": {
            "backend": info.backend,
            "port": info.port,
            "firmware_version": info.firmware_version,
            "n_channels": info.n_channels,
            "details": info.details,
        },
        "firmware_version": info.firmware_version,
        "smatui_version": __version__,
        **(extra_metadata or {}),
    }
    writer = SessionWriter(session_path, n_channels=info.n_channels, metadata=meta)
    try:
        # The conservative limit lives in the generator; the loop's own guard sits above it, never above the firmware's.
        hard_limit_c = min(params.temp_limit_c + 25.0, FIRMWARE_CUTOFF_C)
        loop = ControlLoop(
            rig,
            clock,
            generator,
            None,
            LoopConfig(channel=channel, t_set_c=None, hard_limit_c=hard_limit_c, force_required=False),
            writer=writer,
            listener=listener,
        )
    except BaseException:  # e.g. Ctrl+C before the loop started: the file must not stay 'running'
        rig.all_off()
        writer.close("aborted")
        raise
    result = loop.run()
    if result.status != RunStatus.COMPLETED:
        return None, result.status, session_path
    fit = fit_session(session_path, method=method, room_temp_c=room_temp_c)
    add_session_attrs(session_path, {"calibration": fit.to_json()})
    return fit, result.status, session_path


ROOM_MIN_C, ROOM_MAX_C = 10.0, 40.0  # other channels outside this are no measure of the room
NEAR_ROOM_C = 3.0  # a calibration starts with its wire at most this far above the room
COOL_TIMEOUT_S = 900.0
PERIOD_S = 0.2


@dataclass(frozen=True)
class CoolState:
    """One reading while waiting: the wire, the room (the other channels' median) and whether it is there."""

    t_s: float
    temp_c: float
    room_c: float | None
    ready: bool


def room_temperature_c(temps_c, channel: int) -> float | None:
    """The median of the other channels' readings that are room temperatures (None when there is none)."""
    others = [t for i, t in enumerate(temps_c) if i != channel and math.isfinite(t) and ROOM_MIN_C <= t <= ROOM_MAX_C]
    return statistics.median(others) if others else None


def wait_for_room_temperature(
    rig: Rig,
    clock: Clock,
    channel: int,
    *,
    within_c: float = NEAR_ROOM_C,
    timeout_s: float = COOL_TIMEOUT_S,
    on_state=None,
    on_sample=None,
    stop=None,
) -> CoolState:
    """Heaters off until ``channel`` reads within ``within_c`` of the room (or ROOM_MAX_C without other
    channels to compare with). Returns the last state: ``ready`` False after ``timeout_s`` or a stop."""
    rig.all_off()
    t0 = clock.now()
    k = 0
    while True:
        s = rig.read_sample()
        if on_sample is not None:
            on_sample(s)
        temp = s.temps_c[channel]
        room = room_temperature_c(s.temps_c, channel)
        target = (room + within_c) if room is not None else ROOM_MAX_C
        state = CoolState(clock.now() - t0, temp, room, math.isfinite(temp) and temp <= target)
        if on_state is not None:
            on_state(state)
        if state.ready or state.t_s >= timeout_s or (stop is not None and stop()):
            return state
        k += 1
        clock.sleep_until(t0 + k * PERIOD_S)


@dataclass(frozen=True)
class LimitSummary:
    """How a calibration run kept to its temperature limit, from the recorded samples."""

    limit_c: float
    peak_c: float
    above_fraction: float  # share of the samples above the limit

    @property
    def text(self) -> str:
        if self.above_fraction == 0:
            return f"peak {self.peak_c:.1f} degC, below the {self.limit_c:g} degC limit"
        return (
            f"peak {self.peak_c:.1f} degC: heating stops at {self.limit_c:g} degC but the wire ran on past it "
            f"({100 * self.above_fraction:.0f} % of the samples above)"
        )


def limit_summary(path: Path, limit_c: float) -> LimitSummary:
    session = read_session(path)
    temp = session.samples["temp_c"][:, int(session.meta("channel", 0))].astype(float)
    temp = temp[np.isfinite(temp)]
    if not temp.size:
        return LimitSummary(limit_c, math.nan, 0.0)
    return LimitSummary(limit_c, float(temp.max()), float(np.mean(temp > limit_c)))


def fit_session(path: Path, method: str = "output_error", room_temp_c: float | None = None) -> CalibrationResult:
    session = read_session(path)
    channel = int(session.meta("channel", 0))
    s = session.samples
    if len(s) < 2:
        raise CalibrationError(f"{path} holds no samples to calibrate from")
    temp = s["temp_c"][:, channel].astype(float)
    duty = s["u"].astype(float)
    dt = float(np.median(np.diff(s["t_s"])))
    if room_temp_c is None:
        room_temp_c = room_from_session(s["temp_c"], channel, temp, duty, dt)
    return calibrate(temp, duty, dt_s=round(dt, 4), method=method, room_temp_c=room_temp_c)


def room_from_session(temps_c: np.ndarray, channel: int, temp: np.ndarray, duty: np.ndarray, dt_s: float) -> float:
    """The room as the rig saw it at the start: the driven wire before it heated, or the idle channels if cooler.

    A wire that was heated just before (a check, a previous run) starts warm; the bundle's other thermocouples,
    not driven, read the room. Heating only raises temperatures, so the lower reading is the better one.
    """
    own = room_reading(temp, duty, dt_s)
    first = temps_c[: max(1, int(round(1.0 / dt_s)))].astype(float)
    others = np.delete(first, channel, axis=1)
    others = others[np.isfinite(others)]
    return float(min(own, np.median(others))) if others.size else own


def params_dict(params: RandomPWMParams) -> dict:
    return asdict(params)
