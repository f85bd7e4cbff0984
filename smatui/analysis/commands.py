"""The work behind `smatui report` and `smatui import`: pure functions that return what they found or wrote.

They print nothing; input they cannot work with raises ``InputError`` (one line, nothing written), which
the CLI shows as ``smatui: error: ...`` with exit status 2.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..core.errors import InputError
from ..core.limits import LimitError, check
from ..store.folder import check_sessions_folder
from ..store.session import SessionError, SessionWriter, check_plain_name, default_session_name

if TYPE_CHECKING:
    from .lift import LiftComparison
    from .report import Report


# --- report -------------------------------------------------------------------------------------------
@dataclass
class ReportOutcome:
    report: Report
    doc: dict  # the `smatui report --json` contract
    lift: LiftComparison | None = None  # when lift sessions were given
    skipped: list = field(default_factory=list)  # analysis.sessions.Skipped: files left out, with the reason
    written: list[Path] = field(default_factory=list)
    flagged: list = field(default_factory=list)  # analysis.sessions.Skipped: reported, with a warning


def build_report(
    paths: list[str], *, csv: str | None = None, selection: str = "rmse", out: str | None = None, rule: str = "curve"
) -> ReportOutcome:
    """Fit the decays of the named sessions (or a per-cycle CSV) and recommend T_SET; ``out`` also writes files."""
    from .importers.common import ImportFormatError
    from .report import analyse, to_json, write_report
    from .sessions import Loaded, load_sessions

    loaded = Loaded()
    try:
        if csv:
            from .importers.percycle import read_percycle_csv

            loaded.trials = read_percycle_csv(csv)
        elif paths:
            loaded = load_sessions(paths, protocols=("fatigue",))  # one bad file is skipped, never fatal
        else:
            raise InputError("name session files or folders, or --csv FILE")
    except (ImportFormatError, SessionError, ValueError, OSError) as exc:
        raise InputError(str(exc)) from None
    trials, skipped, others = loaded.trials, loaded.skipped, loaded.others
    if not trials and not any(s.meta("protocol") == "lift" for s in others):
        why = f" ({len(skipped)} skipped; first: {skipped[0].path}: {skipped[0].why})" if skipped else ""
        raise InputError("no fatigue sessions found in " + ", ".join(paths or [str(csv)]) + why)
    report = analyse(trials, selection=selection, rule=rule)
    lift = _lift_comparison(others, report)
    doc = to_json(report)
    if lift is not None:
        doc["lift"] = lift.to_json()
    if skipped:
        doc["skipped"] = [{"path": s.path, "why": s.why} for s in skipped]
    if loaded.flagged:
        doc["flagged"] = [{"path": s.path, "why": s.why} for s in loaded.flagged]
    written: list[Path] = []
    if out:
        try:
            written = write_report(report, out)
            if lift is not None:
                written += lift.write(Path(out), report)
        except OSError as exc:
            raise InputError(f"cannot write the report into {out}: {exc.strerror or exc}") from None
        doc["files"] = [str(p) for p in written]
    return ReportOutcome(report, doc, lift, skipped, written, loaded.flagged)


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
                float(series.t_s[k]),
                (temp,),
                float(series.force_n[k]),
                float(nominal[k]),
                float(series.duty[k]),
                int(series.duty[k] < nominal[k] - 1e-9),
                int(series.cycle[k]),
                int(series.phase[k]),
                0.0,
                (0x01 if not np.isfinite(temp) else 0,),
                0,
                k,
            )
        for tag_id, (xs, ys) in (tags or {}).items():
            for k in range(n):  # every row, so missed detections stay in the record as NaN
                w.append_series("tags", (float(series.t_s[k]), int(tag_id), float(xs[k]), float(ys[k])))
        w.event(float(series.t_s[-1]), "imported", f"from {metadata['source']['file']}")
    return n


def _new_session_path(sessions: str, name: str) -> Path:
    try:
        check_plain_name(name, "session name")
        check_sessions_folder(sessions)  # a file, read-only or missing permission: one line, before any reading
    except SessionError as exc:
        raise InputError(str(exc)) from None
    path = Path(sessions) / f"{name}.h5"
    if path.exists():
        raise InputError(f"session {path} already exists: choose another --session name")
    return path


@dataclass(frozen=True)
class ImportedSession:
    path: Path
    samples: int
    cycles: int = 0
    cycle_source: str = ""  # timeseries: where the cycle numbers came from
    wire: str = ""  # ezloophw: the wire, its thermocouple and how that was found
    temp_column: str = ""
    mapping: str = ""  # "given" or "detected, score 12.3"


def import_timeseries(
    file: str, *, controller: str, t_set_c: float, bundle: str, sessions: str, session: str | None = None
) -> ImportedSession:
    """One session from a CSV t_s,temp_c,force_n,duty[,duty_nominal,cycle]."""
    from .importers import ImportFormatError, read_timeseries_csv

    try:
        check_plain_name(bundle)
        series = read_timeseries_csv(file)
    except (ImportFormatError, SessionError, OSError) as exc:
        raise InputError(str(exc)) from None
    path = _new_session_path(sessions, session or default_session_name(bundle, f"import_{controller}", t_set_c))
    meta = {
        "protocol": "fatigue",
        "controller": controller,
        "t_set_c": t_set_c,
        "bundle_id": bundle,
        "bundle": {"id": bundle},
        "channel": 0,
        "source": {"format": "timeseries-csv", "file": str(Path(file).resolve()), "cycles": series.cycle_source},
    }
    try:
        n = write_imported_session(path, series, meta)
    except SessionError as exc:
        raise InputError(str(exc)) from None
    return ImportedSession(path, n, int(series.cycle.max()), series.cycle_source)


def import_ezloophw(
    file: str,
    *,
    sessions: str,
    mapping: str = "",
    controller: str = "imported",
    t_set_c: float | None = None,
    bundle: str | None = None,
) -> tuple[list[ImportedSession], list[str]]:
    """One session per driven wire of an ezloophw logger CSV; returns them and the reader's warnings."""
    from .importers import ImportFormatError, WireMappingError, parse_mapping, read_ezloophw

    try:
        given = parse_mapping(mapping) if mapping else None
        log = read_ezloophw(file)
        wires = log.wire_series(given)
    except (ImportFormatError, WireMappingError, OSError) as exc:
        raise InputError(str(exc)) from None
    if not wires:
        raise InputError(f"{file}: no wire was driven in this log, nothing to import")
    prefix = bundle or "".join(c if c.isalnum() or c in "_-." else "_" for c in Path(file).stem)
    planned = []
    for wire in wires:
        name = f"{prefix}_{wire.wire}"
        planned.append((wire, _new_session_path(sessions, name), name))  # check all before writing any
        if t_set_c is None and wire.temp_limit_c is not None and np.isfinite(wire.temp_limit_c).any():
            try:  # the log's own limit becomes the session's T_SET: it must be one
                check("t_set_c", float(np.nanmax(wire.temp_limit_c)), f"{Path(file).name}: temp_limit of {wire.wire}")
            except LimitError as exc:
                raise InputError(f"{exc}; give the T_SET with --t-set") from None
    done = []
    for wire, path, name in planned:
        series = wire.to_timeseries()
        limit = t_set_c
        if limit is None and wire.temp_limit_c is not None and np.isfinite(wire.temp_limit_c).any():
            limit = float(np.nanmax(wire.temp_limit_c))
        meta = {
            "protocol": "fatigue" if controller in ("C1", "C2") else "imported",
            "controller": controller,
            "t_set_c": limit,
            "bundle_id": name,
            "bundle": {"id": name},
            "channel": 0,
            "ctrl_params": wire.params,
            "logger_started": wire.started,
            "source": {
                "format": "ezloophw",
                "file": str(Path(file).resolve()),
                "wire": wire.wire,
                "pwm_column": wire.pwm_column,
                "temp_column": wire.temp_column,
                "mapping": {
                    "source": wire.mapping.source,
                    "score": _finite(wire.mapping.score),
                    "lag_s": _finite(wire.mapping.lag_s),
                },
            },
        }
        try:
            n = write_imported_session(path, series, meta, tags=wire.tags)
        except SessionError as exc:
            raise InputError(str(exc)) from None
        how = "given" if wire.mapping.source == "override" else f"detected, score {wire.mapping.score:.1f}"
        done.append(ImportedSession(path, n, wire=wire.wire, temp_column=wire.temp_column, mapping=how))
    return done, list(log.warnings)


def _finite(x: float):
    return None if x is None or not np.isfinite(x) else float(x)
