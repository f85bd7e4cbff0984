"""Command line: `smatui` starts the TUI; subcommands run the same procedures headless.

Errors a user can cause print one line (``smatui: error: ...``) and exit with status 2, writing nothing.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
from contextlib import contextmanager
from pathlib import Path

from . import __version__

DEFAULT_SESSIONS = "sessions"
EXIT_OK, EXIT_RUN_FAILED, EXIT_USAGE = 0, 1, 2


class UsageError(Exception):
    """Bad input: one line to stderr, exit 2."""


class OneLineParser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse prints usage + message; the lab's scripts want one line
        raise UsageError(f"{message} (see '{self.prog} --help')")


def _speed(value: str):
    if value == "max":
        return "max"
    try:
        speed = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--speed takes 'max' or a positive number, not '{value}'") from None
    if not speed > 0 or not math.isfinite(speed):
        raise argparse.ArgumentTypeError(f"--speed must be positive, not '{value}'")
    return speed


def _add_rig_args(p: argparse.ArgumentParser) -> None:
    from .rig.factory import RIG_KINDS

    p.add_argument("--rig", choices=RIG_KINDS, default="sim", help="rig backend (default: sim)")
    p.add_argument("--port", help="serial port of the board (--rig serial); found automatically when omitted")
    p.add_argument("--speed", type=_speed, default=None, help="simulated rig only: 'max' (default) or N times real time")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated rig and the random PWM (default 0)")
    p.add_argument("--sessions", default=DEFAULT_SESSIONS, help=f"folder for session files (default: {DEFAULT_SESSIONS}/)")
    p.add_argument("--channel", type=int, default=0, help="wire (channel) to drive (default 0)")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="smatui", description="SMA muscle fatigue bench: TUI and headless commands.")
    parser.add_argument("--version", action="version", version=f"smatui {__version__}")
    from .rig.factory import RIG_KINDS

    parser.add_argument("--rig", choices=RIG_KINDS, default="sim", help="rig backend for the TUI (default: sim)")
    parser.add_argument("--port", help="serial port for --rig serial")
    parser.add_argument("--sessions", default=DEFAULT_SESSIONS, help="session folder for the TUI")
    parser.add_argument("--speed", type=_speed, default=None, help="simulated rig speed for the TUI ('max' or N)")
    parser.add_argument("--camera", help="camera for the TUI's validation lift: device index or video file")
    sub = parser.add_subparsers(dest="command", parser_class=OneLineParser)

    run = sub.add_parser("run", help="run a fatigue trial (or the validation lift) headless")
    _add_rig_args(run)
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

    cal = sub.add_parser("calibrate", help="fit the thermal model from a random-PWM run or a CSV log")
    _add_rig_args(cal)
    cal.add_argument("--minutes", type=float, default=10.0, help="length of the random-PWM run (default 10)")
    cal.add_argument("--duty-max", type=float, default=0.6, help="highest random duty (default 0.6)")
    cal.add_argument("--switch-min", type=float, default=1.0, help="shortest hold of one duty level, s (default 1)")
    cal.add_argument("--switch-max", type=float, default=8.0, help="longest hold of one duty level, s (default 8)")
    cal.add_argument("--temp-limit", type=float, default=110.0, help="conservative limit during calibration, degC (default 110)")
    cal.add_argument("--method", choices=("output_error", "equation_error"), default="output_error")
    cal.add_argument("--from-csv", help="fit from a CSV log instead (t_s,temp_c,duty or the ezloophw logger format)")
    cal.add_argument("--wire", help="--from-csv with an ezloophw log that drove several wires: the wire to fit, e.g. limb0_fwd")
    cal.add_argument("--bundle", default="unregistered", help="bundle id; the fit is stored with a registered bundle")
    cal.add_argument("--session", help="session name for the recorded run")
    cal.add_argument("--save-model", help="also write the fitted model as JSON to this file")
    cal.add_argument("--json", action="store_true", help="print one JSON object with the fit")

    for register in _optional_commands():
        register(sub)
    return parser


def _optional_commands():
    """Subcommands that live beside their own code (analysis, importers, demo, vision)."""
    from . import campaign_cli
    from .analysis import commands as analysis_commands
    from .vision import calib_cli, track_cli

    return [analysis_commands.add_parsers, track_cli.add_parser, calib_cli.add_parser, campaign_cli.add_parser]


# --- helpers ---------------------------------------------------------------------------------------------
def make_clock(rig_kind: str, speed):
    from .control.clock import RealClock, ScaledClock, VirtualClock

    if rig_kind != "sim":
        if speed not in (None, 1.0):
            raise UsageError(f"--speed only applies to the simulated rig; the {rig_kind} rig runs in real time")
        return RealClock()
    if speed in (None, "max"):
        return VirtualClock()
    return ScaledClock(speed)


def open_rig_for(args, clock, **options):
    from .rig.base import RigError
    from .rig.factory import open_rig

    if args.rig == "sim" and getattr(args, "bundle", None):
        options.setdefault("bundle_key", args.bundle)  # each simulated bundle is its own physical draw
    try:
        return open_rig(args.rig, clock=clock, seed=args.seed, port=args.port, **options)
    except RigError as exc:
        raise UsageError(f"{exc}") from None


def load_model(args, rig, registry):
    from .control.model import ModelError, ThermalModel

    if args.model:
        try:
            doc = json.loads(Path(args.model).read_text())
            return ThermalModel.from_dict(doc), f"file:{args.model}"
        except (OSError, ValueError, KeyError) as exc:
            raise UsageError(f"cannot use model file {args.model}: {exc}") from None
    record = registry.get(args.bundle)
    if record is not None and record.model:
        try:
            return ThermalModel.from_dict(record.model), f"bundle:{args.bundle}"
        except ModelError as exc:
            raise UsageError(f"bundle {args.bundle}'s stored model is unusable ({exc}): recalibrate it") from None
    nominal = getattr(rig, "nominal_model", None)
    if nominal is not None:
        return nominal(args.channel), f"nominal:{rig.info.backend}"
    return ThermalModel.paper(), "paper"


def restore_sim_state(rig, record) -> None:
    """A simulated bundle continues from the fatigue it had at the end of its last session."""
    if record is not None and record.sim_state and hasattr(rig, "restore_bundle_state"):
        rig.restore_bundle_state(record.sim_state)


def sim_state_of(rig):
    export = getattr(rig, "export_bundle_state", None)
    return export() if export is not None else None


@contextmanager
def stop_on_signals(get_loop):
    """SIGINT and SIGTERM end the run at the next period (heaters off), instead of killing it mid-step."""
    def handler(signum, frame):
        loop = get_loop()
        if loop is not None:
            loop.request_stop(f"stopped by {signal.Signals(signum).name}")
        else:
            raise KeyboardInterrupt

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _print_json(doc: dict) -> None:
    print(json.dumps(doc, indent=2, allow_nan=False, default=str))


# --- commands --------------------------------------------------------------------------------------------
def cmd_run(args) -> int:
    from .procedures.fatigue import TrialError, TrialSpec, resolve_session_path, result_json, run_trial
    from .store.bundles import BundleRegistry
    from .store.session import SessionError

    if args.cycles is None:
        args.cycles = 50 if args.protocol == "lift" else 100
    spec = TrialSpec(controller=args.controller, t_set_c=args.t_set, cycles=args.cycles, bundle=args.bundle,
                     channel=args.channel, gamma=args.gamma, seed=args.seed, protocol=args.protocol,
                     hard_limit_c=args.hard_limit)
    sessions = Path(args.sessions)
    try:
        spec.validate()
        path = resolve_session_path(sessions, args.session, spec)
    except TrialError as exc:
        raise UsageError(f"{exc}") from None
    registry = BundleRegistry(sessions)
    if args.protocol == "lift":
        return cmd_run_lift(args, spec, path, registry)
    clock = make_clock(args.rig, args.speed)
    rig = open_rig_for(args, clock)
    holder: dict = {}
    try:
        model, source = load_model(args, rig, registry)
        try:
            spec.validate(rig.info.n_channels)
        except TrialError as exc:
            raise UsageError(f"{exc}") from None
        record = registry.get(args.bundle)
        restore_sim_state(rig, record)
        with stop_on_signals(lambda: holder.get("loop")):
            result, path = run_trial(spec, rig, clock, model, path, model_source=source,
                                     bundle_record=record.to_dict() if record else None,
                                     on_loop=lambda loop: holder.setdefault("loop", loop))
    finally:
        rig.close()
    try:
        registry.record_session(args.bundle, path, result.cycles_completed, spec.t_set_c, spec.protocol,
                                sim_state=sim_state_of(rig))
    except SessionError as exc:
        print(f"smatui: warning: {exc}", file=sys.stderr)
    doc = result_json(result, path, spec)
    if args.json:
        _print_json(doc)
    else:
        print(f"{result.status}: {result.reason}; {result.cycles_completed} cycles, {result.samples} samples, "
              f"max {doc['max_temp_c']} degC -> {path}")
    return EXIT_OK if result.status == "completed" else EXIT_RUN_FAILED


def cmd_run_lift(args, spec, path: Path, registry) -> int:
    """`smatui run --protocol lift ...` (called by the CLI after it validated the parameters)."""
    import numpy as np

    from .procedures.fatigue import result_json
    from .procedures.lift import run_lift

    clock = make_clock(args.rig, args.speed)
    options = {}
    if args.rig == "sim":
        from .rig.plant import LiftParams

        options["lift"] = LiftParams()
    rig = open_rig_for(args, clock, **options)
    holder: dict = {}
    try:
        model, source = load_model(args, rig, registry)
        record = registry.get(args.bundle)
        restore_sim_state(rig, record)
        if record is None or not record.sessions:
            print(f"smatui: warning: bundle {args.bundle} has no fatigue history here; the lift compares fatigued bundles",
                  file=sys.stderr)
        with stop_on_signals(lambda: holder.get("loop")):
            try:
                result, path, outcome = run_lift(
                    spec, rig, clock, model, path, camera=args.camera, camera_calib=getattr(args, "camera_calib", None),
                    model_source=source, bundle_record=record.to_dict() if record else None,
                    on_loop=lambda loop: holder.setdefault("loop", loop))
            except ValueError as exc:
                raise UsageError(str(exc)) from None
    finally:
        rig.close()
    registry.record_session(args.bundle, path, result.cycles_completed, spec.t_set_c, "lift", sim_state=sim_state_of(rig))
    doc = result_json(result, path, spec)
    doc["protocol"] = "lift"
    doc["tracking"] = {"frames": outcome.points, "detected": outcome.detected, "error": outcome.tracker_error,
                       "intrinsics_warning": outcome.intrinsics_warning}
    doc["peaks"] = outcome.peaks
    if outcome.intrinsics_warning and not args.json:
        print(f"warning: {outcome.intrinsics_warning}", file=sys.stderr)
    if args.json:
        _print_json(doc)
    else:
        finite = [p["peak_mm"] for p in outcome.peaks if p["peak_mm"] is not None]
        mean = f"{np.mean(finite):.1f} mm" if finite else "n/a"
        print(f"{result.status}: {result.reason}; {result.cycles_completed} lift cycles, mean peak displacement {mean}, "
              f"{outcome.detected}/{outcome.points} frames detected -> {path}")
    return 0 if result.status == "completed" else 1


def cmd_calibrate(args) -> int:
    from .control.calibration import CalibrationError
    from .control.generators import RandomPWMParams
    from .procedures.calibration import run_calibration
    from .store.bundles import BundleRegistry
    from .store.session import SessionError, check_plain_name, default_session_name

    if args.from_csv:
        import numpy as np

        from .analysis.importers import ImportFormatError, WireMappingError, read_calibration
        from .control.calibration import calibrate

        try:
            data = read_calibration(args.from_csv, wire=args.wire)
            dt = round(float(np.median(np.diff(data.t_s))), 3)
            fit = calibrate(data.temp_c, data.duty, dt_s=dt, method=args.method)
        except (CalibrationError, ImportFormatError, WireMappingError, ValueError, OSError) as exc:
            raise UsageError(f"{exc}") from None
        return _report_fit(args, fit, None, source=data)
    if not args.minutes > 0:
        raise UsageError("--minutes must be positive")
    try:
        params = RandomPWMParams(duration_s=args.minutes * 60.0, duty_max=args.duty_max, switch_min_s=args.switch_min,
                                 switch_max_s=args.switch_max, temp_limit_c=args.temp_limit)
        from .control.generators import RandomPWMGenerator

        RandomPWMGenerator(params)  # validates the ranges before anything is opened
        check_plain_name(args.bundle)
        name = args.session or default_session_name(args.bundle, "calibration", None)
        check_plain_name(name, "session name")
    except (ValueError, SessionError) as exc:
        raise UsageError(f"{exc}") from None
    path = Path(args.sessions) / f"{name}.h5"
    if path.exists():
        raise UsageError(f"session {path} already exists: choose another --session name")
    clock = make_clock(args.rig, args.speed)
    rig = open_rig_for(args, clock)
    holder: dict = {}
    try:
        with stop_on_signals(lambda: holder.get("loop")):
            fit, status, path = run_calibration(rig, clock, path, channel=args.channel, params=params, seed=args.seed,
                                                bundle=args.bundle, method=args.method,
                                                on_loop=lambda loop: holder.setdefault("loop", loop))
    except CalibrationError as exc:
        print(f"smatui: error: {exc} (run recorded in {path})", file=sys.stderr)
        return EXIT_RUN_FAILED
    finally:
        rig.close()
    if fit is None:
        print(f"smatui: calibration run ended '{status}' before it finished; see {path}", file=sys.stderr)
        return EXIT_RUN_FAILED
    registry = BundleRegistry(args.sessions)
    record = registry.get(args.bundle)
    if record is not None:
        record.model = {**fit.model.to_dict(), **fit.to_json(), "session": str(path)}
        record.state = "calibrated" if record.state in ("registered", "checked") else record.state
        registry.save(record)
    return _report_fit(args, fit, path)


def _report_fit(args, fit, path, source=None) -> int:
    doc = fit.to_json()
    if path is not None:
        doc["session"] = str(path)
    if source is not None:
        doc["source"] = {"file": args.from_csv, "format": source.source, "wire": source.wire, "channel": source.channel}
    if args.save_model:
        Path(args.save_model).write_text(json.dumps(doc, indent=2) + "\n")
    if args.json:
        _print_json(doc)
    else:
        print(f"T_amb {doc['t_amb_c']:.2f} degC  alpha1 {doc['alpha1']:.4f} /s  alpha2 {doc['alpha2']:.3f} degC/s  "
              f"(a1 {doc['a1']:.5f}, a2 {doc['a2']:.4f}, a3 {doc['a3']:.4f}, dt {doc['dt_s']} s)")
        print(f"held-out error: one-step {doc['one_step_rmse_c']:.3f} degC, free-run {doc['free_run_rmse_c']:.3f} degC "
              f"over {doc['test_samples']} of {doc['samples']} samples ({doc['method']} fit)")
    return EXIT_OK


def cmd_tui(args) -> int:
    from .tui.app import run_app

    return run_app(rig=args.rig, port=args.port, sessions=args.sessions, speed=args.speed, camera=args.camera)


COMMANDS = {"run": cmd_run, "calibrate": cmd_calibrate}


def main(argv: list[str] | None = None) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if args.command is None:
            return cmd_tui(args)
        handler = COMMANDS.get(args.command) or args.handler
        return handler(args)
    except UsageError as exc:
        print(f"smatui: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:
        return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
