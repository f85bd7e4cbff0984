"""Calibration data for the thermal model fit (``smatui calibrate --from-csv FILE``).

Two formats, told apart by the first line:

* a CSV with header ``t_s,temp_c,duty`` (duty 0..1, t_s increasing; an empty temp_c is NaN, the
  model fit must skip it), or
* an ezloophw log (``importers.ezloophw``): the wire that was driven is used, with its thermocouple
  found from the data. A log that drove several wires needs ``wire=`` (and may take ``mapping=``).
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smatui.analysis.importers import ezloophw
from smatui.analysis.importers.common import ImportFormatError, WireMappingError, open_table, parse_float

REQUIRED = ("t_s", "temp_c", "duty")


@dataclass(eq=False)
class CalibrationData:
    t_s: np.ndarray
    temp_c: np.ndarray
    duty: np.ndarray
    source: str  # 'csv' or 'ezloophw'
    wire: str | None = None  # ezloophw: the wire used, e.g. 'limb0_fwd'
    channel: str | None = None  # ezloophw: its thermocouple column


def read_calibration_csv(path) -> CalibrationData:
    """Parse a ``t_s,temp_c,duty`` CSV; malformed content raises ImportFormatError naming the line.

    Streamed: lines are read one at a time into typed arrays (8 bytes a value), so a file needs about
    1x its size in memory (a 10-million-row, 234 MB file: see benchmarks/csv_memory.py).
    """
    rows, hline, hcells, idx = open_table(path, REQUIRED)
    t, temp, duty = array("d"), array("d"), array("d")
    i_t, i_temp, i_duty = idx["t_s"], idx["temp_c"], idx["duty"]
    ncol = len(hcells)
    prev = -math.inf
    for lineno, cells in rows:
        if len(cells) != ncol:
            raise ImportFormatError(path, lineno, f"{len(cells)} fields, the header has {ncol}")
        ts = parse_float(path, lineno, "t_s", cells[i_t], allow_missing=False)
        if ts <= prev:
            raise ImportFormatError(path, lineno, f"t_s {ts:g} does not increase (previous {prev:g})")
        d = parse_float(path, lineno, "duty", cells[i_duty], allow_missing=False)
        if not 0.0 <= d <= 1.0:
            raise ImportFormatError(path, lineno, f"duty {d:g} is outside 0..1 (give duty as a fraction)")
        prev = ts
        t.append(ts)
        temp.append(parse_float(path, lineno, "temp_c", cells[i_temp]))
        duty.append(d)
    if len(t) < 2:
        raise ImportFormatError(path, hline, "fewer than two data rows")
    # frombuffer shares the arrays' memory: no second copy of a large file.
    return CalibrationData(
        np.frombuffer(t, dtype=float), np.frombuffer(temp, dtype=float), np.frombuffer(duty, dtype=float), "csv"
    )


def read_calibration(path, *, wire: str | None = None, mapping: dict | None = None) -> CalibrationData:
    """Calibration data from either format (sniffed from line 1)."""
    if not ezloophw.is_ezloophw(path):
        if wire is not None or mapping:
            raise WireMappingError(f"{Path(path).name} is a plain CSV: it has one wire, do not name one")
        return read_calibration_csv(path)
    log = ezloophw.read_ezloophw(path)
    driven = log.driven_wires()
    if not driven:
        raise ImportFormatError(path, 4, "no wire was driven in this log (every pwm_duty column is 0)")
    if wire is None:
        if len(driven) > 1:
            raise WireMappingError(
                f"{Path(path).name} drove {len(driven)} wires ({', '.join(driven)}); choose one, e.g. wire=" + driven[0]
            )
        wire = driven[0]
    wire = ezloophw.normalize_wire(log, wire)
    if wire not in driven:
        raise WireMappingError(f"wire {wire} was not driven in {Path(path).name}; driven: {', '.join(driven)}")
    series = {w.wire: w for w in log.wire_series(mapping)}[wire]
    return CalibrationData(series.t_s, series.temp_c, series.duty, "ezloophw", wire, series.temp_column)
