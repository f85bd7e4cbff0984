"""``smatui run``: a fatigue trial (or the validation lift) headless."""

from __future__ import annotations

import sys
from pathlib import Path

from ..core.status import RunStatus
from .common import EXIT_OK, EXIT_RUN_FAILED, LoopHolder, UsageError, add_rig_args, print_json, stop_on_signals, warn


def add_parser(sub) -> None:
    run = sub.add_parser("run", help="run a fatigue trial (or the validation lift) headless")
    add_rig_args(run)
    run.add_argument("--protocol", choices=("fatigue", "lift"), default="fatigue")
    run.add_argument("--controller", required=True, help="input generator: C1 (setpoint) or C2 (fixed time)")
    run.add_argument("--t-set", type=float, required=True, help="temperature limit T_SET in degC")
    run.add_argument("--cycles", type=int, default=None, help="heating cycles (default 100; 50 for the lift)")
    run.add_argument("--bundle", required=True, help="bundle id (a plain name such as B01)")
    run.add_argument("--gamma", type=float, default=0.15, help="supervisor discount gamma (default 0.15)")
    run.add_argument("--model", help="thermal model JSON (as printed by 'smatui calibrate --json'); default: the bundle's accepted model, else the rig's nominal model")
    run.add_argument("--hard-limit", type=float, default=250.0, help="highest T_SET accepted, degC (default 250)")
    run.add_argument("--session", help="session name (default: bundle, protocol, T_SET and time)")
    run.add_argument("--camera", help="lift protocol: camera device index or video file (default: synthetic camera on the simulated rig)")
    run.add_argument("--camera-calib", help="lift protocol: camera calibration file (default intrinsics otherwise, with a warning)")
    run.add_argument("--json", action="store_true", help="print one JSON object with the outcome")
    run.set_defaults(handler=cmd_run)


def _open(args, lift: bool = False):
    """Clock, rig, the bundle's record and the model choice; the rig is closed again if a later step fails."""
    from ..procedures import bench
    from ..store.bundles import BundleRegistry
    from ..store.session import SessionError

    registry = BundleRegistry(Path(args.sessions))
    with_usage = (bench.BenchError, SessionError)  # SessionError: an unreadable bundle registry
    try:
        clock = bench.make_clock(args.rig, args.speed)
        rig = bench.open_rig(args.rig, clock, seed=args.seed, port=args.port, bundle=args.bundle, lift=lift)
    except with_usage as exc:
        raise UsageError(str(exc)) from None
    try:
        record = registry.get(args.bundle)
        choice = bench.choose_model(rig, record, channel=args.channel, model_file=args.model)
        bench.restore_bundle(rig, record)
    except BaseException as exc:
        rig.close()
        if isinstance(exc, with_usage):
            raise UsageError(str(exc)) from None
        raise
    return registry, clock, rig, record, choice


def cmd_run(args) -> int:
    from ..procedures.fatigue import TrialError, TrialSpec, resolve_session_path

    if args.cycles is None:
        args.cycles = 50 if args.protocol == "lift" else 100
    spec = TrialSpec(controller=args.controller, t_set_c=args.t_set, cycles=args.cycles, bundle=args.bundle,
                     channel=args.channel, gamma=args.gamma, seed=args.seed, protocol=args.protocol,
                     hard_limit_c=args.hard_limit)
    try:
        spec.validate()
        path = resolve_session_path(Path(args.sessions), args.session, spec)
    except TrialError as exc:
        raise UsageError(f"{exc}") from None
    if args.protocol == "lift":
        return cmd_run_lift(args, spec, path)
    return _run_fatigue(args, spec, path)


def _run_fatigue(args, spec, path: Path) -> int:
    from ..procedures import bench
    from ..procedures.fatigue import TrialError, TrialOptions, result_json, run_trial

    registry, clock, rig, record, choice = _open(args)
    holder = LoopHolder()
    try:
        try:
            spec.validate(rig.info.n_channels)
        except TrialError as exc:
            raise UsageError(f"{exc}") from None
        with stop_on_signals(holder):
            options = TrialOptions(model_source=choice.source, bundle_record=record.to_dict() if record else None)
            result, path = run_trial(spec, rig, clock, choice.model, path, options=options, listener=holder)
    finally:
        rig.close()
    problem = bench.record_outcome(registry, args.bundle, path, result.cycles_completed, spec.t_set_c, spec.protocol,
                                   rig)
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

    registry, clock, rig, record, choice = _open(args, lift=True)
    holder = LoopHolder()
    try:
        if record is None or not record.sessions:
            warn(f"bundle {args.bundle} has no fatigue history here; the lift compares fatigued bundles")
        with stop_on_signals(holder):
            try:
                result, path, outcome = run_lift(
                    spec, rig, clock, choice.model, path,
                    lift=LiftOptions(camera=args.camera, camera_calib=args.camera_calib),
                    options=TrialOptions(model_source=choice.source, bundle_record=record.to_dict() if record else None),
                    listener=holder)
            except ValueError as exc:
                raise UsageError(str(exc)) from None
    finally:
        rig.close()
    problem = bench.record_outcome(registry, args.bundle, path, result.cycles_completed, spec.t_set_c, "lift", rig)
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
