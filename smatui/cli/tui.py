"""``smatui`` without a subcommand: the TUI (Textual loads only here)."""

from __future__ import annotations


def cmd_tui(args) -> int:
    from ..tui.app import run_app

    return run_app(rig=args.rig, port=args.port, sessions=args.sessions, speed=args.speed, camera=args.camera)
