"""``smatui export SESSION... --csv DIR``: samples, cycles and events (and any series) as CSV files."""

from __future__ import annotations

from pathlib import Path

from .common import EXIT_OK, UsageError, usage_errors


def add_parser(sub) -> None:
    exp = sub.add_parser("export", help="write sessions' samples, cycles and events as CSV (units in the column names)")
    exp.add_argument(
        "sessions_in", nargs="+", metavar="SESSION", help="session files, or names of sessions in --sessions"
    )
    exp.add_argument("--csv", required=True, metavar="DIR", help="folder for the CSV files (made if missing)")
    exp.add_argument("--sessions", default="sessions", help="folder to look names up in (default: sessions/)")
    exp.set_defaults(handler=cmd_export)


def _find(name: str, folder: Path) -> Path:
    for candidate in (Path(name), folder / name, folder / f"{name}.h5"):
        if candidate.is_file():
            return candidate
    raise UsageError(f"no session '{name}' (neither a file nor in {folder}/): give a session file or its name")


def cmd_export(args) -> int:
    from ..store.session import SessionError
    from ..store.tables import export_csv

    paths = [_find(name, Path(args.sessions)) for name in args.sessions_in]  # all found before anything is written
    out = Path(args.csv)
    for path in paths:
        with usage_errors(SessionError):
            written = export_csv(path, out)
        tables = ", ".join(f"{table} {rows} rows" for table, (_, rows) in written.items())
        print(f"{path.name}: {tables} -> {out.resolve()}")
    return EXIT_OK
