"""What every subcommand shares: the one UsageError, the exit codes, the one-line parser and output helpers.

Errors a user can cause print one line (``smatui: error: ...``) and exit with status 2, writing nothing.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from ..control.listener import RunListener
from ..core.errors import SmatuiError
from ..core.limits import LIMITS, LimitError, parse

DEFAULT_SESSIONS = "sessions"
EXIT_OK, EXIT_RUN_FAILED, EXIT_USAGE = 0, 1, 2
EXIT_SOME_SKIPPED = 3  # report, sessions reindex: done, but some files were skipped (each named on stderr)


class UsageError(SmatuiError):
    """Bad input: one line to stderr, exit 2."""


class OneLineParser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse prints usage + message; the lab's scripts want one line
        raise UsageError(f"{message} (see '{self.prog} --help')")


def arg(name: str):
    """An argparse ``type=`` for the named range of ``core.limits`` (NaN, inf and out-of-range values exit 2).

    argparse starts the message with 'argument --flag:', so the value leads it here.
    """

    def convert(text: str):
        try:
            return parse(name, text, "")
        except LimitError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    convert.__name__ = name  # argparse names the type in some messages
    convert.parameter = name  # type: ignore[attr-defined]  # the table's entry (tests/cli/test_params_cli.py)
    return convert


def parse_speed(value: str):
    if value == "max":
        return "max"
    try:
        return parse("speed", value, "")
    except LimitError as exc:
        raise argparse.ArgumentTypeError(f"{exc} (or 'max')") from None


parse_speed.parameter = "speed"  # type: ignore[attr-defined]

_FROM_TABLE = object()


def add_param(
    p: argparse.ArgumentParser,
    flags: str | tuple[str, ...],
    name: str,
    *,
    default=_FROM_TABLE,
    help: str | None = None,
    default_text: str | None = None,
    type=None,
    **kw,
) -> argparse.Action:
    """A number flag for the named parameter of ``core.limits``: its type (the range checked), default and help.

    ``default`` is the table's unless given (None: the flag has none); ``help`` is the table's phrase unless
    given; the range and the default (or ``default_text``) follow it. ``type`` replaces ``arg(name)`` for a
    flag that also takes a word (``parse_speed``); other keywords go to ``add_argument``.
    """
    param = LIMITS[name]
    value = param.default if default is _FROM_TABLE else default
    if default_text is None and value is not None:
        default_text = param.format_value(value)
    said = param.describe() + (f"; default {default_text}" if default_text else "")
    text = f"{help or param.help} ({said})".replace("%", "%%")  # argparse %-formats help
    flags = (flags,) if isinstance(flags, str) else flags
    return p.add_argument(*flags, type=type or arg(name), default=value, help=text, **kw)


def add_rig_args(p: argparse.ArgumentParser) -> None:
    from ..rig.factory import RIG_KINDS

    p.add_argument("--rig", choices=RIG_KINDS, default="sim", help="rig backend (default: sim)")
    p.add_argument("--port", help="serial port of the board (--rig serial); found automatically when omitted")
    add_param(p, "--speed", "speed", type=parse_speed, default=None, default_text="max")
    add_param(p, "--seed", "seed", help="seed of the simulated rig and the random PWM")
    p.add_argument(
        "--sessions", default=DEFAULT_SESSIONS, help=f"folder for session files (default: {DEFAULT_SESSIONS}/)"
    )
    add_param(p, "--channel", "channel")


@contextmanager
def usage_errors(*kinds: type[BaseException]) -> Iterator[None]:
    """Turn the named errors (bad input found by a lower layer) into a one-line UsageError."""
    try:
        yield
    except kinds as exc:
        raise UsageError(str(exc)) from None


def print_json(doc: dict) -> None:
    print(json.dumps(doc, indent=2, allow_nan=False, default=str))


def warn(message: str) -> None:
    print(f"smatui: warning: {message}", file=sys.stderr)


class LoopHolder(RunListener):
    """The run's listener on the CLI: keeps the loop so a signal can stop it."""

    loop = None

    def on_loop(self, loop) -> None:
        self.loop = loop


@contextmanager
def stop_on_signals(holder: LoopHolder):
    """SIGINT and SIGTERM end the run at the next period (heaters off), instead of killing it mid-step."""

    def handler(signum, frame):
        loop = holder.loop
        if loop is not None:
            loop.request_stop(f"stopped by {signal.Signals(signum).name}")
        else:
            raise KeyboardInterrupt

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@contextmanager
def hold_bundle(registry, bundle_id: str):
    """One run per bundle and folder (``bench.hold_bundle``, the TUI's too): a second one is refused (exit 2)
    before anything is opened."""
    from ..procedures import bench

    with usage_errors(bench.BenchError):
        held = bench.hold_bundle(registry, bundle_id)
    with held:
        yield held


def check_folder(sessions, need_bytes: int = 0) -> None:
    """The sessions folder takes files and has ``need_bytes`` free, else a one-line UsageError."""
    from ..store.folder import check_sessions_folder
    from ..store.session import SessionError

    with usage_errors(SessionError):
        check_sessions_folder(sessions, need_bytes)


def check_save_model(target: str | None) -> None:
    """--save-model must be writable before a run of many minutes, not after it."""
    import os
    from pathlib import Path

    if not target:
        return
    out = Path(target)
    if out.is_dir():
        raise UsageError(f"--save-model {out} is a folder: name a file such as {out / 'model.json'}")
    if not out.parent.is_dir():
        raise UsageError(f"folder {out.parent} for --save-model does not exist: create it or pick another path")
    if not os.access(out.parent, os.W_OK):
        raise UsageError(f"folder {out.parent} for --save-model is not writable: pick another path")


def import_native_modules(with_scipy: bool = True) -> None:
    """Import the Cython-built libraries with Ctrl+C held back, then honour it.

    A KeyboardInterrupt raised inside such a module's initialisation marks the interpreter, which then
    kills itself with SIGINT at exit even though main() handled the interrupt (exit -2 instead of 1).
    ``with_scipy=False`` for a command that never needs it (a plain ``smatui run``: a second less of start-up).
    """
    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        return  # SIGINT ignored or handled by an embedding program: leave it alone
    pending: list[int] = []
    signal.signal(signal.SIGINT, lambda signum, frame: pending.append(signum))
    try:
        import numpy  # noqa: F401

        if with_scipy:
            import scipy.optimize  # noqa: F401

        from ..store import session  # noqa: F401  (h5py, through the store that owns it)
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if pending:
        raise KeyboardInterrupt


def add_override_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--override",
        metavar="'NAME: REASON'",
        help="real rig only: heat a bundle whose hot-swap checks have not passed (who and why are "
        "recorded in the session)",
    )


@dataclass(frozen=True)
class Interlock:
    """The interlock's answer for one run (the run service's plan): the session note (an override) and the warning
    to say before heating."""

    metadata: dict
    warning: str | None = None


def announce(summary: str, interlock: Interlock | None = None, quiet: bool = False) -> None:
    """What is said just before heating starts, after every input check (stderr: --json output stays clean)."""
    if interlock is not None and interlock.warning:
        warn(interlock.warning)
    if not quiet:
        print(f"smatui: heating: {summary}", file=sys.stderr)


def needs_scipy(argv: list[str]) -> bool:
    """False for a plain `smatui run` (no fit during the run); True for everything else."""
    return not ("run" in argv and "--stop-when-settled" not in argv)
