"""CLI subcommands of the analysis: `report`, `import timeseries|ezloophw`, `demo`."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ..core.limits import LimitError, arg, check, max_jobs
from ..store.folder import check_sessions_folder
from ..store.session import SessionError, SessionWriter, check_plain_name, default_session_name

# The paper's campaign: C1 at 8 and C2 at 6 temperatures spanning about 100-240 degC, 100 cycles each.
DEMO_C1_T_SET = (100.0, 118.0, 130.0, 140.0, 160.0, 175.0, 200.0, 230.0)
DEMO_C2_T_SET = (100.0, 120.0, 140.0, 160.0, 190.0, 220.0)


def add_parsers(sub) -> None:
    rep = sub.add_parser("report", help="fit decays and recommend the maximum-life temperature")
    rep.add_argument("paths", nargs="*", help="session files or folders")
    rep.add_argument("--csv", help="per-cycle CSV (controller,t_set_c,cycle,f_max_n[,bundle]) instead of sessions")
    rep.add_argument("--json", action="store_true", help="print one JSON object")
    rep.add_argument("--out", help="write report.md and PNG figures into this folder")
    rep.add_argument("--selection", choices=("rmse", "aicc"), default="rmse",
                     help="single vs double exponential: lower RMSE (the paper's rule, default) or lower AICc")
    rep.set_defaults(handler=cmd_report)

    imp = sub.add_parser("import", help="bring a lab's existing logs in as sessions")
    kinds = imp.add_subparsers(dest="kind", required=True)
    ts = kinds.add_parser("timeseries", help="CSV t_s,temp_c,force_n,duty[,duty_nominal,cycle]")
    ts.add_argument("file")
    ts.add_argument("--controller", required=True, choices=("C1", "C2"))
    ts.add_argument("--t-set", type=arg("t_set_c"), required=True)
    ts.add_argument("--bundle", required=True)
    ts.add_argument("--sessions", default="sessions")
    ts.add_argument("--session", help="session name (default: bundle, controller, T_SET and time)")
    ts.set_defaults(handler=cmd_import_timeseries)
    ez = kinds.add_parser("ezloophw", help="the lab's ezloophw logger CSV: one session per driven wire")
    ez.add_argument("file")
    ez.add_argument("--map", default="", help="override the detected thermocouples, e.g. limb0_fwd=MCPtemp_1,limb1_fwd=2")
    ez.add_argument("--controller", default="imported", help="generator that drove the log, if it was C1 or C2")
    ez.add_argument("--t-set", type=arg("t_set_c"), help="T_SET of the log (default: its temp_limit column)")
    ez.add_argument("--bundle", help="bundle id prefix (default: the file name)")
    ez.add_argument("--sessions", default="sessions")
    ez.set_defaults(handler=cmd_import_ezloophw)

    demo = sub.add_parser("demo", help="run the paper's 14-trial campaign (and the validation lift) on the simulated rig")
    demo.add_argument("--sessions", default="sessions/demo", help="folder for the demo sessions (default sessions/demo)")
    demo.add_argument("--cycles", type=arg("cycles"), default=100)
    demo.add_argument("--jobs", type=arg("jobs"), default=2,
                      help=f"trials run side by side (default 2, at most the core count: {max_jobs()})")
    demo.add_argument("--lift-cycles", type=arg("lift_cycles"), default=20,
                      help="cycles of each validation lift (default 20 to keep the demo short; the paper ran 50; 0 skips it)")
    demo.set_defaults(handler=cmd_demo)


def _fail(msg: str):
    from ..cli import UsageError

    raise UsageError(msg)


# --- report -------------------------------------------------------------------------------------------
EXIT_SOME_SKIPPED = 3  # the report was made, but some session files were skipped (each named on stderr / in JSON)


def cmd_report(args) -> int:
    """Exit 0: every file reported; 3: reported, some files skipped; 2: bad input or nothing to report."""
    from .importers.common import ImportFormatError
    from .report import analyse, render_text, to_json, write_report
    from .sessions import Loaded, load_sessions

    loaded = Loaded()
    try:
        if args.csv:
            from .importers.percycle import read_percycle_csv

            loaded.trials = read_percycle_csv(args.csv)
        elif args.paths:
            loaded = load_sessions(args.paths, protocols=("fatigue",))
        else:
            _fail("name session files or folders, or --csv FILE")
    except (ImportFormatError, SessionError, ValueError, OSError) as exc:
        _fail(str(exc))
    trials, skipped, others = loaded.trials, loaded.skipped, loaded.others
    if not trials and not any(s.meta("protocol") == "lift" for s in others):
        why = f" ({len(skipped)} skipped; first: {skipped[0].path}: {skipped[0].why})" if skipped else ""
        _fail("no fatigue sessions found in " + ", ".join(args.paths or [args.csv]) + why)
    report = analyse(trials, selection=args.selection)
    lift = _lift_comparison(others, report)
    doc = to_json(report)
    if lift is not None:
        doc["lift"] = lift.to_json()
    if skipped:
        doc["skipped"] = [{"path": s.path, "why": s.why} for s in skipped]
    if loaded.flagged:
        doc["flagged"] = [{"path": s.path, "why": s.why} for s in loaded.flagged]
    if args.out:
        try:
            written = write_report(report, args.out)
            if lift is not None:
                written += lift.write(Path(args.out), report)
        except OSError as exc:
            _fail(f"cannot write the report into {args.out}: {exc.strerror or exc}")
        doc["files"] = [str(p) for p in written]
    if args.json:
        print(json.dumps(doc, indent=2, allow_nan=False))
    else:
        print(render_text(report))
        if lift is not None:
            print()
            print(lift.render_text())
        if args.out:
            print(f"report written to {Path(args.out) / 'report.md'}")
    for s in skipped:
        print(f"skipped {s.path}: {s.why}", file=sys.stderr)
    for s in loaded.flagged:
        print(f"warning: {s.path}: {s.why}", file=sys.stderr)
    return EXIT_SOME_SKIPPED if skipped else 0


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
        check_sessions_folder(sessions)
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
    try:
        n = write_imported_session(path, series, meta)
    except SessionError as exc:
        _fail(str(exc))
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
    for wire, _path, _name in planned:  # every T_SET is checked before the first session is written
        if args.t_set is None and wire.temp_limit_c is not None and np.isfinite(wire.temp_limit_c).any():
            try:
                check("t_set_c", float(np.nanmax(wire.temp_limit_c)), f"{Path(args.file).name}: temp_limit of {wire.wire}")
            except LimitError as exc:
                _fail(f"{exc}; give the T_SET with --t-set")
    for wire, path, name in planned:
        series = wire.to_timeseries()
        limit = args.t_set
        if limit is None and wire.temp_limit_c is not None and np.isfinite(wire.temp_limit_c).any():
            limit = float(np.nanmax(wire.temp_limit_c))
            try:
                check("t_set_c", limit, f"{Path(args.file).name}: temp_limit of {wire.wire}")
            except LimitError as exc:
                _fail(f"{exc}; give the T_SET with --t-set")
        meta = {"protocol": "fatigue" if args.controller in ("C1", "C2") else "imported", "controller": args.controller,
                "t_set_c": limit, "bundle_id": name, "bundle": {"id": name}, "channel": 0,
                "ctrl_params": wire.params, "logger_started": wire.started,
                "source": {"format": "ezloophw", "file": str(Path(args.file).resolve()), "wire": wire.wire,
                           "pwm_column": wire.pwm_column, "temp_column": wire.temp_column,
                           "mapping": {"source": wire.mapping.source, "score": _finite(wire.mapping.score),
                                       "lag_s": _finite(wire.mapping.lag_s)}}}
        try:
            n = write_imported_session(path, series, meta, tags=wire.tags)
        except SessionError as exc:
            _fail(str(exc))
        how = "given" if wire.mapping.source == "override" else f"detected, score {wire.mapping.score:.1f}"
        print(f"{wire.wire}: thermocouple {wire.temp_column} ({how}); {n} samples -> {path}")
    for w in log.warnings:
        print(f"warning: {w}", file=sys.stderr)
    return 0


def _finite(x: float):
    return None if x is None or not np.isfinite(x) else float(x)


# --- demo ---------------------------------------------------------------------------------------------
def _demo_trial(job: tuple) -> dict:
    from ..control.clock import VirtualClock
    from ..procedures.fatigue import TrialSpec, run_trial
    from ..rig.sim import SimulatedRig

    controller, t_set, cycles, folder, bundle = job
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=0, bundle_key=bundle)  # a fresh bundle for every trial, as in the paper
    spec = TrialSpec(controller, t_set, cycles, bundle)
    path = Path(folder) / f"{bundle}_fatigue.h5"
    result, path = run_trial(spec, rig, clock, rig.nominal_model(), path, model_source="nominal:sim")
    rig.close()
    return {"bundle": bundle, "session": str(path), "status": result.status, "cycles": result.cycles_completed,
            "sim_state": rig.export_bundle_state(), "controller": controller, "t_set_c": t_set}


def cmd_demo(args) -> int:
    import time
    from concurrent.futures import ProcessPoolExecutor

    from ..store.bundles import BundleRecord, BundleRegistry

    workers = min(args.jobs, max_jobs())  # more workers than cores only add memory and switching
    if workers < args.jobs:
        print(f"note: --jobs {args.jobs} capped at the {workers} cores of this machine", file=sys.stderr)
    folder = Path(args.sessions)
    if folder.exists() and any(folder.glob("*.h5")):
        _fail(f"{folder} already holds sessions: choose an empty folder with --sessions")
    try:
        check_sessions_folder(folder)
    except SessionError as exc:
        _fail(str(exc))
    jobs = [("C1", t, args.cycles, str(folder), f"D-C1-{t:g}") for t in DEMO_C1_T_SET]
    jobs += [("C2", t, args.cycles, str(folder), f"D-C2-{t:g}") for t in DEMO_C2_T_SET]
    t0 = time.perf_counter()
    print(f"running {len(jobs)} trials of {args.cycles} cycles on the simulated rig into {folder}/ ...", flush=True)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        results = list(pool.map(_demo_trial, jobs))
    registry = BundleRegistry(folder)
    for r in results:
        registry.save(BundleRecord(id=r["bundle"], state="fatigued", sessions=[r["session"]], cycles_done=r["cycles"],
                                   highest_t_set_c=r["t_set_c"], sim_state=r["sim_state"],
                                   notes=f"demo: {r['controller']} at {r['t_set_c']:g} degC"))
        print(f"  {r['bundle']:>10}: {r['status']}, {r['cycles']} cycles")
    print(f"fatigue trials done in {time.perf_counter() - t0:.1f} s")
    if args.lift_cycles > 0:
        from ..procedures.lift import demo_lifts

        demo_lifts(folder, registry, ["D-C1-140", "D-C1-230"], args.lift_cycles)
    print(f"next: smatui report {folder} --out {folder}/report")
    return 0
