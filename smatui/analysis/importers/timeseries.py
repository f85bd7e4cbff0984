"""Raw time-series CSV importer: header ``t_s,temp_c,force_n,duty`` (optional ``duty_nominal``, ``cycle``).

One row per control step of one wire. The generator (C1/C2) and T_SET are not in the file; the caller
supplies them when it writes a session.

Cycles and phases when the file has no ``cycle`` column (``derive_cycles``): the heater is "asked for
heat" where ``duty_nominal`` > 0 (the generator's own request), or ``duty`` > 0 when there is no
nominal column. Runs of heat separated by less than ``merge_gap_s`` (default 5 s) are one run, because
the supervisor may cut the applied duty to 0 for a few steps while it holds the temperature limit;
cooling between cycles is much longer (C2: 65 s; C1: down to 35 degC). Cycle v starts at the first
sample of run v and lasts until run v+1 starts; samples before the first run are cycle 0 (idle).
Phase is ``heat`` inside a (merged) run and ``cool`` after it. With a ``cycle`` column, cycles come
from the file and the phase of each cycle is ``heat`` from its first to its last heating sample.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smatui.analysis.importers.common import ImportFormatError, open_table, parse_float, parse_limited
from smatui.core.phases import PHASE_COOL, PHASE_HEAT, PHASE_IDLE

REQUIRED = ("t_s", "temp_c", "force_n", "duty")
OPTIONAL = ("duty_nominal", "cycle")
MERGE_GAP_S = 5.0


@dataclass(eq=False)
class TimeSeries:
    """One wire's samples, in time order. ``cycle``/``phase`` follow ``smatui.core.phases``."""

    t_s: np.ndarray
    temp_c: np.ndarray
    force_n: np.ndarray  # NaN where there was no reading (or no load cell at all)
    duty: np.ndarray  # applied duty 0..1 (after the supervisor)
    duty_nominal: np.ndarray | None  # the generator's request 0..1, None when not recorded
    cycle: np.ndarray  # int64, 0 before the first cycle
    phase: np.ndarray  # int8 PHASE_* codes
    cycle_source: str  # 'column' (from the file) or 'derived' (from the duty, see module docstring)
    source: str = ""

    def __len__(self) -> int:
        return int(self.t_s.size)


def _heat_runs(on: np.ndarray, t_s: np.ndarray, merge_gap_s: float) -> list[tuple[int, int]]:
    """[(first, one past last)] of True runs, merging runs whose gap is shorter than merge_gap_s."""
    edges = np.diff(np.concatenate(([0], on.astype(np.int8), [0])))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    runs: list[list[int]] = []
    for s, e in zip(starts, stops):
        if runs and t_s[s] - t_s[runs[-1][1] - 1] < merge_gap_s:
            runs[-1][1] = int(e)
        else:
            runs.append([int(s), int(e)])
    return [(s, e) for s, e in runs]


def derive_cycles(t_s, duty, duty_nominal=None, *, merge_gap_s: float = MERGE_GAP_S):
    """(cycle, phase) arrays from the heating runs of the duty; see the module docstring."""
    t = np.asarray(t_s, dtype=float)
    drive = np.asarray(duty if duty_nominal is None else duty_nominal, dtype=float)
    on = np.nan_to_num(drive, nan=0.0) > 0
    cycle = np.zeros(t.size, dtype=np.int64)
    phase = np.full(t.size, PHASE_IDLE, dtype=np.int8)
    runs = _heat_runs(on, t, merge_gap_s)
    for v, (s, e) in enumerate(runs, start=1):
        end = runs[v][0] if v < len(runs) else t.size
        cycle[s:end] = v
        phase[s:e] = PHASE_HEAT
        phase[e:end] = PHASE_COOL
    return cycle, phase


def phases_for_cycles(cycle, duty, duty_nominal=None) -> np.ndarray:
    """Phase per sample when the cycle numbers are given: heat from first to last heating sample of each cycle."""
    drive = np.asarray(duty if duty_nominal is None else duty_nominal, dtype=float)
    on = np.nan_to_num(drive, nan=0.0) > 0
    cyc = np.asarray(cycle)
    phase = np.full(cyc.size, PHASE_IDLE, dtype=np.int8)
    for v in np.unique(cyc[cyc >= 1]):
        idx = np.flatnonzero(cyc == v)
        phase[idx] = PHASE_COOL
        heat = idx[on[idx]]
        if heat.size:
            phase[heat[0] : heat[-1] + 1] = PHASE_HEAT
    return phase


def read_timeseries_csv(path, *, merge_gap_s: float = MERGE_GAP_S) -> TimeSeries:
    """Parse a raw time-series CSV; malformed content raises ImportFormatError naming the line."""
    rows, hline, hcells, idx = open_table(path, REQUIRED, OPTIONAL)
    cols: dict[str, list] = {name: [] for name in idx}
    ncol = len(hcells)
    prev_t = None
    for lineno, cells in rows:
        if len(cells) != ncol:
            raise ImportFormatError(path, lineno, f"{len(cells)} fields, the header has {ncol}")
        t = parse_float(path, lineno, "t_s", cells[idx["t_s"]], allow_missing=False)
        if prev_t is not None and t <= prev_t:
            raise ImportFormatError(path, lineno, f"t_s {t:g} does not increase (previous {prev_t:g})")
        prev_t = t
        cols["t_s"].append(t)
        cols["temp_c"].append(parse_float(path, lineno, "temp_c", cells[idx["temp_c"]]))
        cols["force_n"].append(parse_float(path, lineno, "force_n", cells[idx["force_n"]]))
        for name in ("duty", "duty_nominal"):
            if name in idx:
                d = parse_float(path, lineno, name, cells[idx[name]], allow_missing=False)
                if not 0.0 <= d <= 1.0:
                    raise ImportFormatError(path, lineno, f"{name} {d:g} is outside 0..1 (give duty as a fraction)")
                cols[name].append(d)
        if "cycle" in idx:
            c = parse_float(path, lineno, "cycle", cells[idx["cycle"]], allow_missing=False)
            if c != int(c) or c < 0:
                raise ImportFormatError(path, lineno, f"cycle {c:g} is not a whole number >= 0")
            c = parse_limited(path, lineno, "cycle", cells[idx["cycle"]], "cycle_index")
            if cols["cycle"] and c < cols["cycle"][-1]:
                raise ImportFormatError(path, lineno, f"cycle {c:g} is lower than the row before")
            cols["cycle"].append(int(c))
    if len(cols["t_s"]) < 2:
        raise ImportFormatError(path, hline, "fewer than two data rows")
    arr = {k: np.asarray(v, dtype=np.int64 if k == "cycle" else float) for k, v in cols.items()}
    nominal = arr.get("duty_nominal")
    if "cycle" in arr:
        cycle = arr["cycle"]
        phase = phases_for_cycles(cycle, arr["duty"], nominal)
        source = "column"
    else:
        cycle, phase = derive_cycles(arr["t_s"], arr["duty"], nominal, merge_gap_s=merge_gap_s)
        source = "derived"
    return TimeSeries(
        arr["t_s"], arr["temp_c"], arr["force_n"], arr["duty"], nominal, cycle, phase, source, str(Path(path))
    )
