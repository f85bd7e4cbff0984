"""A session's sample rows waiting for the next flush, and when that flush is due.

Part of the compiled hot path (smatui/core/hot_path.py): the control loop adds a row every period, and a call into
compiled code from compiled code costs a fraction of one into the session writer's Python. The writer
(session.py) owns the buffer, turns its rows into arrays and writes them; nothing here touches the file.
"""

from __future__ import annotations

import time


class RowBuffer:
    def __init__(self, block_rows: int, interval_s: float) -> None:
        self.rows: list[tuple] = []
        self.block_rows = block_rows
        self.interval_s = interval_s  # wall-clock: at most this much recorded data is at risk in a host crash
        self.flushed_at = time.monotonic()

    def add(self, row: tuple) -> bool:
        """Buffer one row; True when the buffer is full or the last flush is ``interval_s`` old (flush now)."""
        rows = self.rows
        rows.append(row)
        return len(rows) >= self.block_rows or time.monotonic() - self.flushed_at >= self.interval_s

    def take(self) -> list[tuple]:
        """The buffered rows, leaving the buffer empty."""
        rows = self.rows
        self.rows = []
        return rows

    def flushed(self) -> None:
        self.flushed_at = time.monotonic()
