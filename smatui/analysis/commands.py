"""CLI subcommands of the analysis: `report`, `import timeseries|ezloophw`, `demo`."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ..store.session import SessionError, SessionWriter, check_plain_name, default_session_name



def add_parsers(sub) -> None:
    rep = sub.add_parser("report", help="fit decays and recommend the maximum-life temperature")
    rep.add_argument("paths", nargs="*", help="session files or folders")
    rep.add_argument("--csv", help="per-cycle CSV (controller,t_set_c,cycle,f_max_n[,bundle]) instead of sessions")
    rep.add_argument("--json", action="store_true", help="print one JSON object")
    rep.add_argument("--out", help="write report.md and PNG figures into this folder")
    rep.add_argument("--selection", choices=("rmse", "aicc"), default="rmse",
                     help="single vs double exponential: lower RMSE (the paper's rule, default) or lower AICc")
    rep.add_argument("--rule", choices=("curve", "paper"), default="curve",
                     help="maximum-life temperature: one robust curve over all trials (default) or the paper's "
                          "lowest inflection per generator")
    rep.set_defaults(handler=cmd_report)

    imp = sub.add_parser("import", help="bring a lab's existing logs in as sessions")
    kinds = imp.add_subparsers(dest="kind", required=True)
    ts = kinds.add_parser("timeseries", help="CSV t_s,temp_c,force_n,duty[,duty_nominal,cycle]")
    ts.add_argument("file")
    ts.add_argument("--controller", required=True, choices=("C1", "C2"))
    ts.add_argument("--t-set", type=float, required=True)
    ts.add_argument("--bundle", required=True)
    ts.add_argument("--sessions", default="sessions")
    ts.add_argument("--session", help="session name (default: bundle, controller, T_SET and time)")
    ts.set_defaults(handler=cmd_import_timeseries)
    ez = kinds.add_parser("ezloophw", help="the lab's ezloophw logger CSV: one session per driven wire")
    ez.add_argument("file")
    ez.add_argument("--map", default="", help="override the detected thermocouples, e.g. limb0_fwd=MCPtemp_1,limb1_fwd=2")
    ez.add_argument("--controller", default="imported", help="generator that drove the log, if it was C1 or C2")
    ez.add_argument("--t-set", type=float, help="T_SET of the log (default: its temp_limit column)")
    ez.add_argument("--bundle", help="bundle id prefix (default: the file name)")
    ez.add_argument("--sessions", default="sessions")
    ez.set_defaults(handler=cmd_import_ezloophw)

    demo = sub.add_parser("demo", help="run the paper's 14-trial campaign (and the validation lift) on the simulated rig")
    demo.add_argument("--sessions", default="sessions/demo", help="folder for the demo sessions (default sessions/demo)")
    demo.add_argument("--cycles", type=int, default=100)
    demo.add_argument("--jobs", type=int, default=2, help="trials run side by side (default 2)")
    demo.add_argument("--lift-cycles", type=int, default=20,
                      help="cycles of each validation lift (default 20 to keep the demo short; the paper ran 50; 0 skips it)")
    demo.add_argument("--no-lift", action="store_true", help="skip the validation lift")
    demo.add_argument("--seed", type=int, help="draw the campaign's bundles and noise from this seed "
                                               "(default: the historical draws)")
    demo.add_argument("--json", action="store_true",
                      help="print one JSON object: sessions, recommended_c, recommended_ci_c, plant_recommended_c")
    demo.set_defaults(handler=cmd_demo)


def _fail(msg: str):
    from ..cli import UsageError

    raise UsageError(msg)


# --- report -------------------------------------------------------------------------------------------
def cmd_report(args) -> int:
    from .importers.common import ImportFormatError
    from .report import analyse, render_text, to_json, write_report
    from .sessions import load_trials

    skipped, others = [], []
    try:
        if args.csv:
            from .importers.percycle import read_percycle_csv

            trials = read_percycle_csv(args.csv)
        elif args.paths:
            trials, skipped, others = load_trials(args.paths, protocols=("fatigue",))
        else:
            _fail("name session files or folders, or --csv FILE")
    except (ImportFormatError, SessionError, ValueError) as exc:
        _fail(str(exc))
    if not trials and not any(s.meta("protocol") == "lift" for s in others):
        _fail("no fatigue sessions found in " + ", ".join(args.paths or [args.csv]))
    report = analyse(trials, selection=args.selection, rule=getattr(args, "rule", "curve"))
    lift = _lift_comparison(others, report)
    doc = to_json(report)
    if lift is not None:
        doc["lift"] = lift.to_json()
    if skipped:
        doc["skipped"] = [{"path": s.path, "why": s.why} for s in skipped]
    if args.out:
        written = write_report(report, args.out)
        if lift is not None:
            written += lift.write(Path(args.out), report)
        doc["files"] = [str(p) for p in written]
    if args.json:
        print(json.dumps(doc, indent=2, allow_nan=False))
    else:
        print(render_text(report))
        if lift is not None:
            print()
            print(lift.render_text())
        for s in skipped:
            print(f"skipped {s.path}: {s.why}", file=sys.stderr)
        if args.out:
            print(f"report written to {Path(args.out) / 'report.md'}")
    return 0


def _lift_comparison(sessions, report):
    lifts = [s for s in sessions if s.meta("protocol") == "lift"]
    if not lifts:
        return None
    from .lift import compare_lifts

    return compare_lifts(lifts, report)


# --- importers ----------------------------------------------------------------------------------------
def write_imported_session(path: Path, series, metadata: dict, tags: dict | None = None) -> int:
    """One session from an imported time series (single wire as channel 0); returns the rows written."""
    n = len(series.t_s)
    nominal = series.duty_nominal if series.duty_nominal is not None else series.duty
    extra = {"tags": [("t_s", "<f8"), ("tag_id", "<i4"), ("x_px", "<f4"), ("y_px", "<f4")]} if tags else None
    with SessionWriter(path, n_channels=1, metadata=metadata, extra_series=extra) as w:
        for k in range(n):
            temp = float(series.temp_c[k])
            w.append_sample(
                float(series.t_s[k]), (temp,), float(series.force_n[k]), float(nominal[k]), float(series.duty[k]),
                int(series.duty[k] < nominal[k] - 1e-9), int(series.cycle[k]), int(series.phase[k]), 0.0,
                (0x01 if not np.isfinite(temp) else 0,), 0, k,
            )
        for tag_id, (xs, ys) in (tags or {}).items():
            for k in range(n):  # every row, so missed detections stay in the record as NaN
                w.append_series("tags", (float(series.t_s[k]), int(tag_id), float(xs[k]), float(ys[k])))
        w.event(float(series.t_s[-1]), "imported", f"from {metadata['source']['file']}")
    return n


def _new_session_path(sessions: str, name: str) -> Path:
    try:
        check_plain_name(name, "session name")
    except SessionError as exc:
        _fail(str(exc))
    path = Path(sessions) / f"{name}.h5"
    if path.exists():
        _fail(f"session {path} already exists: choose another --session name")
    return path


def cmd_import_timeseries(args) -> int:
    from .importers import ImportFormatError, read_timeseries_csv

    try:
        check_plain_name(args.bundle)
        series = read_timeseries_csv(args.file)
    except (ImportFormatError, SessionError, OSError) as exc:
        _fail(str(exc))
    path = _new_session_path(args.sessions, args.session or default_session_name(args.bundle, f"import_{args.controller}", args.t_set))
    meta = {"protocol": "fatigue", "controller": args.controller, "t_set_c": args.t_set, "bundle_id": args.bundle,
            "bundle": {"id": args.bundle}, "channel": 0,
            "source": {"format": "timeseries-csv", "file": str(Path(args.file).resolve()), "cycles": series.cycle_source}}
    n = write_imported_session(path, series, meta)
    print(f"imported {n} samples, {int(series.cycle.max())} cycles ({series.cycle_source}) -> {path}")
    return 0


def cmd_import_ezloophw(args) -> int:
    from .importers import ImportFormatError, WireMappingError, parse_mapping, read_ezloophw

    try:
        mapping = parse_mapping(args.map) if args.map else None
        log = read_ezloophw(args.file)
        wires = log.wire_series(mapping)
    except (ImportFormatError, WireMappingError, OSError) as exc:
        _fail(str(exc))
    if not wires:
        _fail(f"{args.file}: no wire was driven in this log, nothing to import")
    prefix = args.bundle or "".join(c if c.isalnum() or c in "_-." else "_" for c in Path(args.file).stem)
    planned = []
    for wire in wires:
        name = f"{prefix}_{wire.wire}"
        planned.append((wire, _new_session_path(args.sessions, name), name))  # check all before writing any
    for wire, path, name in planned:
        series = wire.to_timeseries()
        limit = args.t_set
        if limit is None and wire.temp_limit_c is not None and np.isfinite(wire.temp_limit_c).any():
            limit = float(np.nanmax(wire.temp_limit_c))
        meta = {"protocol": "fatigue" if args.controller in ("C1", "C2") else "imported", "controller": args.controller,
                "t_set_c": limit, "bundle_id": name, "bundle": {"id": name}, "channel": 0,
                "ctrl_params": wire.params, "logger_started": wire.started,
                "source": {"format": "ezloophw", "file": str(Path(args.file).resolve()), "wire": wire.wire,
                           "pwm_column": wire.pwm_column, "temp_column": wire.temp_column,
                           "mapping": {"source": wire.mapping.source, "score": _finite(wire.mapping.score),
                                       "lag_s": _finite(wire.mapping.lag_s)}}}
        n = write_imported_session(path, series, meta, tags=wire.tags)
        how = "given" if wire.mapping.source == "override" else f"detected, score {wire.mapping.score:.1f}"
        print(f"{wire.wire}: thermocouple {wire.temp_column} ({how}); {n} samples -> {path}")
    for w in log.warnings:
        print(f"warning: {w}", file=sys.stderr)
    return 0


def _finite(x: float):
    return None if x is None or not np.isfinite(x) else float(x)


# --- demo ---------------------------------------------------------------------------------------------
def cmd_demo(args) -> int:
    import contextlib

    if args.cycles < 1:
        _fail("--cycles must be a positive whole number")
    if args.seed is not None and args.seed < 0:
        _fail("--seed must be a whole number >= 0")
    folder = Path(args.sessions)
    if folder.exists() and any(folder.glob("*.h5")):
        _fail(f"{folder} already holds sessions: choose an empty folder with --sessions")
    folder.mkdir(parents=True, exist_ok=True)
    # With --json only the object goes to stdout; the progress lines go to stderr.
    with contextlib.redirect_stdout(sys.stderr) if args.json else contextlib.nullcontext():
        sessions, comparison = _run_demo(args, folder)
    if args.json:
        doc = {"sessions": sessions, "seed": args.seed, "recommended_c": comparison.recommended_c,
               "recommended_ci_c": list(comparison.recommended_ci_c) if comparison.recommended_ci_c else None,
               "plant_recommended_c": comparison.plant_recommended_c, "message": comparison.message,
               **comparison.to_json()}
        print(json.dumps(doc, indent=2, allow_nan=False))
    return 0


def _run_demo(args, folder: Path):
    import time

    from ..procedures.demo import campaign_jobs, compare_with_plant, run_campaign
    from ..store.bundles import BundleRecord, BundleRegistry
    from .report import analyse
    from .sessions import load_trials

    jobs = campaign_jobs(folder, args.cycles, args.seed)
    t0 = time.perf_counter()
    seed = "" if args.seed is None else f" (seed {args.seed})"
    print(f"running {len(jobs)} trials of {args.cycles} cycles on the simulated rig{seed} into {folder}/ ...", flush=True)
    results = run_campaign(jobs, args.jobs)
    registry = BundleRegistry(folder)
    for r in results:
        registry.save(BundleRecord(id=r["bundle"], state="fatigued", sessions=[r["session"]], cycles_done=r["cycles"],
                                   highest_t_set_c=r["t_set_c"], sim_state=r["sim_state"],
                                   notes=f"demo: {r['controller']} at {r['t_set_c']:g} degC"))
        print(f"  {r['bundle']:>10}: {r['status']}, {r['cycles']} cycles")
    print(f"fatigue trials done in {time.perf_counter() - t0:.1f} s")
    trials, _skipped, _others = load_trials([r["session"] for r in results], protocols=("fatigue",))
    comparison = compare_with_plant(analyse(trials))
    print(_plant_table(comparison))
    if args.lift_cycles > 0 and not args.no_lift:
        from ..procedures.lift import demo_lifts

        demo_lifts(folder, registry, ["D-C1-140", "D-C1-230"], args.lift_cycles, draw_seed=args.seed)
    print(f"next: smatui report {folder} --out {folder}/report")
    return [r["session"] for r in results], comparison


def _plant_table(cmp) -> str:
    """The simulated plant's own long-life force beside the measured one, and both answers."""
    lines = ["", "Long-life force F_inf: the simulated plant's own (noise-free) against the measured",
             f"{'Gen':<4} {'T_SET C':>7} {'plant N':>8} {'measured N [95% CI]':>26}"]
    for r in sorted(cmp.rows, key=lambda r: (r.controller, r.t_set_c)):
        meas = "no fit" if r.measured_f_inf_n is None else (
            f"{r.measured_f_inf_n:.3f}" + (f" [{r.measured_ci_n[0]:.3f}, {r.measured_ci_n[1]:.3f}]" if r.measured_ci_n else ""))
        lines.append(f"{r.controller:<4} {r.t_set_c:>7g} {r.plant_f_inf_n:>8.3f} {meas:>26}" + ("  suspect" if r.suspect else ""))
    ci = cmp.recommended_ci_c
    rec = "none" if cmp.recommended_c is None else f"{cmp.recommended_c:g} degC" + (f" [{ci[0]:g}, {ci[1]:g}]" if ci else "")
    plant = "none" if cmp.plant_recommended_c is None else f"{cmp.plant_recommended_c:g} degC"
    lines += [f"recommended from the measurements: {rec}; the plant's own curve by the same rule: {plant}",
              f"  {cmp.message}", ""]
    return "\n".join(lines)
