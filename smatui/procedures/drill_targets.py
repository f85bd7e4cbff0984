"""What a drill needs of each rig: make the fault, tell the true state (procedures/drills.py runs the drill).

The simulated plant makes its faults with its own ``Fault`` kinds and knows the wire's real temperature. The
emulator's harness tells the truth about the emulated hardware (``stats``: the timer registers' duties, the
model wire's temperature, emulated time), so a drill there measures what the heaters really did. On the real
board the drill can only see what the board reports in its telemetry (each wire's applied duty), so
``true_peak_temp_c`` stays unknown there.
"""

from __future__ import annotations

import threading
import time

from ..core.errors import SmatuiError


class DrillError(SmatuiError):
    """A drill cannot run here (unknown fault, a fault this rig cannot make, ...): the message says why."""


class DrillTarget:
    """What the drill needs of a rig: make the fault, tell the true state. Subclasses per backend."""

    knows_true_temp = False
    flood_frames = 0  # frames the serial-flood drill sent

    def __init__(self, rig) -> None:
        self.rig = rig

    def inject(self, fault: str, channel: int, t_s: float) -> None:
        raise DrillError(f"the {self.rig.info.backend} rig cannot make the {fault} fault")

    def counters(self) -> dict:
        """The rig's own counts that show a fault happened (I2C recoveries, frames, reboots); {} where it has none."""
        return {}

    def silence(self, on: bool) -> None:
        """Stop (or restart) everything the host sends, as a dead process would."""

    def state(self) -> tuple[float | None, tuple[float, ...], tuple[float, ...] | None]:
        """(rig time or None, the heaters' real duties, the wires' real temperatures or None)."""
        return None, tuple(self.rig.applied_duties), None


class SimulatedTarget(DrillTarget):
    knows_true_temp = True
    KINDS = {
        "detached-tc": "detached_tc",
        "tc-open": "open_tc",
        "i2c-stuck": "i2c_stuck",
        "load-cell-stuck": "load_cell_stuck",
        "board-reset": "board_reset",
        "serial-flood": "serial_flood",
        "mosfet-stuck": "mosfet_stuck",
        "mosfet-stuck-other": "mosfet_stuck",
        "weak-supply": "weak_supply",
        "tc-swapped": "tc_swapped",
    }

    def inject(self, fault: str, channel: int, t_s: float) -> None:
        from ..rig.sim_faults import FAULT_KINDS, Fault

        kind = self.KINDS.get(fault)
        if kind is None or kind not in FAULT_KINDS:
            raise DrillError(f"the simulated rig cannot make the {fault} fault")
        n = self.rig.info.n_channels
        if fault == "mosfet-stuck-other":
            channel = other_channel(channel, n)
        self.rig.inject(Fault(kind, channel, at_s=t_s, scale=WEAK_SUPPLY_SCALE, other=other_channel(channel, n)))

    def counters(self) -> dict:
        return {"board_resets": len(self.rig._reset_handled)}  # board_reset faults the plant has applied

    def state(self):
        return self.rig.true_state()


def other_channel(channel: int, n_channels: int) -> int:
    """The wire the two-wire drills (mosfet-stuck-other, tc-swapped) involve besides the run's own."""
    return (channel + 1) % n_channels


WEAK_SUPPLY_SCALE = 0.3  # the weak-supply drill: 30 % of the heat reaches the wire (T_SET cannot be held)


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
        "mosfet-stuck": "mosfet_stuck {ch} 1",
        "mosfet-stuck-other": "mosfet_stuck {other} 1",
        "weak-supply": "supply_scale 0 " + f"{WEAK_SUPPLY_SCALE:.4f}",
        "tc-swapped": "tc_swap {ch} {other}",
    }
    COUNTERS = ("t_s", "sda_releases", "board_resets", "host_frames", "mcu_telemetry_frames", "supply_on")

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
        self.harness.command(command.format(ch=channel, other=other_channel(channel, self.rig.info.n_channels)))

    def counters(self) -> dict:
        st = self.harness.stats()
        return {k: st[k] for k in self.COUNTERS if k in st}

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


def target_for(rig) -> DrillTarget:
    backend = rig.info.backend
    if backend == "sim":
        return SimulatedTarget(rig)
    if backend == "emulated":
        return EmulatedTarget(rig)
    return BoardTarget(rig)
