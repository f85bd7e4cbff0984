"""``smatui run``: a fatigue trial (or the validation lift) headless."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

from ..core.clock import HasSpeed
from ..core.status import RunStatus
from .alarm import alarm_after_run
from .common import (
    EXIT_OK,
    EXIT_RUN_FAILED,
    Interlock,
    LoopHolder,
    UsageError,
    add_override_arg,
    add_param,
    add_rig_args,
    announce,
    check_folder,
    hold_bundle,
    print_json,
    stop_on_signals,
    usage_errors,
    warn,
)
from .progress import ProgressPrinter  # imported up front: a Ctrl+C must not land inside an import mid-run

if TYPE_CHECKING:
    from ..procedures.run_service import RunOutcome, RunSession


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


def _prepare(args, spec, resume=None):
    """The run service's questions, answered from the flags: an interlock refusal or bad input is one line
    (exit 2) before any port is opened."""
    from ..procedures.fatigue import TrialError
    from ..procedures.interlocks import InterlockError, parse_override
    from ..procedures.run_service import prepare_run
    from ..store.bundles import BundleRegistry
    from ..store.session import SessionError

    registry = BundleRegistry(Path(args.sessions))
    with usage_errors(TrialError, InterlockError, SessionError):  # SessionError: an unreadable bundle registry
        override = parse_override(args.override) if args.override else None
        plan = prepare_run(spec, registry, rig_kind=args.rig, override=override, resume=resume)
    if plan.refusal is not None:
        raise UsageError(plan.refusal)
    return registry, plan


def _open(args, registry, plan, lift: bool = False):
    """Clock, rig and the plan on it (the model chosen); the rig is closed again if a later step fails."""
    from ..procedures import bench
    from ..procedures.fatigue import TrialError
    from ..store.session import SessionError

    with_usage = (bench.BenchError, SessionError, TrialError)
    with usage_errors(*with_usage):
        plan = plan.reread(registry)  # under the bundle's run lock now
        clock = bench.make_clock(args.rig, args.speed)
        rig = bench.open_rig(args.rig, clock, seed=args.seed, port=args.port, bundle=args.bundle, lift=lift)
    try:
        with usage_errors(*with_usage):
            plan = plan.on_rig(rig, model_file=args.model)
    except BaseException:
        rig.close()
        raise
    if plan.extrapolation:  # T_SET far above the hottest temperature the model's calibration saw
        warn(f"{plan.extrapolation} (smatui calibrate --ceiling-c {plan.spec.t_set_c:g})")
    return clock, rig, plan


def _announce(args, session) -> None:
    """The plan's warnings, the interlock's and the heating summary, after every input check."""
    from ..procedures.run_service import RunPlan

    plan: RunPlan = session.plan
    for warning in plan.warnings:  # the TUI shows the same ones on its bundle line
        warn(warning)
    announce(
        plan.summary(),
        Interlock(plan.session_metadata, plan.interlock_warning),
        quiet=vars(args).get("quiet", False),
    )


def _spec_from_args(args):
    from ..procedures.fatigue import TrialSpec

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
    return TrialSpec(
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


def cmd_run(args) -> int:
    from ..procedures.fatigue import TrialError, resolve_session_path

    if args.resume:
        return _run_resumed(args)
    registry, plan = _prepare(args, _spec_from_args(args))  # the spec validated, once
    check_folder(args.sessions)  # a file or read-only: one line before anything is opened
    with usage_errors(TrialError):
        path = resolve_session_path(Path(args.sessions), args.session, plan.spec)
    with hold_bundle(registry, args.bundle) as held:  # one trial per bundle at a time
        if args.protocol == "lift":
            return cmd_run_lift(args, registry, plan, path, held)
        return _run_fatigue(args, registry, plan, path, held)


def _check_space(args, spec, rig) -> None:
    """Refuse a run the disk cannot hold (exit 2, with the figures); run_trial checks again for the TUI."""
    from ..procedures.fatigue import expected_rows
    from ..store.folder import expected_session_bytes

    rows = expected_rows(spec) * (2 if spec.protocol == "lift" else 1)  # the lift's tracking series rides along
    check_folder(args.sessions, expected_session_bytes(rows, rig.info.n_channels))


def _registry_problem(outcome) -> str:
    """The registry warning, unless a full disk was already the run's one line."""
    if any(kind in ("disk_full", "write_failed") for _, kind, _ in outcome.result.events):
        return ""
    return outcome.registry_problem


def _listener(args, clock, plan):
    """Progress on stderr unless --quiet; either way the listener keeps the loop for the signal handler."""
    if args.quiet:
        return LoopHolder()
    simulated = clock.is_virtual or (isinstance(clock, HasSpeed) and clock.speed != 1.0)
    return ProgressPrinter(plan.spec.cycles, plan.per_cycle_s, simulated=simulated)


def _session(args, registry, plan, path: Path, held, lift: bool = False, extras=None):
    """Rig, clock and the run service's session on them (the rig is closed by the caller's ``finally``)."""
    from ..procedures.run_service import RunSession

    clock, rig, plan = _open(args, registry, plan, lift=lift)
    try:
        return RunSession(plan, registry, rig, clock, path, hold=held, extras=extras)
    except BaseException:
        rig.close()
        raise


def _run_session(session: RunSession, holder, refused=()) -> RunOutcome:
    """The run under the signal handler; the errors in ``refused`` (nothing heated) are one line, exit 2."""
    from ..store.session import SessionError

    with stop_on_signals(holder), usage_errors(SessionError, *refused):  # e.g. a name race: no session made
        return session.run(holder)


def _run_fatigue(args, registry, plan, path: Path, held) -> int:
    from ..procedures.fatigue import result_json
    from ..procedures.run_service import RunExtras

    session = _session(args, registry, plan, path, held, extras=RunExtras(stop_rule=_stop_rule(args)))
    holder = _listener(args, session.clock, session.plan)
    try:
        _check_space(args, session.spec, session.rig)
        _announce(args, session)
        outcome = _run_session(session, holder)
        alarm_after_run(session.rig, session.clock, outcome.result)
    finally:
        session.rig.close()
    problem = _registry_problem(outcome)
    if problem:
        warn(problem)
    result, path = outcome.result, outcome.path
    doc = result_json(result, path, session.spec)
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
    with usage_errors(TrialError):
        point = resume_point(args.resume)
        path = resumed_session_path(point, Path(args.sessions), args.session)
    spec = point.spec
    args.bundle, args.seed, args.channel, args.t_set = spec.bundle, spec.seed, spec.channel, spec.t_set_c
    registry, plan = _prepare(args, point.resumed_spec(), resume=point)
    check_folder(args.sessions)
    with hold_bundle(registry, spec.bundle) as held:  # one trial per bundle at a time
        return _run_resumed_held(args, registry, plan, path, held)


def _run_resumed_held(args, registry, plan, path: Path, held) -> int:
    from ..procedures.fatigue import result_json
    from ..procedures.run_service import RunExtras

    point = plan.resume
    extras = RunExtras(stop_rule=_stop_rule(args) or point.stop_rule())  # the trial keeps the rule it ran with
    session = _session(args, registry, plan, path, held, extras=extras)
    rig, holder = session.rig, LoopHolder()
    try:
        if point.metadata.get("rig", {}).get("backend") != rig.info.backend:
            raise UsageError(
                f"{args.resume} ran on the {point.metadata.get('rig', {}).get('backend')} rig: resume it "
                f"there (--rig), not on the {rig.info.backend} rig"
            )
        problem = session.record_dead_run()  # the dead run's completed cycles go in now, so each counts once
        if problem:
            warn(problem)
        _announce(args, session)
        outcome = _run_session(session, holder)
        alarm_after_run(rig, session.clock, outcome.result)
    finally:
        rig.close()
    if outcome.registry_problem:
        warn(outcome.registry_problem)
    result, path, spec = outcome.result, outcome.path, point.spec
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


def cmd_run_lift(args, registry, plan, path: Path, held) -> int:
    """`smatui run --protocol lift ...` (called after the parameters were validated)."""
    from ..procedures.lift import LiftOptions
    from ..procedures.run_service import RunExtras

    extras = RunExtras(lift=LiftOptions(camera=args.camera, camera_calib=args.camera_calib))
    session = _session(args, registry, plan, path, held, lift=True, extras=extras)
    holder = _listener(args, session.clock, session.plan)
    try:
        _check_space(args, session.spec, session.rig)
        _announce(args, session)
        outcome = _run_session(session, holder, refused=(ValueError,))
        alarm_after_run(session.rig, session.clock, outcome.result)
    finally:
        session.rig.close()
    problem = _registry_problem(outcome)
    if problem:
        warn(problem)
    return _report_lift(args, session.spec, outcome)


def _report_lift(args, spec, outcome) -> int:
    import numpy as np

    from ..procedures.fatigue import result_json

    result, path, lifted = outcome.result, outcome.path, outcome.lift
    doc = result_json(result, path, spec)
    doc["protocol"] = "lift"
    doc["tracking"] = {
        "frames": lifted.points,
        "detected": lifted.detected,
        "error": lifted.tracker_error,
        "intrinsics_warning": lifted.intrinsics_warning,
    }
    doc["peaks"] = lifted.peaks
    if lifted.intrinsics_warning and not args.json:
        print(f"warning: {lifted.intrinsics_warning}", file=sys.stderr)
    if args.json:
        print_json(doc)
    else:
        finite = [p["peak_mm"] for p in lifted.peaks if p["peak_mm"] is not None]
        mean = f"{np.mean(finite):.1f} mm" if finite else "n/a"
        print(
            f"{result.status}: {result.reason}; {result.cycles_completed} lift cycles, mean peak displacement {mean}, "
            f"{lifted.detected}/{lifted.points} frames detected -> {path}"
        )
    return EXIT_OK if result.status == RunStatus.COMPLETED else EXIT_RUN_FAILED
