"""``smatui demo``: the paper's 14-trial campaign (and the validation lift) on the simulated rig."""

from __future__ import annotations

import sys
import time

from .common import EXIT_OK, arg, usage_errors


def add_parser(sub) -> None:
    demo = sub.add_parser("demo", help="run the paper's 14-trial campaign (and the validation lift) on the simulated rig")
    demo.add_argument("--sessions", default="sessions/demo", help="folder for the demo sessions (default sessions/demo)")
    demo.add_argument("--cycles", type=arg("cycles"), default=100)
    demo.add_argument("--jobs", type=arg("jobs"), default=2,
                      help="trials run side by side (default 2; more than the cores are capped at the core count)")
    demo.add_argument("--lift-cycles", type=arg("lift_cycles"), default=20,
                      help="cycles of each validation lift (default 20 to keep the demo short; the paper ran 50; 0 skips it)")
    demo.set_defaults(handler=cmd_demo)


def cmd_demo(args) -> int:
    from ..core.errors import InputError
    from ..procedures.demo import (
        DEMO_LIFT_BUNDLES,
        demo_folder,
        demo_jobs,
        demo_workers,
        run_demo_lifts,
        run_demo_trials,
    )
    from ..procedures.lift import LIFT_DEFAULTS

    with usage_errors(InputError):
        if args.cycles < 1:
            raise InputError("--cycles must be a positive whole number")
        folder = demo_folder(args.sessions)
    workers = demo_workers(args.jobs)
    if workers < args.jobs:
        print(f"note: --jobs {args.jobs} capped at the {workers} cores of this machine", file=sys.stderr)
    t0 = time.perf_counter()
    print(f"running {len(demo_jobs(folder, args.cycles))} trials of {args.cycles} cycles on the simulated rig "
          f"into {folder}/ ...", flush=True)
    for r in run_demo_trials(folder, args.cycles, args.jobs):
        print(f"  {r.bundle:>10}: {r.status}, {r.cycles} cycles")
    print(f"fatigue trials done in {time.perf_counter() - t0:.1f} s")
    if args.lift_cycles > 0:
        t0 = time.perf_counter()
        print(f"validation lift: {args.lift_cycles} C1 cycles at {LIFT_DEFAULTS['t_set_c']:g} degC with 50 g on "
              f"{', '.join(DEMO_LIFT_BUNDLES)} ...", flush=True)
        for r in run_demo_lifts(folder, args.lift_cycles):
            print(f"  {r.bundle:>10}: {r.status}, mean peak {r.mean_peak_mm:.1f} mm, "
                  f"{r.detected}/{r.frames} frames detected")
        print(f"validation lifts done in {time.perf_counter() - t0:.1f} s")
    print(f"next: smatui report {folder} --out {folder}/report")
    return EXIT_OK
