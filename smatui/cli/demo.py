"""``smatui demo``: the paper's 14-trial campaign (and the validation lift) on the simulated rig, with the
simulated plant's own long-life curve beside the measured one."""

from __future__ import annotations

import contextlib
import sys
import time

from .common import EXIT_OK, add_param, print_json, usage_errors


def add_parser(sub) -> None:
    demo = sub.add_parser(
        "demo", help="run the paper's 14-trial campaign (and the validation lift) on the simulated rig"
    )
    demo.add_argument(
        "--sessions", default="sessions/demo", help="folder for the demo sessions (default sessions/demo)"
    )
    add_param(demo, "--cycles", "cycles", help="heating cycles of each trial")
    add_param(demo, "--jobs", "jobs", help="trials run side by side; more than the cores are capped at the core count")
    add_param(
        demo,
        "--lift-cycles",
        "lift_cycles",
        default=20,
        default_text="20 to keep the demo short, the paper ran 50",
        help="cycles of each validation lift; 0 skips it",
    )
    demo.add_argument("--no-lift", action="store_true", help="skip the validation lift")
    add_param(
        demo,
        "--seed",
        "seed",
        default=None,
        default_text="the historical draws",
        help="draw the campaign's bundles and noise from this seed",
    )
    demo.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object: sessions, recommended_c, recommended_ci_c, plant_recommended_c",
    )
    demo.set_defaults(handler=cmd_demo)


def cmd_demo(args) -> int:
    from ..core.errors import InputError
    from ..procedures.demo import demo_folder, demo_workers

    with usage_errors(InputError):  # --cycles, --seed: their ranges are checked by the parser (core.limits)
        folder = demo_folder(args.sessions)
    workers = demo_workers(args.jobs)
    if workers < args.jobs:
        print(f"note: --jobs {args.jobs} capped at the {workers} cores of this machine", file=sys.stderr)
    # With --json only the object goes to stdout; the progress lines and the table go to stderr.
    with contextlib.redirect_stdout(sys.stderr) if args.json else contextlib.nullcontext():
        sessions, comparison = _run(args, folder)
    if args.json:
        ci = comparison.recommended_ci_c
        print_json(
            {
                "sessions": sessions,
                "seed": args.seed,
                "recommended_c": comparison.recommended_c,
                "recommended_ci_c": list(ci) if ci else None,
                "plant_recommended_c": comparison.plant_recommended_c,
                "message": comparison.message,
                **comparison.to_json(),
            }
        )
    return EXIT_OK


def _run(args, folder):
    from ..procedures.demo import DEMO_LIFT_BUNDLES, analyse_demo, demo_jobs, run_demo_lifts, run_demo_trials
    from ..procedures.lift import LIFT_DEFAULTS

    t0 = time.perf_counter()
    seed = "" if args.seed is None else f" (seed {args.seed})"
    print(
        f"running {len(demo_jobs(folder, args.cycles))} trials of {args.cycles} cycles on the simulated rig{seed} "
        f"into {folder}/ ...",
        flush=True,
    )
    trials = run_demo_trials(folder, args.cycles, args.jobs, seed=args.seed)
    for r in trials:
        print(f"  {r.bundle:>10}: {r.status}, {r.cycles} cycles")
    print(f"fatigue trials done in {time.perf_counter() - t0:.1f} s")
    comparison = analyse_demo(trials)
    print(plant_table(comparison))
    if args.lift_cycles > 0 and not args.no_lift:
        t0 = time.perf_counter()
        print(
            f"validation lift: {args.lift_cycles} C1 cycles at {LIFT_DEFAULTS['t_set_c']:g} degC with 50 g on "
            f"{', '.join(DEMO_LIFT_BUNDLES)} ...",
            flush=True,
        )
        for lift in run_demo_lifts(folder, args.lift_cycles, seed=args.seed):
            print(
                f"  {lift.bundle:>10}: {lift.status}, mean peak {lift.mean_peak_mm:.1f} mm, "
                f"{lift.detected}/{lift.frames} frames detected"
            )
        print(f"validation lifts done in {time.perf_counter() - t0:.1f} s")
    print(f"next: smatui report {folder} --out {folder}/report")
    return [r.session for r in trials], comparison


def plant_table(cmp) -> str:
    """The simulated plant's own long-life force beside the measured one, and both answers."""
    lines = [
        "",
        "Long-life force F_inf: the simulated plant's own (noise-free) against the measured",
        f"{'Gen':<4} {'T_SET C':>7} {'plant N':>8} {'measured N [95% CI]':>26}",
    ]
    for r in sorted(cmp.rows, key=lambda r: (r.controller, r.t_set_c)):
        meas = "no fit" if r.measured_f_inf_n is None else f"{r.measured_f_inf_n:.3f}"
        if r.measured_f_inf_n is not None and r.measured_ci_n:
            meas += f" [{r.measured_ci_n[0]:.3f}, {r.measured_ci_n[1]:.3f}]"
        lines.append(
            f"{r.controller:<4} {r.t_set_c:>7g} {r.plant_f_inf_n:>8.3f} {meas:>26}" + ("  suspect" if r.suspect else "")
        )
    ci = cmp.recommended_ci_c
    rec = (
        "none"
        if cmp.recommended_c is None
        else f"{cmp.recommended_c:g} degC" + (f" [{ci[0]:g}, {ci[1]:g}]" if ci else "")
    )
    plant = "none" if cmp.plant_recommended_c is None else f"{cmp.plant_recommended_c:g} degC"
    lines += [
        f"recommended from the measurements: {rec}; the plant's own curve by the same rule: {plant}",
        f"  {cmp.message}",
        "",
    ]
    return "\n".join(lines)
