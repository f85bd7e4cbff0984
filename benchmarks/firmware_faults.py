"""How fast the firmware reacts to the board-side faults of issue 10, measured in the emulator (emulated seconds).

    python3 benchmarks/firmware_faults.py

- heat expiry: duty 0.3 set once, then only the reader thread's PINGs: last SET_DUTY -> every PWM 0;
- ping flood: 2 s of PINGs at 85 % of the line rate: telemetry frames per second during it, answers dropped, resets;
- stuck SDA: injected -> bus recovered (i2c_recoveries counter) -> all four wires healthy again;
- chip reset: MCP9600 back to 18-bit -> re-configured (chip_resets counter);
- HX711 stuck low: injected -> FORCE_STUCK in telemetry.
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from smatui.rig import protocol as p  # noqa: E402
from smatui.rig.base import RigStatus  # noqa: E402
from smatui.rig.emulated import open_emulated_rig  # noqa: E402


def trace_events(path):
    out = []
    for line in Path(path).read_text().splitlines():
        t, *rest = line.split()
        out.append((float(t), rest))
    return out


def until(cond, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.005)
    return False


def heat_expiry(tmp: Path) -> None:
    trace = tmp / "expiry.txt"
    rig = open_emulated_rig(trace=trace)
    try:
        for _ in range(10):
            rig.set_duties([0.3] * 4)
            rig.read_sample()
        time.sleep(1.5)
    finally:
        rig.close()
    ev = trace_events(trace)
    last = max(t for t, e in ev if e[:2] == ["host", "0x02"] and t < ev[-1][0] - 1.0)
    off = sorted(t for t, e in ev if e[0] == "duty" and float(e[2]) == 0 and t > last)[:4]
    print(f"heat expiry (pings only): every PWM 0 {max(off) - last:.3f} s after the last SET_DUTY (watchdog 0.500 s)")


def ping_flood() -> None:
    rig = open_emulated_rig()
    stop = threading.Event()

    def flood():
        fd = os.open(rig.port, os.O_WRONLY | os.O_NOCTTY)
        enc = p.Encoder()
        next_t = time.monotonic()
        while not stop.is_set():
            os.write(fd, b"".join(enc.frame(p.T_PING)[1] for _ in range(14)))
            next_t += 0.01
            time.sleep(max(0.0, next_t - time.monotonic()))
        os.close(fd)

    try:
        rig.read_sample()
        n0, st0 = len(rig.telemetry_history()), rig.harness.stats()
        th = threading.Thread(target=flood, daemon=True)
        th.start()
        time.sleep(2.0)
        stop.set()
        th.join()
        st1 = rig.harness.stats()
        tel = [t for _, t in rig.telemetry_history()[n0:]]
        span_s = (tel[-1].t_ms - tel[0].t_ms) / 1000 if len(tel) > 1 else float("nan")
        print(
            f"ping flood: {st1['host_frames'] - st0['host_frames']} PINGs in 2 s; telemetry "
            f"{(len(tel) - 1) / span_s:.1f} "
            f"frames/s (period 100 ms); answers dropped {tel[-1].tx_dropped}; board resets "
            f"{'none' if rig.link_ok else rig.link_stats()['link_lost_reason']}; loop busy max "
            f"{st1['busy_cycles_max'] / 16e3:.1f} ms per 100 ms"
        )
    finally:
        stop.set()
        rig.close()


def sda_and_chip_reset_and_hx() -> None:
    rig = open_emulated_rig()
    try:
        until(lambda: rig.read_sample().channel_status == (0, 0, 0, 0))
        t0 = rig.harness.stats()["t_s"]
        rig.harness.set_sda_stuck(True)
        until(lambda: rig.last_telemetry().i2c_recoveries >= 1)
        t1 = rig.harness.stats()["t_s"]
        until(lambda: rig.read_sample().channel_status == (0, 0, 0, 0))
        t2 = rig.harness.stats()["t_s"]
        print(
            f"stuck SDA: bus recovered within {t1 - t0:.3f} s (as seen by the host), all wires healthy again "
            f"{t2 - t0:.3f} s after the fault"
        )
        t0 = rig.harness.stats()["t_s"]
        rig.harness.reset_chip(2)
        until(lambda: rig.last_telemetry().chip_resets[2] >= 1)
        print(
            f"chip reset to 18-bit: re-configured within {rig.harness.stats()['t_s'] - t0:.3f} s (re-check round 1 s)"
        )
        t0 = rig.harness.stats()["t_s"]
        rig.harness.set_hx_stuck_low(True)
        until(lambda: rig.read_sample().status & RigStatus.FORCE_STUCK)
        print(f"HX711 stuck low: FORCE_STUCK seen by the host within {rig.harness.stats()['t_s'] - t0:.3f} s")
    finally:
        rig.close()


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        heat_expiry(Path(tmp))
    ping_flood()
    sda_and_chip_reset_and_hx()


if __name__ == "__main__":
    main()
