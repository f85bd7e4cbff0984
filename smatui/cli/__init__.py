"""Command line: `smatui` starts the TUI; subcommands run the same procedures headless.

One module per subcommand, each with ``add_parser(sub)`` and its ``cmd_*``. Errors a user can cause
print one line (``smatui: error: ...``) and exit with status 2, writing nothing; a run that ends in a
fault or abort exits 1 (see ``common``).
"""

from __future__ import annotations

import argparse
import os
import sys

INTERRUPTED_MESSAGE = "smatui: interrupted (Ctrl+C): heaters off, nothing more was run"

# A Ctrl+C a moment after the command was typed lands in these imports (a few tenths of a second on a loaded
# machine), before main() can catch it: the same one line and status 1 as an interrupt inside main(), no
# traceback. Nothing has run yet; os._exit because an interrupt inside an extension's import marks the
# interpreter to kill itself with SIGINT at exit (see console_main).
try:
    from .. import __version__
    from . import calibrate, camera_calib, campaign, demo, drill, export, import_, report, run, sessions, tare, track
    from .alarm import add_parser as _clear_faults  # smatui clear-faults
    from .common import (
        DEFAULT_SESSIONS,
        EXIT_OK,
        EXIT_RUN_FAILED,
        EXIT_USAGE,
        OneLineParser,
        UsageError,
        add_param,
        import_native_modules,
        needs_scipy,
        parse_speed,
    )
    from .tui import cmd_tui
except KeyboardInterrupt:
    sys.stderr.write(INTERRUPTED_MESSAGE + "\n")
    sys.stderr.flush()
    os._exit(1)  # EXIT_RUN_FAILED, which may not be imported yet

__all__ = ["main", "build_parser", "UsageError", "EXIT_OK", "EXIT_RUN_FAILED", "EXIT_USAGE"]

SUBCOMMANDS = (run, calibrate, report, export, import_, demo, track, camera_calib, sessions, drill, campaign, tare)


def build_parser() -> argparse.ArgumentParser:
    from ..rig.factory import RIG_KINDS

    parser = OneLineParser(prog="smatui", description="SMA muscle fatigue bench: TUI and headless commands.")
    parser.add_argument("--version", action="version", version=f"smatui {__version__}")
    parser.add_argument("--rig", choices=RIG_KINDS, default="sim", help="rig backend for the TUI (default: sim)")
    parser.add_argument("--port", help="serial port for --rig serial")
    parser.add_argument("--sessions", default=DEFAULT_SESSIONS, help="session folder for the TUI")
    add_param(
        parser,
        "--speed",
        "speed",
        type=parse_speed,
        default=None,
        default_text="max",
        help="simulated rig speed for the TUI: 'max' or N times real time",
    )
    parser.add_argument("--camera", help="camera for the TUI's validation lift: device index or video file")
    sub = parser.add_subparsers(dest="command", parser_class=OneLineParser)
    for module in SUBCOMMANDS:
        module.add_parser(sub)
    _clear_faults(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        import_native_modules(with_scipy=needs_scipy(sys.argv[1:] if argv is None else list(argv)))
        args = build_parser().parse_args(argv)
        if args.command is None:
            return cmd_tui(args)
        return args.handler(args)
    except UsageError as exc:
        print(f"smatui: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:  # before a run started (during a run the loop turns it into 'aborted')
        global _interrupted
        _interrupted = True
        print(INTERRUPTED_MESSAGE, file=sys.stderr)
        return EXIT_RUN_FAILED
    except BrokenPipeError:
        return EXIT_OK


_interrupted = False


def console_main() -> None:
    """The ``smatui`` command (and ``python -m smatui.cli``): ``main()``, then its exit status.

    A Ctrl+C that lands inside a compiled extension's import (numpy, scipy, h5py, cv2, loaded lazily) marks
    the interpreter, which then kills itself with SIGINT at exit although ``main`` handled the interrupt
    (status -2 instead of 1). After a handled interrupt there is nothing left to finalise (every heater is
    off, every session closed on the way out), so the process ends with ``os._exit`` and the right status.
    """
    code = main()
    if _interrupted:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    console_main()
