"""``smatui report``: fit the decays and recommend the maximum-life temperature."""

from __future__ import annotations

import sys
from pathlib import Path

from .common import EXIT_OK, EXIT_SOME_SKIPPED, usage_errors


def add_parser(sub) -> None:
    rep = sub.add_parser("report", help="fit decays and recommend the maximum-life temperature")
    rep.add_argument("paths", nargs="*", help="session files or folders")
    rep.add_argument("--csv", help="per-cycle CSV (controller,t_set_c,cycle,f_max_n[,bundle]) instead of sessions")
    rep.add_argument("--json", action="store_true", help="print one JSON object")
    rep.add_argument("--out", help="write report.md and PNG figures into this folder")
    rep.add_argument(
        "--selection",
        choices=("rmse", "aicc"),
        default="rmse",
        help="single vs double exponential: lower RMSE (the paper's rule, default) or lower AICc",
    )
    rep.add_argument(
        "--rule",
        choices=("curve", "paper"),
        default="curve",
        help="maximum-life temperature: one robust curve over all trials (default) or the paper's "
        "lowest inflection per generator (docs/analysis.md)",
    )
    rep.set_defaults(handler=cmd_report)


def cmd_report(args) -> int:
    """Exit 0: every file reported; 3: reported, but some files were skipped (each named); 2: bad input."""
    import json

    from ..analysis.commands import build_report
    from ..analysis.report import render_text
    from ..core.errors import InputError

    with usage_errors(InputError):
        outcome = build_report(args.paths, csv=args.csv, selection=args.selection, out=args.out, rule=args.rule)
    if args.json:
        print(json.dumps(outcome.doc, indent=2, allow_nan=False))
    else:
        print(render_text(outcome.report))
        if outcome.lift is not None:
            print()
            print(outcome.lift.render_text())
        if args.out:
            print(f"report written to {Path(args.out) / 'report.md'}")
    for s in outcome.skipped:
        print(f"skipped {s.path}: {s.why}", file=sys.stderr)
    for s in outcome.flagged:
        print(f"warning: {s.path}: {s.why}", file=sys.stderr)
    return EXIT_SOME_SKIPPED if outcome.skipped else EXIT_OK
