"""Per-cycle CSV importer: header ``controller,t_set_c,cycle,f_max_n`` (optional ``bundle``, ``session``).

Rows are grouped into trials by (controller, t_set_c, bundle). A trial's session name is the
``session`` column when given, else '<file stem>:<controller>-<T_SET>C[-<bundle>]'. An empty or 'nan'
f_max_n is a cycle without a maximum (left out of the fit); a repeated cycle within a trial is an error.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from smatui.analysis.importers.common import ImportFormatError, open_table, parse_float, parse_limited
from smatui.analysis.report import TrialRecord

REQUIRED = ("controller", "t_set_c", "cycle", "f_max_n")
OPTIONAL = ("bundle", "session")


def read_percycle_csv(path) -> list[TrialRecord]:
    """Trials from a per-cycle CSV; malformed content raises ImportFormatError naming the line."""
    rows, hline, hcells, idx = open_table(path, REQUIRED, OPTIONAL)
    ncol = len(hcells)
    groups: dict[tuple, dict] = {}
    for lineno, cells in rows:
        if len(cells) != ncol:
            raise ImportFormatError(path, lineno, f"{len(cells)} fields, the header has {ncol}")
        controller = cells[idx["controller"]].strip().upper()
        if not controller:
            raise ImportFormatError(path, lineno, "column 'controller' is empty (expected C1 or C2)")
        if controller not in ("C1", "C2"):
            raise ImportFormatError(path, lineno, f"controller {controller[:20]!r} is neither C1 nor C2")
        t_set = parse_limited(path, lineno, "t_set_c", cells[idx["t_set_c"]], "t_set_c")
        cyc = parse_float(path, lineno, "cycle", cells[idx["cycle"]], allow_missing=False)
        if cyc != int(cyc) or cyc < 1:
            raise ImportFormatError(path, lineno, f"cycle {cyc:g} is not a whole number >= 1")
        cyc = parse_limited(path, lineno, "cycle", cells[idx["cycle"]], "cycle_number")
        f = parse_limited(path, lineno, "f_max_n", cells[idx["f_max_n"]], "force_n", allow_missing=True)
        bundle = (cells[idx["bundle"]].strip() or None) if "bundle" in idx else None
        session = (cells[idx["session"]].strip() or None) if "session" in idx else None
        key = (controller, t_set, bundle)
        g = groups.setdefault(key, {"cycles": {}, "session": session, "line": lineno})
        if int(cyc) in g["cycles"]:
            raise ImportFormatError(
                path,
                lineno,
                f"cycle {int(cyc)} of {controller} at {t_set:g} degC"
                + (f" bundle {bundle}" if bundle else "")
                + " appears twice",
            )
        if session and g["session"] and session != g["session"]:
            raise ImportFormatError(
                path,
                lineno,
                f"session '{session}' differs from '{g['session']}' for the same controller, T_SET and bundle",
            )
        g["cycles"][int(cyc)] = f
    if not groups:
        raise ImportFormatError(path, hline, "no data rows after the header")
    stem = Path(path).stem
    trials = []
    for (controller, t_set, bundle), g in groups.items():
        order = sorted(g["cycles"])
        name = g["session"] or f"{stem}:{controller}-{t_set:g}C" + (f"-{bundle}" if bundle else "")
        trials.append(
            TrialRecord(
                name,
                bundle,
                controller,
                t_set,
                np.array(order, dtype=np.int64),
                np.array([g["cycles"][c] for c in order], dtype=float),
            )
        )
    trials.sort(key=lambda r: (r.controller, r.t_set_c, r.bundle or ""))
    return trials
