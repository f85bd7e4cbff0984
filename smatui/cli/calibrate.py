"""``smatui calibrate``: fit the thermal model from a random-PWM run on the rig, or from a CSV log."""

from __future__ import annotations

import json
import sys
from pathlib import Path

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
    check_save_model,
    hold_bundle,
    print_json,
    stop_on_signals,
    usage_errors,
    warn,
)


def add_parser(sub) -> None:
    cal = sub.add_parser("calibrate", help="fit the thermal model from a random-PWM run or a CSV log")
    add_rig_args(cal)
    add_override_arg(cal)
    add_param(cal, "--minutes", "minutes")
    add_param(cal, "--duty-max", "duty_max")
    add_param(cal, "--switch-min", "switch_s", help="shortest hold of one duty level")
    add_param(cal, "--switch-max", "switch_s", default=8.0, help="longest hold of one duty level")
    add_param(
        cal,
        ("--temp-limit", "--ceiling-c"),
        "temp_limit_c",
        dest="temp_limit",
        help="ceiling the calibration run holds the wire under; calibrate up to about the T_SET you will run, "
        "or the model is extrapolated there",
    )
    add_param(cal, "--room-temp-c", "room_temp_c", default_text="the samples before heating")
    cal.add_argument("--method", choices=("output_error", "equation_error"), default="output_error")
    cal.add_argument("--from-csv", help="fit from a CSV log instead (t_s,temp_c,duty or the ezloophw logger format)")
    cal.add_argument(
        "--wire", help="--from-csv with an ezloophw log that drove several wires: the wire to fit, e.g. limb0_fwd"
    )
    cal.add_argument("--bundle", default="unregistered", help="bundle id; the fit is stored with a registered bundle")
    cal.add_argument("--session", help="session name for the recorded run")
    cal.add_argument("--save-model", help="also write the fitted model as JSON to this file")
    cal.add_argument("--json", action="store_true", help="print one JSON object with the fit")
    cal.set_defaults(handler=cmd_calibrate)


def cmd_calibrate(args) -> int:
    from ..store.bundles import BundleRegistry

    check_save_model(args.save_model)  # before a run of many minutes, not after it
    if args.from_csv:
        return _calibrate_from_csv(args)
    params, path = _run_params(args)
    registry = BundleRegistry(args.sessions)
    with hold_bundle(registry, args.bundle) as held:
        plan, clock, rig = _open(args, registry)
        try:
            ran = _session_run(args, registry, plan, rig, clock, params, path, held)
        finally:
            rig.close()
        if ran is None:  # the fit failed: said on stderr, the run is recorded
            return EXIT_RUN_FAILED
        fit, status, path = ran
        if fit is None:
            print(f"smatui: calibration run ended '{status}' before it finished; see {path}", file=sys.stderr)
            return EXIT_RUN_FAILED
        _store_fit(args, registry, plan, fit, path)
    return _report_fit(args, fit, path)


def _run_params(args):
    """The random-PWM run's parameters and its session path, checked before anything is opened."""
    from ..control.generators import RandomPWMGenerator, RandomPWMParams
    from ..store.session import SessionError, check_plain_name, default_session_name

    with usage_errors(ValueError, SessionError):
        params = RandomPWMParams(
            duration_s=args.minutes * 60.0,
            duty_max=args.duty_max,
            switch_min_s=args.switch_min,
            switch_max_s=args.switch_max,
            temp_limit_c=args.temp_limit,
        )
        RandomPWMGenerator(params)  # validates the ranges before anything is opened
        check_plain_name(args.bundle)
        name = args.session or default_session_name(args.bundle, "calibration", None)
        check_plain_name(name, "session name")
    check_folder(args.sessions)
    path = Path(args.sessions) / f"{name}.h5"
    if path.exists():
        raise UsageError(f"session {path} already exists: choose another --session name")
    return params, path


def _open(args, registry):
    """The run service's interlock (refused: exit 2 before any port is opened), then clock and rig."""
    from ..procedures import bench
    from ..procedures.interlocks import InterlockError, parse_override
    from ..procedures.run_service import prepare_heating
    from ..store.session import SessionError

    with usage_errors(bench.BenchError, SessionError, InterlockError):  # a corrupt registry: before any heat
        override = parse_override(args.override) if args.override else None
        plan = prepare_heating(args.bundle, registry, rig_kind=args.rig, override=override)
        if plan.refusal is not None:
            raise InterlockError(plan.refusal)
        clock = bench.make_clock(args.rig, args.speed)
        rig = bench.open_rig(args.rig, clock, seed=args.seed, port=args.port, bundle=args.bundle)
    return plan, clock, rig


def _session_run(args, registry, plan, rig, clock, params, path, held):
    """The run in the run service's ``BundleSession``, as the TUI's: the bundle's simulated wires go on with the
    fatigue they had, and a run that finished is recorded in a registered bundle's history with their aging."""
    from ..procedures.run_service import BundleSession

    session = BundleSession(registry, rig, args.bundle, record=plan.record, hold=held)
    with session.on_rig():
        ran = _record_run(args, plan, rig, clock, params, path)
        problem = session.record_calibration(path) if ran is not None and ran[0] is not None else ""
    if problem:  # the session file is safe; only the registry entry is missing
        warn(problem)
    return ran


def _record_run(args, plan, rig, clock, params, path):
    """The random-PWM run on the open rig, announced first: (fit or None, run status, session path), or None
    when the fit failed (said on stderr; the run is recorded)."""
    from ..core.errors import CalibrationError
    from ..procedures.calibration import run_calibration
    from ..rig.base import RigError
    from ..store.folder import expected_session_bytes
    from ..store.session import SessionError

    holder = LoopHolder()
    try:
        if not 0 <= args.channel < rig.info.n_channels:
            raise UsageError(
                f"channel {args.channel} does not exist: this rig has channels 0-{rig.info.n_channels - 1}"
            )
        check_folder(args.sessions, expected_session_bytes(int(params.duration_s / 0.2) + 1, rig.info.n_channels))
        announce(
            f"calibration of bundle {args.bundle} on channel {args.channel}: random duty up to "
            f"{args.duty_max:g} for {args.minutes:g} min, held under {args.temp_limit:g} degC, "
            f"on the {args.rig} rig",
            Interlock(plan.session_metadata, plan.interlock_warning),
        )
        with stop_on_signals(holder):
            ran = run_calibration(
                rig,
                clock,
                path,
                channel=args.channel,
                params=params,
                seed=args.seed,
                bundle=args.bundle,
                method=args.method,
                listener=holder,
                room_temp_c=args.room_temp_c,
                extra_metadata=plan.session_metadata or None,
            )
        if ran[0] is None and holder.loop is not None and holder.loop.result.reason:  # what ended it, and what to do
            print(f"smatui: {holder.loop.result.reason}", file=sys.stderr)
        if holder.loop is not None:
            alarm_after_run(rig, clock, holder.loop.result)
        return ran
    except (RigError, SessionError) as exc:  # refused before the loop heated anything
        raise UsageError(str(exc)) from None
    except CalibrationError as exc:
        print(f"smatui: error: {exc} (run recorded in {path})", file=sys.stderr)
        return None


def _store_fit(args, registry, plan, fit, path) -> None:
    """An accepted fit becomes a registered bundle's model; a refused one is kept in the session only."""
    from ..core.errors import CalibrationError
    from ..procedures import bench
    from ..store.session import SessionError

    if plan.record is not None and fit.accepted:
        try:
            bench.accept_calibration(registry, args.bundle, fit, path, args.channel)
        except (CalibrationError, SessionError) as exc:
            warn(f"not stored with bundle {args.bundle}: {exc}")


def _calibrate_from_csv(args) -> int:
    import numpy as np

    from ..analysis.importers import ImportFormatError, WireMappingError, read_calibration
    from ..control.calibration import calibrate
    from ..core.errors import CalibrationError

    with usage_errors(CalibrationError, ImportFormatError, WireMappingError, ValueError, OSError):
        data = read_calibration(args.from_csv, wire=args.wire)
        dt = round(float(np.median(np.diff(data.t_s))), 3)
        fit = calibrate(data.temp_c, data.duty, dt_s=dt, method=args.method, room_temp_c=args.room_temp_c)
    return _report_fit(args, fit, None, source=data)


def _report_fit(args, fit, path, source=None) -> int:
    doc = fit.to_json()
    if path is not None:
        doc["session"] = str(path)
    if source is not None:
        doc["source"] = {"file": args.from_csv, "format": source.source, "wire": source.wire, "channel": source.channel}
    refused = fit.refusal()
    if args.save_model and not refused:  # a refused model is never written where a run could pick it up
        try:
            Path(args.save_model).write_text(json.dumps(doc, indent=2) + "\n")
        except OSError as exc:
            print(f"smatui: error: cannot write --save-model {args.save_model}: {exc.strerror or exc}", file=sys.stderr)
            return EXIT_RUN_FAILED
    if args.json:
        print_json(doc)
    else:
        print(
            f"T_amb {doc['t_amb_c']:.2f} degC  alpha1 {doc['alpha1']:.4f} /s  alpha2 {doc['alpha2']:.3f} degC/s  "
            f"(a1 {doc['a1']:.5f}, a2 {doc['a2']:.4f}, a3 {doc['a3']:.4f}, dt {doc['dt_s']} s)"
        )
        print(
            f"held-out error: one-step {doc['one_step_rmse_c']:.3f} degC, free-run {doc['free_run_rmse_c']:.3f} degC "
            f"over {doc['test_samples']} of {doc['samples']} samples ({doc['method']} fit)"
        )
        print(
            f"while heating: free-run {_fmt_c(doc['free_run_rmse_heating_c'])}; peaks: median error "
            f"{_fmt_c(doc['peak_error_c'])}, worst underprediction {_fmt_c(doc['peak_underprediction_c'])} "
            f"over {doc['peaks_scored']} peaks; hottest sample {doc['t_max_seen_c']:.1f} degC"
        )
    if refused:
        print(f"smatui: error: {refused}", file=sys.stderr)
        return EXIT_RUN_FAILED
    return EXIT_OK


def _fmt_c(x) -> str:
    return "n/a" if x is None else f"{x:.2f} degC"
