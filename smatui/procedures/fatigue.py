"""A fatigue trial (or validation lift) from parameters to a closed session file.

This is where control, rig and store meet: the CLI and the TUI both call ``run_trial``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from .. import __version__
from ..analysis.stopping import StopHistory, StopRule
from ..control.generators import CONTROLLERS, C1Generator, make_generator
from ..control.listener import RunListener
from ..control.loop import ControlLoop, LoopConfig
from ..control.records import RunResult
from ..control.room import RoomWatch
from ..control.supervisor import Supervisor
from ..core.clock import Clock, HasSpeed
from ..core.errors import SmatuiError
from ..core.limits import DEFAULT_HARD_LIMIT_C, GAMMA_MAX, GAMMA_MIN, T_SET_MIN_C, LimitError, check
from ..core.model import ThermalModel
from ..rig.base import Rig
from ..rig.capabilities import ClearsFaults, HasLinkStats, SimulatedBundle
from ..store.annotate import add_session_attrs
from ..store.folder import check_sessions_folder, expected_session_bytes
from ..store.session import SessionError, SessionWriter, check_plain_name, default_session_name
from .checkpoints import CheckpointListener, rig_state_series


class TrialError(SmatuiError, ValueError):
    """Parameters a trial cannot run with (exit status 2 on the CLI; nothing is written)."""


@dataclass
class TrialSpec:
    controller: str
    t_set_c: float
    cycles: int
    bundle: str
    channel: int = 0
    gamma: float = 0.15
    seed: int = 0
    protocol: str = "fatigue"  # or "lift", or "drill" (procedures/drills.py)
    hard_limit_c: float = DEFAULT_HARD_LIMIT_C
    generator_params: dict = field(default_factory=dict)

    def validate(self, n_channels: int | None = None) -> None:
        if self.controller not in CONTROLLERS:
            raise TrialError(f"unknown controller '{self.controller}': use C1 or C2")
        for name, value, what in (
            ("hard_limit_c", self.hard_limit_c, "hard limit"),
            ("seed", self.seed, "seed"),
            ("channel", self.channel, "channel"),
        ):
            try:
                check(name, value, what)
            except LimitError as exc:
                raise TrialError(str(exc)) from None
        if (
            isinstance(self.t_set_c, bool)
            or not isinstance(self.t_set_c, (int, float))
            or not math.isfinite(self.t_set_c)
        ):
            raise TrialError(f"T_SET must be a finite number of degrees Celsius, not {self.t_set_c!r}")
        if self.t_set_c <= T_SET_MIN_C:
            raise TrialError(
                f"T_SET {self.t_set_c} degC is too low: it must be above {T_SET_MIN_C:g} degC (the cool-down target "
                "is 35)"
            )
        if self.t_set_c > self.hard_limit_c:
            raise TrialError(
                f"T_SET {self.t_set_c:g} degC is above the hard limit of {self.hard_limit_c:g} degC: choose a lower "
                "setpoint"
            )
        if not isinstance(self.cycles, int) or self.cycles < 1:
            raise TrialError(f"cycles must be a positive whole number (got {self.cycles})")
        if not GAMMA_MIN < self.gamma <= GAMMA_MAX:
            raise TrialError(f"gamma {self.gamma} must be in ({GAMMA_MIN:g}, {GAMMA_MAX:g}]")
        for name, value, what in (
            ("cycles", self.cycles, "cycles"),
            ("gamma", self.gamma, "gamma"),
            ("t_set_c", self.t_set_c, "T_SET"),
        ):
            try:
                check(name, value, what)
            except LimitError as exc:
                raise TrialError(str(exc)) from None
        try:
            check_plain_name(self.bundle)
        except SessionError as exc:
            raise TrialError(str(exc)) from None
        if n_channels is not None:
            self.check_channel(n_channels)

    def check_channel(self, n_channels: int) -> None:
        """The channel exists on a rig with ``n_channels`` (the rest of ``validate`` needs no rig)."""
        if not 0 <= self.channel < n_channels:
            raise TrialError(f"channel {self.channel} does not exist: this rig has channels 0-{n_channels - 1}")


LOOP_PERIOD_S = 0.2
CYCLE_ESTIMATE_SAFETY = 1.5  # the generators' cycle estimates are rough (measured C1 cycles ran 0.7-0.8x of them)


def expected_rows(spec: TrialSpec, period_s: float = LOOP_PERIOD_S) -> int:
    """Sample rows a trial is expected to write, on the safe side (for the free-space check before it starts)."""
    generator = make_generator(spec.controller, spec.t_set_c, spec.cycles, **spec.generator_params)
    return int(spec.cycles * generator.expected_cycle_s() * CYCLE_ESTIMATE_SAFETY / period_s) + 1


def expected_duration_s(spec: TrialSpec) -> float:
    """The generators' own estimate of a trial's length (the summary confirmed before heating)."""
    generator = make_generator(spec.controller, spec.t_set_c, spec.cycles, **spec.generator_params)
    return spec.cycles * generator.expected_cycle_s()


def check_room(spec: TrialSpec, session_path: Path, n_channels: int) -> None:
    """Refuse (SessionError) a trial whose folder is not writable or cannot hold its expected size."""
    check_sessions_folder(Path(session_path).parent, expected_session_bytes(expected_rows(spec), n_channels))


def resolve_session_path(sessions_dir: Path, name: str | None, spec: TrialSpec) -> Path:
    """Where the session goes; refuses a session that already exists (nothing is ever overwritten)."""
    if name is None:
        name = default_session_name(spec.bundle, f"{spec.protocol}_{spec.controller}", spec.t_set_c)
    return named_session_path(sessions_dir, name)


def named_session_path(sessions_dir: Path, name: str) -> Path:
    """``sessions_dir/name.h5`` for a plain name (``.h5`` optional); refuses one that exists (never overwritten)."""
    name = name[:-3] if name.endswith(".h5") else name
    try:
        check_plain_name(name, "session name")
    except SessionError as exc:
        raise TrialError(str(exc)) from None
    path = Path(sessions_dir) / f"{name}.h5"
    if path.exists():
        raise TrialError(f"session {path} already exists: choose another --session name")
    return path


def trial_metadata(
    spec: TrialSpec,
    rig: Rig,
    model: ThermalModel,
    model_source: str,
    supervisor: Supervisor,
    generator,
    clock: Clock,
    bundle_record: dict | None,
    extra: dict | None = None,
) -> dict:
    info = rig.info
    meta = {
        "protocol": spec.protocol,
        "controller": spec.controller,
        "t_set_c": spec.t_set_c,
        "cycles_planned": spec.cycles,
        "channel": spec.channel,
        "seed": spec.seed,
        "bundle_id": spec.bundle,
        "bundle": bundle_record or {"id": spec.bundle},
        "generator": generator.to_dict(),
        "model": model.to_dict(),
        "model_source": model_source,
        "supervisor": supervisor.to_dict(),
        "hard_limit_c": spec.hard_limit_c,
        "rig": {
            "backend": info.backend,
            "port": info.port,
            "firmware_version": info.firmware_version,
            "n_channels": info.n_channels,
            "details": info.details,
        },
        "firmware_version": info.firmware_version,
        "clock": {"virtual": bool(clock.is_virtual), "speed": clock.speed if isinstance(clock, HasSpeed) else None},
        "smatui_version": __version__,
    }
    if extra:
        meta.update(extra)
    return meta


@dataclass
class TrialOptions:
    """How a trial is recorded, beside what it runs (``TrialSpec``)."""

    model_source: str = "given"  # where the model came from: "file:...", "bundle:B01", "nominal:sim", "paper"
    bundle_record: dict | None = None  # the registry's record of the bundle, stored in the session
    extra_metadata: dict | None = None  # more session attributes (the lift's camera, ...)
    extra_series: dict | None = None  # more session series {name: dtype} (the lift's tracking)
    keep_lateness: bool = False  # keep every period's lateness in the result (benchmarks)
    loop_options: dict | None = None  # more LoopConfig fields (a drill turns the host's loop watchdog off)
    stop_rule: StopRule | None = None  # end the trial, completed, once F_inf has settled (analysis.stopping)
    stop_history: StopHistory | None = None  # a resumed piece: the trial's earlier cycles the rule goes on from
    spec_validated: bool = False  # the run service validated the spec against this rig already (validated once)


def run_trial(
    spec: TrialSpec,
    rig: Rig,
    clock: Clock,
    model: ThermalModel,
    session_path: Path,
    *,
    options: TrialOptions | None = None,
    listener: RunListener | None = None,
) -> tuple[RunResult, Path]:
    """Run one trial to the end and close its session. Heaters are off when this returns or raises.

    A fatigue trial on the simulated rig keeps the bundle's state at every cycle end (``series/rig_state``),
    so a killed trial can resume (``procedures.resume``). With ``options.stop_rule`` the trial ends, completed,
    at the first cycle end where F_inf has settled; a ``settled`` event says so, in the session and the result.
    """
    opt = options if options is not None else TrialOptions()
    if not opt.spec_validated:
        spec.validate(rig.info.n_channels)
    generator = make_generator(spec.controller, spec.t_set_c, spec.cycles, **spec.generator_params)
    supervisor = Supervisor(model, spec.t_set_c, spec.gamma)
    writer = _open_session(spec, rig, clock, model, session_path, opt, supervisor, generator)
    settled_events: list[tuple[float, str, str]] = []
    c1_generator = generator
    try:
        generator, listener = _watchers(spec, rig, writer, opt, generator, listener, settled_events)
        room_watch = RoomWatch(c1_generator, listener, spec.channel)  # the room at the first period: C1's target
        listener = room_watch
        loop = ControlLoop(
            rig,
            clock,
            generator,
            supervisor,
            LoopConfig(
                channel=spec.channel,
                t_set_c=spec.t_set_c,
                hard_limit_c=spec.hard_limit_c,
                keep_lateness=opt.keep_lateness,
                **(opt.loop_options or {}),
            ),
            writer=writer,
            listener=listener,
        )
        room_watch.attach(loop)
        if isinstance(rig, ClearsFaults):
            rig.clear_faults()  # a watchdog trip latched while the rig sat idle is not this run's fault
    except BaseException:  # e.g. Ctrl+C before the loop started: the file must not stay 'running'
        rig.all_off()
        writer.close("aborted")
        raise
    try:
        result = loop.run()
    finally:
        _store_final_rig_details(rig, session_path)
        _store_room(room_watch, session_path)
    result.events.extend(settled_events)
    if room_watch.room is not None:
        result.room_c = room_watch.room.room_c
    if isinstance(c1_generator, C1Generator):
        result.t_cool_target_c = c1_generator.t_cool_target_c
    return result, session_path


def _open_session(spec, rig, clock, model, session_path, opt, supervisor, generator) -> SessionWriter:
    """The trial's session, opened with every parameter that shapes the run; heaters off if that fails."""
    extra_metadata = opt.extra_metadata
    if opt.stop_rule is not None:
        extra_metadata = {**(extra_metadata or {}), "stop_rule": opt.stop_rule.to_dict()}
    meta = trial_metadata(
        spec, rig, model, opt.model_source, supervisor, generator, clock, opt.bundle_record, extra_metadata
    )
    series = opt.extra_series
    if spec.protocol == "fatigue":
        series = {**rig_state_series(rig), **(series or {})}
    try:
        check_room(spec, session_path, rig.info.n_channels)  # before anything is written or heated
        return SessionWriter(session_path, n_channels=rig.info.n_channels, metadata=meta, extra_series=series)
    except BaseException:
        rig.all_off()
        raise


def _watchers(spec, rig, writer, opt, generator, listener, settled_events):
    """The listeners a trial adds around the caller's: the simulated bundle's checkpoints, the early stop (which
    also wraps the generator). Returns (generator, listener)."""
    if spec.protocol == "fatigue" and isinstance(rig, SimulatedBundle):
        listener = CheckpointListener(rig, writer, listener)
    if opt.stop_rule is None:
        return generator, listener
    from .early_stop import EarlyStop  # the rule's fits need scipy: loaded only when asked for

    watcher = EarlyStop(opt.stop_rule, spec.controller, spec.t_set_c, spec.channel, listener, history=opt.stop_history)

    def on_settled(t_s: float, settled) -> None:
        settled_events.append((t_s, "settled", watcher.message(settled)))
        writer.event(t_s, "settled", watcher.message(settled))

    watcher.on_settled = on_settled
    return watcher.wrap(generator), watcher


def _store_room(room_watch: RoomWatch, session_path: Path) -> None:
    """The room taken at the run's first period and C1's cool-down target from it (docs/session-format.md)."""
    room = room_watch.room
    generator = room_watch.generator
    attrs = {
        "room_c": None if room is None or room.room_c is None else round(room.room_c, 3),
        "room": None if room is None else room.to_dict(),
        "t_cool_target_c": round(generator.t_cool_target_c, 3) if isinstance(generator, C1Generator) else None,
    }
    try:
        add_session_attrs(session_path, attrs)
    except (OSError, RuntimeError):
        pass  # the samples are safe; only this summary is missing


def _store_final_rig_details(rig: Rig, session_path: Path) -> None:
    """Link statistics change during the run: keep the figures at its end beside the ones at its start."""
    if not isinstance(rig, HasLinkStats):
        return
    try:
        add_session_attrs(session_path, {"link_stats_final": rig.link_stats()})
    except (OSError, RuntimeError):
        pass  # the samples are safe; only this summary is missing


def result_json(result: RunResult, session_path: Path, spec: TrialSpec) -> dict:
    """The `smatui run --json` contract."""
    return {
        "session": str(session_path),
        "status": result.status,
        "reason": result.reason,
        "controller": spec.controller,
        "t_set_c": spec.t_set_c,
        "bundle": spec.bundle,
        "channel": spec.channel,
        "cycles_completed": result.cycles_completed,
        "samples": result.samples,
        "max_temp_c": None if not math.isfinite(result.max_temp_c) else round(result.max_temp_c, 3),
        "duration_s": round(result.duration_s, 3),
        "stopped_early": any(e[1] == "settled" for e in result.events),  # the end-of-test rule ended it
        "room_c": None if result.room_c is None else round(result.room_c, 3),  # taken before any heat
        "t_cool_target_c": None if result.t_cool_target_c is None else round(result.t_cool_target_c, 3),
        "holds_below_set": result.holds_below_set,  # cycles whose hold never reached T_SET
        "cycles": [
            {
                "cycle": c.cycle,
                "f_max_n": None if not math.isfinite(c.f_max_n) else round(c.f_max_n, 4),
                "max_temp_c": round(c.max_temp_c, 3),
                "hold_max_c": None if not math.isfinite(c.hold_max_c) else round(c.hold_max_c, 3),
                "hold_below_set": c.hold_below_set,
                "heating_gain": None if not math.isfinite(c.heating_gain) else round(c.heating_gain, 4),
            }
            for c in result.cycles
        ],
    }
