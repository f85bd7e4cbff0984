"""``smatui import timeseries|ezloophw``: bring a lab's existing logs in as sessions."""

from __future__ import annotations

import sys

from .common import EXIT_OK, add_param, usage_errors


def add_parser(sub) -> None:
    imp = sub.add_parser("import", help="bring a lab's existing logs in as sessions")
    kinds = imp.add_subparsers(dest="kind", required=True)
    ts = kinds.add_parser("timeseries", help="CSV t_s,temp_c,force_n,duty[,duty_nominal,cycle]")
    ts.add_argument("file")
    ts.add_argument("--controller", required=True, choices=("C1", "C2"))
    add_param(ts, "--t-set", "t_set_c", default=None, required=True, help="T_SET of the log")
    ts.add_argument("--bundle", required=True)
    ts.add_argument("--sessions", default="sessions")
    ts.add_argument("--session", help="session name (default: bundle, controller, T_SET and time)")
    ts.set_defaults(handler=cmd_import_timeseries)
    ez = kinds.add_parser("ezloophw", help="the lab's ezloophw logger CSV: one session per driven wire")
    ez.add_argument("file")
    ez.add_argument(
        "--map", default="", help="override the detected thermocouples, e.g. limb0_fwd=MCPtemp_1,limb1_fwd=2"
    )
    ez.add_argument("--controller", default="imported", help="generator that drove the log, if it was C1 or C2")
    add_param(ez, "--t-set", "t_set_c", default=None, default_text="its temp_limit column", help="T_SET of the log")
    ez.add_argument("--bundle", help="bundle id prefix (default: the file name)")
    ez.add_argument("--sessions", default="sessions")
    ez.set_defaults(handler=cmd_import_ezloophw)


def cmd_import_timeseries(args) -> int:
    from ..analysis.commands import import_timeseries
    from ..core.errors import InputError

    with usage_errors(InputError):
        done = import_timeseries(
            args.file,
            controller=args.controller,
            t_set_c=args.t_set,
            bundle=args.bundle,
            sessions=args.sessions,
            session=args.session,
        )
    print(f"imported {done.samples} samples, {done.cycles} cycles ({done.cycle_source}) -> {done.path}")
    return EXIT_OK


def cmd_import_ezloophw(args) -> int:
    from ..analysis.commands import import_ezloophw
    from ..core.errors import InputError

    with usage_errors(InputError):
        done, warnings = import_ezloophw(
            args.file,
            sessions=args.sessions,
            mapping=args.map,
            controller=args.controller,
            t_set_c=args.t_set,
            bundle=args.bundle,
        )
    for s in done:
        print(f"{s.wire}: thermocouple {s.temp_column} ({s.mapping}); {s.samples} samples -> {s.path}")
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    return EXIT_OK
