"""``smatui run``: a fatigue trial (or the validation lift) headless."""

from __future__ import annotations

import sys
from pathlib import Path

from ..control.planning import planned_cycle_s
from ..core.clock import HasSpeed
from ..core.status import RunStatus
from .common import (
    EXIT_OK,
    EXIT_RUN_FAILED,
    LoopHolder,
    UsageError,
    add_override_arg,
    add_rig_args,
    announce,
    arg,
    check_folder,
    heating_interlock,
    hold_bundle,
    print_json,
    stop_on_signals,
    warn,
)
from .progress import ProgressPrinter  # imported up front: a Ctrl+C must not land inside an import mid-run


def add_parser(sub) -> None:
    run = sub.add_parser("run", help="run a fatigue trial (or the validation lift) headless")
    add_rig_args(run)
    run.add_argument("--protocol", choices=("fatigue", "lift"), default="fatigue")
    run.add_argument("--controller", required=True, help="input generator: C1 (setpoint) or C2 (fixed time)")
    run.add_argument("--t-set", type=arg("t_set_c"), required=True, help="temperature limit T_SET in degC")
    run.add_argument("--cycles", type=arg("cycles"), default=None, help="heating cycles (default 100; 50 for the lift)")
    run.add_argument("--bundle", required=True, help="bundle id (a plain name such as B01)")
    run.add_argument("--gamma", type=arg("gamma"), default=0.15, help="supervisor discount gamma (default 0.15)")
    run.add_argument("--model", help="thermal model JSON (as printed by 'smatui calibrate --json'); default: the bundle's accepted model, else the rig's nominal model")
    run.add_argument("--hard-limit", type=arg("hard_limit_c"), default=250.0,
                     help="highest T_SET accepted, degC (default and highest: 250, the firmware cut-off)")
    run.add_argument("--session", help="session name (default: bundle, protocol, T_SET and time)")
    run.add_argument("--camera", help="lift protocol: camera device index or video file (default: synthetic camera on the simulated rig)")
    run.add_argument("--camera-calib", help="lift protocol: camera calibration file (default intrinsics otherwise, with a warning)")
    run.add_argument("--json", action="store_true", help="print one JSON object with the outcome")
    run.add_argument("--quiet", action="store_true",
                     help="no progress on stderr (default: one line per cycle, or a bar on a terminal)")
    add_override_arg(run)
    run.set_defaults(handler=cmd_run)


def _open(args, lift: bool = False):
    """Clock, rig, the bundle's record, the model choice and the interlock's session note; the rig is closed again
    if a later step fails. The interlock is decided before the rig is opened."""
    from ..procedures import bench
    from ..store.bundles import BundleRegistry
    from ..store.session import SessionError

    registry = BundleRegistry(Path(args.sessions))
    with_usage = (bench.BenchError, SessionError)  # SessionError: an unreadable bundle registry
    try:
        record = registry.get(args.bundle)
    except with_usage as exc:
        raise UsageError(str(exc)) from None
    interlock = heating_interlock(args, record, "the lift" if lift else "a fatigue run")
    try:
        clock = bench.make_clock(args.rig, args.speed)
        rig = bench.open_rig(args.rig, clock, seed=args.seed, port=args.port, bundle=args.bundle, lift=lift)
    except with_usage as exc:
        raise UsageError(str(exc)) from None
    try:
        choice = bench.choose_model(rig, record, channel=args.channel, model_file=args.model)
        bench.restore_bundle(rig, record)
    except BaseException as exc:
        rig.close()
        if isinstance(exc, with_usage):
            raise UsageError(str(exc)) from None
        raise
    _warn_if_extrapolated(choice, args.t_set)
    return registry, clock, rig, record, choice, interlock


def _warn_if_extrapolated(choice, t_set_c: float) -> None:
    """T_SET far above the hottest temperature the model's calibration saw: the model is extrapolated there."""
    from ..control.calibration import extrapolation_warning

    message = extrapolation_warning(choice.doc, t_set_c)
    if message:
        warn(f"{message} (smatui calibrate --ceiling-c {t_set_c:g})")


def _announce(args, spec, choice, interlock) -> None:
    from ..procedures.fatigue import expected_duration_s
    from ..procedures.interlocks import heating_summary

    announce(heating_summary(bundle=spec.bundle, controller=spec.controller, t_set_c=spec.t_set_c, cycles=spec.cycles,
                             expected_s=expected_duration_s(spec), model_source=choice.source, rig_kind=args.rig),
             interlock, quiet=vars(args).get("quiet", False))


def cmd_run(args) -> int:
    from ..procedures.fatigue import TrialError, TrialSpec, resolve_session_path

    if args.cycles is None:
        args.cycles = 50 if args.protocol == "lift" else 100
    spec = TrialSpec(controller=args.controller, t_set_c=args.t_set, cycles=args.cycles, bundle=args.bundle,
                     channel=args.channel, gamma=args.gamma, seed=args.seed, protocol=args.protocol,
                     hard_limit_c=args.hard_limit)
    try:
        spec.validate()
    except TrialError as exc:
        raise UsageError(f"{exc}") from None
    check_folder(args.sessions)  # a file or read-only: one line before anything is opened
    try:
        path = resolve_session_path(Path(args.sessions), args.session, spec)
    except TrialError as exc:
        raise UsageError(f"{exc}") from None
    from ..store.bundles import BundleRegistry

    with hold_bundle(BundleRegistry(Path(args.sessions)), args.bundle):  # one trial per bundle at a time
        if args.protocol == "lift":
            return cmd_run_lift(args, spec, path)
        return _run_fatigue(args, spec, path)


def _check_space(args, spec, rig) -> None:
    """Refuse a run the disk cannot hold (exit 2, with the figures); run_trial checks again for the TUI."""
    from ..procedures.fatigue import expected_rows
    from ..store.folder import expected_session_bytes

    rows = expected_rows(spec) * (2 if spec.protocol == "lift" else 1)  # the lift's tracking series rides along
    check_folder(args.sessions, expected_session_bytes(rows, rig.info.n_channels))


def _registry_problem(problem: str, result) -> str:
    """The registry warning, unless a full disk was already the run's one line."""
    if any(kind in ("disk_full", "write_failed") for _, kind, _ in result.events):
        return ""
    return problem


def _listener(args, spec, clock, choice):
    """Progress on stderr unless --quiet; either way the listener keeps the loop for the signal handler."""
    if args.quiet:
        return LoopHolder()
    simulated = clock.is_virtual or (isinstance(clock, HasSpeed) and clock.speed != 1.0)
    return ProgressPrinter(spec.cycles, planned_cycle_s(spec.controller, spec.t_set_c, choice.model),
                           simulated=simulated)


def _run_fatigue(args, spec, path: Path) -> int:
    from ..procedures import bench
    from ..procedures.fatigue import TrialError, TrialOptions, result_json, run_trial
    from ..store.session import SessionError

    registry, clock, rig, record, choice, interlock = _open(args)
    holder = _listener(args, spec, clock, choice)
    try:
        try:
            spec.validate(rig.info.n_channels)
        except TrialError as exc:
            raise UsageError(f"{exc}") from None
        _check_space(args, spec, rig)
        _announce(args, spec, choice, interlock)
        with stop_on_signals(holder):
            options = TrialOptions(model_source=choice.source, bundle_record=record.to_dict() if record else None,
                                   extra_metadata=interlock.metadata or None, loop_options=choice.loop_options())
            try:
                result, path = run_trial(spec, rig, clock, choice.model, path, options=options, listener=holder)
            except SessionError as exc:  # the session could not be created (e.g. the loser of a name race)
                raise UsageError(f"{exc}") from None
    finally:
        rig.close()
    problem = _registry_problem(bench.record_outcome(registry, args.bundle, path, result.cycles_completed,
                                                     spec.t_set_c, spec.protocol, rig), result)
    if problem:
        warn(problem)
    doc = result_json(result, path, spec)
    if args.json:
        print_json(doc)
    else:
        print(f"{result.status}: {result.reason}; {result.cycles_completed} cycles, {result.samples} samples, "
              f"max {doc['max_temp_c']} degC -> {path}")
    return EXIT_OK if result.status == RunStatus.COMPLETED else EXIT_RUN_FAILED


def cmd_run_lift(args, spec, path: Path) -> int:
    """`smatui run --protocol lift ...` (called after the parameters were validated)."""
    import numpy as np

    from ..procedures import bench
    from ..procedures.fatigue import TrialOptions, result_json
    from ..procedures.lift import LiftOptions, run_lift
    from ..store.session import SessionError

    registry, clock, rig, record, choice, interlock = _open(args, lift=True)
    holder = _listener(args, spec, clock, choice)
    try:
        _check_space(args, spec, rig)
        _announce(args, spec, choice, interlock)
        if record is None or not record.sessions:
            warn(f"bundle {args.bundle} has no fatigue history here; the lift compares fatigued bundles")
        with stop_on_signals(holder):
            try:
                result, path, outcome = run_lift(
                    spec, rig, clock, choice.model, path,
                    lift=LiftOptions(camera=args.camera, camera_calib=args.camera_calib),
                    options=TrialOptions(model_source=choice.source, bundle_record=record.to_dict() if record else None,
                                         extra_metadata=interlock.metadata or None, loop_options=choice.loop_options()),
                    listener=holder)
            except (ValueError, SessionError) as exc:
                raise UsageError(str(exc)) from None
    finally:
        rig.close()
    problem = _registry_problem(bench.record_outcome(registry, args.bundle, path, result.cycles_completed,
                                                     spec.t_set_c, "lift", rig), result)
    if problem:
        warn(problem)
    doc = result_json(result, path, spec)
    doc["protocol"] = "lift"
    doc["tracking"] = {"frames": outcome.points, "detected": outcome.detected, "error": outcome.tracker_error,
                       "intrinsics_warning": outcome.intrinsics_warning}
    doc["peaks"] = outcome.peaks
    if outcome.intrinsics_warning and not args.json:
        print(f"warning: {outcome.intrinsics_warning}", file=sys.stderr)
    if args.json:
        print_json(doc)
    else:
        finite = [p["peak_mm"] for p in outcome.peaks if p["peak_mm"] is not None]
        mean = f"{np.mean(finite):.1f} mm" if finite else "n/a"
        print(f"{result.status}: {result.reason}; {result.cycles_completed} lift cycles, mean peak displacement {mean}, "
              f"{outcome.detected}/{outcome.points} frames detected -> {path}")
    return EXIT_OK if result.status == RunStatus.COMPLETED else EXIT_RUN_FAILED
