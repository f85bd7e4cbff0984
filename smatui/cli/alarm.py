"""The uncommanded-heat alarm of ``smatui run`` and ``smatui calibrate``, and ``smatui clear-faults``.

A run that ended as ``uncommanded_heat`` (or as ``overtemp`` with the wire still heating after every duty went to
0) says "cut the heater supply now" on stderr at once, and again every 2 s while it watches the rig, until every
wire is back near the room (control/heat_alarm.py; bounded: 10 minutes, or Ctrl+C). ``--json`` output is not
touched: the alarm is stderr only. The board's temperature latches are released only by the operator, with
``smatui clear-faults --release-temperature-latches``, and only once every wire reads near the room.
"""

from __future__ import annotations

import sys

from .common import EXIT_OK, EXIT_RUN_FAILED, add_rig_args, usage_errors


def say(line: str) -> None:
    print(f"smatui: {line}", file=sys.stderr, flush=True)


def alarm_after_run(rig, clock, result) -> bool:
    """The alarm when the run ended with uncommanded heat; True when it did (the run has failed)."""
    from ..control.heat_alarm import alarm_until_cool, confirm_after_overtemp, uncommanded_fault

    message = uncommanded_fault(result.events)
    if message is None and any(kind == "overtemp" for _, kind, _ in result.events):
        fault = confirm_after_overtemp(rig, clock)  # a MOSFET stuck on the run's own wire keeps heating it
        if fault is not None:
            message = fault.text
            result.reason = f"{result.reason}; then {message}"
    if message is None:
        return False
    say(message)
    alarm_until_cool(rig, clock, say, room_c=getattr(result, "room_c", None))
    return True


def add_parser(sub) -> None:
    p = sub.add_parser(
        "clear-faults",
        help="clear the board's latched faults; with --release-temperature-latches also its over-temperature and "
        "uncommanded-heat latches, once every wire reads near the room",
    )
    add_rig_args(p)
    p.add_argument(
        "--release-temperature-latches",
        action="store_true",
        help="the operator's acknowledgement: release the over-temperature and uncommanded-heat latches (refused "
        "while a wire reads more than 5 degC above the room)",
    )
    p.set_defaults(handler=cmd_clear_faults)


def cmd_clear_faults(args) -> int:
    from ..control.heat_alarm import release_latches
    from ..procedures import bench
    from ..rig.base import RigError
    from ..rig.capabilities import ClearsFaults

    with usage_errors(bench.BenchError, RigError):
        clock = bench.make_clock(args.rig, args.speed)
        rig = bench.open_rig(args.rig, clock, seed=args.seed, port=args.port)
    try:
        if args.release_temperature_latches:
            refusal = release_latches(rig)
            if refusal is not None:
                say(refusal)
                return EXIT_RUN_FAILED
            print("latches released: the board may heat again after the next command")
        else:
            if isinstance(rig, ClearsFaults):
                rig.clear_faults()
            print("link faults cleared (the temperature latches stay: --release-temperature-latches)")
    except RigError as exc:
        say(f"error: {exc}")
        return EXIT_RUN_FAILED
    finally:
        rig.close()
    return EXIT_OK
