"""``smatui tare``: set the load cell's zero on the rig with the limb unloaded (procedures/tare.py).

Exit status 0 tared (a zero that moved far is tared and warned about on stderr), 2 refused or no rig: one line on
stderr saying what to do, nothing changed, nothing heated.
"""

from __future__ import annotations

from .common import EXIT_OK, add_rig_args, print_json, usage_errors, warn


def add_parser(sub) -> None:
    p = sub.add_parser(
        "tare",
        help="zero the load cell with the limb unloaded (the board keeps it in its EEPROM)",
        description="Zero the load cell: heaters off, refused while a wire is warm or the force wanders; the "
        "board stores the tare in its EEPROM for every later run, the simulated rig for this process only.",
    )
    add_rig_args(p)  # --channel, --sessions and --speed change nothing here; kept for the same options everywhere
    p.add_argument("--json", action="store_true", help="print one JSON object with what was measured")
    p.set_defaults(handler=cmd_tare)


def cmd_tare(args) -> int:
    from ..procedures import bench
    from ..procedures.tare import TareError, tare_load_cell
    from ..rig.base import RigError

    with usage_errors(bench.BenchError):
        clock = bench.make_clock(args.rig, args.speed)
        rig = bench.open_rig(args.rig, clock, seed=args.seed, port=args.port)
    try:
        with usage_errors(TareError, RigError):
            result = tare_load_cell(rig)
    finally:
        rig.close()
    if result.warning:
        warn(result.warning)
    if args.json:
        print_json(result.to_json())
    else:
        print(result.line())
    return EXIT_OK
