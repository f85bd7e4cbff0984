"""``smatui drill``: one supervised fault drill, and how the rig and the host reacted (procedures/drills.py).

Set up through the run service: the drill holds its bundle's run lock, and on the real rig it heats only a
bundle whose rig checks before the drills passed (``run_service.prepare_drill``), unless overridden."""

from __future__ import annotations

from pathlib import Path

from .common import (
    EXIT_OK,
    EXIT_RUN_FAILED,
    UsageError,
    add_override_arg,
    add_param,
    hold_bundle,
    print_json,
    usage_errors,
    warn,
)


def add_parser(sub) -> None:
    from ..procedures.drills import DRILLS, PROCEDURES
    from ..rig.factory import RIG_KINDS

    p = sub.add_parser("drill", help="make one fault happen on purpose during a supervised run and report the reaction")
    p.add_argument("--rig", choices=RIG_KINDS, default="sim", help="rig backend (default: sim)")
    p.add_argument("--port", help="serial port of the board (--rig serial); found automatically when omitted")
    p.add_argument(
        "--fault",
        required=True,
        choices=tuple(DRILLS),
        metavar="NAME",
        help="the fault: "
        + ", ".join(DRILLS)
        + " (on --rig serial only the safe ones: "
        + ", ".join(k for k, v in DRILLS.items() if v.safe_on_board)
        + ")",
    )
    p.add_argument(
        "--procedure",
        choices=PROCEDURES,
        default="C1",
        help="what the drill runs: a C1 run at T_SET (default), or a calibration (random PWM under its ceiling; "
        "detached-tc only)",
    )
    add_param(p, "--t-set", "t_set_c", help="T_SET of the drill's C1 run")
    add_param(p, "--channel", "channel")
    p.add_argument("--bundle", default="drill", help="bundle in the rig (default: drill)")
    add_param(p, "--seed", "seed", help="seed of the simulated rig")
    p.add_argument("--sessions", default="sessions", help="folder for the drill's session file (default: sessions/)")
    p.add_argument("--json", action="store_true", help="print one JSON object with the outcome")
    add_override_arg(p)
    p.set_defaults(handler=cmd_drill)


def cmd_drill(args) -> int:
    from ..store.bundles import BundleRegistry

    registry = BundleRegistry(Path(args.sessions))
    plan, spec, path = _prepare(args, registry)
    with hold_bundle(registry, args.bundle):  # one run per bundle at a time, as `smatui run`
        result = _drill(args, registry, plan, spec, path)
    if args.json:
        print_json(result.to_json())
    else:
        print(f"drill {args.fault} on the {args.rig} rig: {result.why} -> {result.session}")
    return EXIT_OK if result.passed else EXIT_RUN_FAILED


def _prepare(args, registry):
    """The run service's questions for the drill, answered from the flags before anything is opened: a drill
    that may not run on this rig, bad input or the interlock's refusal is one line (exit 2)."""
    from ..procedures.drills import DrillError
    from ..procedures.fatigue import TrialError, TrialSpec, resolve_session_path
    from ..procedures.interlocks import InterlockError, parse_override
    from ..procedures.run_service import prepare_drill
    from ..store.session import SessionError

    with usage_errors(DrillError, TrialError, InterlockError, SessionError):
        override = parse_override(args.override) if args.override else None
        plan = prepare_drill(
            args.fault,
            args.bundle,
            registry,
            rig_kind=args.rig,
            channel=args.channel,
            override=override,
            procedure=args.procedure,
        )
        spec = TrialSpec("C1", args.t_set, 3, args.bundle, channel=args.channel, protocol="drill")
        spec.validate()
        path = resolve_session_path(Path(args.sessions), None, spec)
    if plan.refusal is not None:
        raise UsageError(plan.refusal)
    return plan, spec, path


def _drill(args, registry, plan, spec, path):
    """Under the bundle's run lock: the rig, the model, the drill, and its outcome kept with the bundle."""
    from ..core.clock import RealClock, VirtualClock
    from ..procedures import bench
    from ..procedures.drills import DrillError, run_drill
    from ..procedures.fatigue import TrialError
    from ..procedures.run_service import record_check
    from ..store.session import SessionError

    real_time = args.rig != "sim" or args.fault in ("stalled-loop", "host-killed")
    clock = RealClock() if real_time else VirtualClock()
    with usage_errors(bench.BenchError, SessionError):
        record = registry.get(args.bundle)  # read again under the lock
        rig = bench.open_rig(args.rig, clock, seed=args.seed, port=args.port, bundle=args.bundle)
    try:
        with usage_errors(DrillError, SessionError, bench.BenchError):
            choice = bench.choose_model(rig, record, channel=args.channel)
            with usage_errors(TrialError):
                spec.check_channel(rig.info.n_channels)  # the rest was validated before the rig was opened
            if plan.interlock_warning:
                warn(plan.interlock_warning)  # said before heating, as `smatui run` and `smatui calibrate` say it
            result = run_drill(
                args.fault,
                rig,
                clock,
                choice.model,
                path,
                t_set_c=args.t_set,
                channel=args.channel,
                bundle=args.bundle,
                rig_kind=args.rig,
                model_source=choice.source,
                bundle_record=record.to_dict() if record else None,
                extra_metadata=plan.session_metadata or None,
                procedure=args.procedure,
            )
    finally:
        rig.close()
    check = {
        "step": f"drill {args.fault}" + ("" if args.procedure == "C1" else f" ({args.procedure})"),
        "ok": result.passed,
        "detail": result.why,
        "what_to_do": "" if result.passed else "do not run unattended until this drill passes",
        "data": result.to_json(),
        "at": _now(),
    }
    problem = record_check(registry, args.bundle, check) if record is not None else ""
    if problem:
        warn(problem)
    return result


def _now() -> str:
    from datetime import datetime

    return datetime.now().isoformat(timespec="seconds")
