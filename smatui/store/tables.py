"""A session's datasets as flat tables: named columns, one value per cell, units in the column names.

The HDF5 datasets have array fields (``temp_c`` holds every channel); a spreadsheet or a data frame
wants one column each, so ``temp_c`` becomes ``temp_c_ch0``, ``temp_c_ch1``, ... Column names keep the
session format's unit suffixes (``_s``, ``_c``, ``_n``); duties (``u``, ``u_hat``) are fractions 0..1.
For pandas: ``pd.DataFrame(columns("sessions/B01_....h5", "samples"))``.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import numpy as np

from .session import Session, SessionError, read_session

TABLES = ("samples", "cycles", "events")


def _flatten(data: np.ndarray) -> dict[str, np.ndarray | list]:
    out: dict[str, np.ndarray | list] = {}
    for name in data.dtype.names or ():
        col = data[name]
        if col.ndim == 1:
            out[name] = col
        else:
            for i in range(col.shape[1]):
                out[f"{name}_ch{i}"] = col[:, i]
    return out


def session_columns(session: Session, table: str) -> dict[str, np.ndarray | list]:
    """``table`` ("samples", "cycles", "events" or a series name such as "lift") as name -> column."""
    if table == "events":
        return {
            "t_s": [e["t_s"] for e in session.events],
            "kind": [e["kind"] for e in session.events],
            "message": [e["message"] for e in session.events],
        }
    if table in ("samples", "cycles"):
        return _flatten(getattr(session, table))
    if table in session.series:
        return _flatten(session.series[table])
    known = ", ".join((*TABLES, *session.series))
    raise SessionError(f"session {session.path.name} has no table '{table}': use one of {known}")


def columns(path: str | os.PathLike, table: str = "samples") -> dict[str, np.ndarray | list]:
    """One table of the session file at ``path``, ready for ``pandas.DataFrame``."""
    return session_columns(read_session(path), table)


def _cell(value) -> str:
    if isinstance(value, (bytes, np.bytes_)):
        return value.decode("utf-8", "replace")
    if isinstance(value, (float, np.floating)):
        return "" if not math.isfinite(value) else repr(float(value))  # empty cell for NaN, as spreadsheets expect
    if isinstance(value, np.generic):
        return str(value.item())
    return str(value)


def write_table_csv(cols: dict, path: Path) -> int:
    """Write one table; returns the number of rows."""
    names = list(cols)
    n = len(cols[names[0]]) if names else 0
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for i in range(n):
            w.writerow([_cell(cols[c][i]) for c in names])
    return n


def export_csv(session_path: str | os.PathLike, out_dir: str | os.PathLike) -> dict[str, tuple[Path, int]]:
    """Every table of a session as ``<session>_<table>.csv`` in ``out_dir``: table -> (file, rows)."""
    session = read_session(session_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = {}
    for table in (*TABLES, *sorted(session.series)):
        target = out / f"{session.path.stem}_{table}.csv"
        written[table] = (target, write_table_csv(session_columns(session, table), target))
    return written
