"""What every subcommand shares: the one UsageError, the exit codes, the one-line parser and output helpers.

Errors a user can cause print one line (``smatui: error: ...``) and exit with status 2, writing nothing.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager

from ..control.listener import RunListener
from ..core.errors import SmatuiError

DEFAULT_SESSIONS = "sessions"
EXIT_OK, EXIT_RUN_FAILED, EXIT_USAGE = 0, 1, 2


class UsageError(SmatuiError):
    """Bad input: one line to stderr, exit 2."""


class OneLineParser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse prints usage + message; the lab's scripts want one line
        raise UsageError(f"{message} (see '{self.prog} --help')")


def parse_speed(value: str):
    if value == "max":
        return "max"
    try:
        speed = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--speed takes 'max' or a positive number, not '{value}'") from None
    if not speed > 0 or not math.isfinite(speed):
        raise argparse.ArgumentTypeError(f"--speed must be positive, not '{value}'")
    return speed


def add_rig_args(p: argparse.ArgumentParser) -> None:
    from ..rig.factory import RIG_KINDS

    p.add_argument("--rig", choices=RIG_KINDS, default="sim", help="rig backend (default: sim)")
    p.add_argument("--port", help="serial port of the board (--rig serial); found automatically when omitted")
    p.add_argument("--speed", type=parse_speed, default=None, help="simulated rig only: 'max' (default) or N times real time")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated rig and the random PWM (default 0)")
    p.add_argument("--sessions", default=DEFAULT_SESSIONS, help=f"folder for session files (default: {DEFAULT_SESSIONS}/)")
    p.add_argument("--channel", type=int, default=0, help="wire (channel) to drive (default 0)")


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
