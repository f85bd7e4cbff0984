"""``smatui sessions reindex [--sessions DIR] [--json]``: rebuild bundles.json from the session files.

Use it when the registry is corrupt (it is moved aside, never deleted) or after a run was killed between
closing its session and recording it. Exit codes: 0 rebuilt, 2 bad input (one line on stderr),
3 rebuilt but some session files were skipped as damaged (each named on stderr).
"""

from __future__ import annotations

import json
import sys

from .common import EXIT_SOME_SKIPPED, UsageError, usage_errors


def add_parser(sub) -> None:
    p = sub.add_parser("sessions", help="maintain a sessions folder (rebuild the bundle registry)")
    verbs = p.add_subparsers(dest="verb", required=True)
    re = verbs.add_parser("reindex", help="rebuild bundles.json from the session files of a folder")
    re.add_argument("--sessions", default="sessions", help="the sessions folder (default: sessions/)")
    re.add_argument("--json", action="store_true", help="print one JSON object")
    re.set_defaults(handler=cmd_sessions_reindex)


def cmd_sessions_reindex(args) -> int:
    from ..store.reindex import reindex
    from ..store.session import SessionError

    try:
        with usage_errors(SessionError):
            result = reindex(args.sessions)
    except OSError as exc:
        raise UsageError(f"cannot rebuild the registry in {args.sessions}: {exc.strerror or exc}") from None
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
    else:
        aside = f"; the unreadable registry was moved to {result.moved_aside}" if result.moved_aside else ""
        print(f"bundles.json rebuilt: {result.bundles} bundles from {result.sessions} sessions{aside}")
    for path, why in result.skipped:
        print(f"skipped {path}: {why}", file=sys.stderr)
    return EXIT_SOME_SKIPPED if result.skipped else 0
