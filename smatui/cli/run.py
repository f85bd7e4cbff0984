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
    add_param,
    add_rig_args,
    announce,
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
    run.add_argument("--controller", help="input generator: C1 (setpoint) or C2 (fixed time); required unless --resume")
    add_param(run, "--t-set", "t_set_c", default=None, help="temperature limit T_SET; required unless --resume")
    add_param(run, "--cycles", "cycles", default=None, default_text="100, 50 for the lift")
    run.add_argument("--bundle", help="bundle id (a plain name such as B01); required unless --resume")
    add_param(run, "--gamma", "gamma")
    run.add_argument(
        "--model",
        help="thermal model JSON (as printed by 'smatui calibrate --json'); default: the bundle's accepted model, "
        "else the rig's nominal model",
    )
    add_param(run, "--hard-limit", "hard_limit_c", default_text="and highest: 250, the firmware cut-off")
    run.add_argument("--session", help="session name (default: bundle, protocol, T_SET and time)")
    run.add_argument(
        "--camera",
        help="lift protocol: camera device index or video file (default: synthetic camera on the simulated rig)",
    )
    run.add_argument(
        "--camera-calib", help="lift protocol: camera calibration file (default intrinsics otherwise, with a warning)"
    )
    run.add_argument("--json", action="store_true", help="print one JSON object with the outcome")
    run.add_argument(
        "--quiet",
        action="store_true",
        help="no progress on stderr (default: one line per cycle, or a bar on a terminal)",
    )
    add_override_arg(run)
    run.add_argument(
        "--resume",
        metavar="SESSION_FILE",
        help="continue the trial of this session (killed, aborted or faulted) at its next cycle, in a new "
        "session linked to it; the trial's parameters come from the file",
    )
    run.add_argument(
        "--stop-when-settled",
        action="store_true",
        help="end the trial, completed, once F_inf has settled (docs/campaigns.md); off by default",
    )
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
    if (choice.doc or {}).get("t_max_seen_c") is None:
        return  # no calibrated range to compare with (nominal or paper model): spare the scipy import
    from ..control.calibration import extrapolation_warning

    message = extrapolation_warning(choice.doc, t_set_c)
    if message:
        warn(f"{message} (smatui calibrate --ceiling-c {t_set_c:g})")


def _announce(args, spec, choice, interlock) -> None:
    from ..procedures.fatigue import expected_duration_s
    from ..procedures.interlocks import heating_summary

    announce(
        heating_summary(
            bundle=spec.bundle,
            controller=spec.controller,
            t_set_c=spec.t_set_c,
            cycles=spec.cycles,
            expected_s=expected_duration_s(spec),
            model_source=choice.source,
            rig_kind=args.rig,
        ),
        interlock,
        quiet=vars(args).get("quiet", False),
    )


def cmd_run(args) -> int:
    from ..procedures.fatigue import TrialError, TrialSpec, resolve_session_path

    if args.resume:
        return _run_resumed(args)
    missing = [
        flag
        for flag, value in (("--controller", args.controller), ("--t-set", args.t_set), ("--bundle", args.bundle))
        if value is None
    ]
    if missing:
        raise UsageError(f"the following arguments are required: {', '.join(missing)} (or --resume SESSION_FILE)")
    if args.stop_when_settled and args.protocol != "fatigue":
        raise UsageError("--stop-when-settled applies to fatigue trials, not the lift")
    if args.cycles is None:
        args.cycles = 50 if args.protocol == "lift" else 100
    spec = TrialSpec(
        controller=args.controller,
        t_set_c=args.t_set,
        cycles=args.cycles,
        bundle=args.bundle,
        channel=args.channel,
        gamma=args.gamma,
        seed=args.seed,
        protocol=args.protocol,
        hard_limit_c=args.hard_limit,
    )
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
    return ProgressPrinter(
        spec.cycles, planned_cycle_s(spec.controller, spec.t_set_c, choice.model), simulated=simulated
    )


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
            options = TrialOptions(
                model_source=choice.source,
                bundle_record=record.to_dict() if record else None,
                extra_metadata=interlock.metadata or None,
                loop_options=choice.loop_options(),
                stop_rule=_stop_rule(args),
            )
            try:
                result, path = run_trial(spec, rig, clock, choice.model, path, options=options, listener=holder)
            except SessionError as exc:  # the session could not be created (e.g. the loser of a name race)
                raise UsageError(f"{exc}") from None
    finally:
        rig.close()
    problem = _registry_problem(
        bench.record_outcome(registry, args.bundle, path, result.cycles_completed, spec.t_set_c, spec.protocol, rig),
        result,
    )
    if problem:
        warn(problem)
    doc = result_json(result, path, spec)
    if args.json:
        print_json(doc)
    else:
        print(
            f"{result.status}: {result.reason}; {result.cycles_completed} cycles, {result.samples} samples, "
            f"max {doc['max_temp_c']} degC -> {path}"
        )
    return EXIT_OK if result.status == RunStatus.COMPLETED else EXIT_RUN_FAILED


def _stop_rule(args):
    from ..analysis.stopping import StopRule

    return StopRule() if args.stop_when_settled else None


def _run_resumed(args) -> int:
    """`smatui run --resume SESSION_FILE`: the rest of that trial, in a new session linked to it."""
    from ..procedures.fatigue import TrialError
    from ..procedures.resume import resume_point, resumed_session_path

    given = [
        flag
        for flag, value in (
            ("--controller", args.controller),
            ("--t-set", args.t_set),
            ("--bundle", args.bundle),
            ("--cycles", args.cycles),
        )
        if value is not None
    ]
    if given:
        raise UsageError(f"--resume takes the trial's parameters from the session: drop {', '.join(given)}")
    try:
        point = resume_point(args.resume)
        path = resumed_session_path(point, Path(args.sessions), args.session)
    except TrialError as exc:
        raise UsageError(str(exc)) from None
    spec = point.spec
    args.bundle, args.seed, args.channel, args.t_set = spec.bundle, spec.seed, spec.channel, spec.t_set_c
    check_folder(args.sessions)
    from ..store.bundles import BundleRegistry

    with hold_bundle(BundleRegistry(Path(args.sessions)), spec.bundle):  # one trial per bundle at a time
        return _run_resumed_held(args, point, path)


def _run_resumed_held(args, point, path: Path) -> int:
    from ..procedures import bench
    from ..procedures.fatigue import TrialOptions, result_json
    from ..procedures.resume import run_resumed_trial
    from ..store.session import SessionError

    spec = point.spec
    registry, clock, rig, record, choice, interlock = _open(args)
    holder = LoopHolder()
    try:
        if point.metadata.get("rig", {}).get("backend") != rig.info.backend:
            raise UsageError(
                f"{args.resume} ran on the {point.metadata.get('rig', {}).get('backend')} rig: resume it "
                f"there (--rig), not on the {rig.info.backend} rig"
            )
        # The dead run never reached the registry: its completed cycles go in now, so each counts once.
        problem = bench.record_outcome(
            registry, spec.bundle, point.path, point.cycles_done_here, spec.t_set_c, "fatigue"
        )
        if problem:
            warn(problem)
        _announce(args, point.resumed_spec(), choice, interlock)
        with stop_on_signals(holder):
            options = TrialOptions(
                model_source=choice.source,
                bundle_record=record.to_dict() if record else None,
                extra_metadata=interlock.metadata or None,
                loop_options=choice.loop_options(),
                stop_rule=_stop_rule(args) or point.stop_rule(),  # the trial keeps the rule it ran with
            )
            try:
                result, path = run_resumed_trial(
                    point, rig, clock, choice.model, path, options=options, listener=holder
                )
            except SessionError as exc:
                raise UsageError(f"{exc}") from None
    finally:
        rig.close()
    problem = bench.record_outcome(registry, spec.bundle, path, result.cycles_completed, spec.t_set_c, "fatigue", rig)
    if problem:
        warn(problem)
    doc = result_json(result, path, point.resumed_spec())
    doc.update(
        {
            "resumed_from": str(point.path),
            "cycle_offset": point.cycles_done,
            "trial_cycles_completed": point.cycles_done + result.cycles_completed,
        }
    )
    if args.json:
        print_json(doc)
    else:
        print(
            f"{result.status}: {result.reason}; cycles "
            f"{point.cycles_done + 1}-{point.cycles_done + result.cycles_completed}"
            f" of {spec.cycles} (resumed from {point.path.name}) -> {path}"
        )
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
                    spec,
                    rig,
                    clock,
                    choice.model,
                    path,
                    lift=LiftOptions(camera=args.camera, camera_calib=args.camera_calib),
                    options=TrialOptions(
                        model_source=choice.source,
                        bundle_record=record.to_dict() if record else None,
                        extra_metadata=interlock.metadata or None,
                        loop_options=choice.loop_options(),
                    ),
                    listener=holder,
                )
            except (ValueError, SessionError) as exc:
                raise UsageError(str(exc)) from None
    finally:
        rig.close()
    problem = _registry_problem(
        bench.record_outcome(registry, args.bundle, path, result.cycles_completed, spec.t_set_c, "lift", rig), result
    )
    if problem:
        warn(problem)
    doc = result_json(result, path, spec)
    doc["protocol"] = "lift"
    doc["tracking"] = {
        "frames": outcome.points,
        "detected": outcome.detected,
        "error": outcome.tracker_error,
        "intrinsics_warning": outcome.intrinsics_warning,
    }
    doc["peaks"] = outcome.peaks
    if outcome.intrinsics_warning and not args.json:
        print(f"warning: {outcome.intrinsics_warning}", file=sys.stderr)
    if args.json:
        print_json(doc)
    else:
        finite = [p["peak_mm"] for p in outcome.peaks if p["peak_mm"] is not None]
        mean = f"{np.mean(finite):.1f} mm" if finite else "n/a"
        print(
            f"{result.status}: {result.reason}; {result.cycles_completed} lift cycles, mean peak displacement {mean}, "
            f"{outcome.detected}/{outcome.points} frames detected -> {path}"
        )
    return EXIT_OK if result.status == RunStatus.COMPLETED else EXIT_RUN_FAILED
