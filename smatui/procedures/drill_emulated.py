"""Drill targets for the board: the firmware in the emulator (faults through its harness) and the real board.

The emulator's harness tells the truth about the emulated hardware (``stats``: the timer registers' duties,
the model wire's temperature, emulated time), so a drill there measures what the heaters really did. On the
real board the drill can only see what the board reports in its telemetry (each wire's applied duty), so
``true_peak_temp_c`` stays unknown there.
"""

from __future__ import annotations

import threading
import time

from .drills import DrillError, DrillTarget

FLOOD_S = 2.0  # how long the serial-flood drill floods the link
# 14 PINGs of 7 bytes every 10 ms: 9800 B/s, 85 % of what 115200 baud carries. A faster flood would only fill the
# host's own output buffer and block its writes (a host problem, which the drill does not test).
FLOOD_FRAMES_PER_10MS = 14


class BoardTarget(DrillTarget):
    """The real board: only the safe drills (stalled-loop, host-killed), watched through its telemetry."""

    def silence(self, on: bool) -> None:
        self.rig.hold_transmission(on)

    def state(self):
        tel = self.rig.last_telemetry()
        if tel is None:
            return None, tuple(self.rig.applied_duties), None
        return tel.t_ms / 1000.0, tuple(w.duty / 10000.0 for w in tel.wires), None


class EmulatedTarget(BoardTarget):
    """The firmware in simavr: every drill, with the harness as the witness."""

    knows_true_temp = True
    COMMANDS = {
        "detached-tc": "detach {ch} 1",
        "tc-open": "open {ch} 1",
        "i2c-stuck": "sda_stuck 0 1",
        "load-cell-stuck": "hx_stuck_low 0 1",
        "board-reset": "board_reset 0 1",
    }

    def __init__(self, rig) -> None:
        super().__init__(rig)
        self.harness = rig.harness
        self._flood: threading.Thread | None = None
        self.flood_frames = 0

    def inject(self, fault: str, channel: int, t_s: float) -> None:
        if fault == "serial-flood":
            self._flood = threading.Thread(target=self._flood_link, name="smatui-drill-flood", daemon=True)
            self._flood.start()
            return
        command = self.COMMANDS.get(fault)
        if command is None:
            raise DrillError(f"the emulated rig cannot make the {fault} fault")
        self.harness.command(command.format(ch=channel))

    def _flood_link(self) -> None:
        """Valid PING frames at 85 % of the line rate for FLOOD_S, interleaved with the loop's own commands."""
        next_t = time.monotonic()
        end = next_t + FLOOD_S
        while next_t < end:
            try:
                for _ in range(FLOOD_FRAMES_PER_10MS):
                    self.rig.send_ping_nowait()
                    self.flood_frames += 1
            except Exception:  # noqa: BLE001 - the drill judges the outcome from the telemetry, not from here
                return
            next_t += 0.01
            time.sleep(max(0.0, next_t - time.monotonic()))

    def state(self):
        st = self.harness.stats()
        return st["t_s"], tuple(st["duty"]), tuple(st["temp_c"])
