"""Link round trip through the emulated firmware, the firmware's loop time in CPU cycles, and its flash/RAM use.

    python3 benchmarks/link_roundtrip.py [--pings 300] [--seconds 3]

Round trip: a PING frame from SerialRig to the firmware in simavr and its ACK back (pty, emulated UART at
115200 baud, the firmware's main loop). Loop time: the emulator counts the cycles the firmware's D13 "busy"
pin is high (main-loop work) and the cycles the CPU is awake (work plus interrupts), per 100 ms telemetry
period, while the host drives all four wires as the control loop would.
"""

from __future__ import annotations

import argparse
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from smatui.rig.emulated import ensure_built, firmware_dir, open_emulated_rig  # noqa: E402


def pct(values, q):
    values = sorted(values)
    return values[min(len(values) - 1, int(round(q / 100 * (len(values) - 1))))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pings", type=int, default=300)
    ap.add_argument(
        "--seconds", type=float, default=3.0, help="how long to drive the heaters for the loop-time figures"
    )
    args = ap.parse_args()

    ensure_built()
    size = subprocess.run(
        ["make", "-C", str(firmware_dir()), "-s", "size"], capture_output=True, text=True, check=True
    ).stdout
    m = re.search(r"flash (\d+) bytes.*RAM (\d+) bytes", size)
    print(
        f"firmware: flash {int(m.group(1))} bytes of 65536 budget (ATmega2560 has 262144), "
        f"static RAM {int(m.group(2))} bytes of 4096 budget (chip has 8192)"
    )

    rig = open_emulated_rig()
    try:
        for _ in range(10):
            rig.ping()
        rtts = []
        for _ in range(args.pings):
            rtts.append(rig.ping() * 1000)
            time.sleep(0.005)
        print(
            f"link round trip (PING -> ACK, {len(rtts)} pings): median {statistics.median(rtts):.2f} ms, "
            f"p95 {pct(rtts, 95):.2f} ms, p99 {pct(rtts, 99):.2f} ms, max {max(rtts):.2f} ms"
        )

        before = rig.harness.stats()
        t_end = time.monotonic() + args.seconds
        k = 0
        while time.monotonic() < t_end:
            rig.set_duties([0.2 + 0.1 * ((k + i) % 4) for i in range(4)])
            rig.read_sample()
            k += 1
            time.sleep(0.2)
        st = rig.harness.stats()
        link = rig.link_stats()
    finally:
        rig.close()

    period_cycles = st["f_cpu"] * st["window_s"]
    # Means over the driving phase only (the harness keeps running totals); the maxima cover the whole run.
    n = st["windows"] - before["windows"]
    for key in ("busy_cycles_mean", "awake_cycles_mean"):
        st[key] = (st[key] * st["windows"] - before[key] * before["windows"]) / max(1, n)
    st["windows"] = n
    print(
        f"firmware loop time per {st['window_s'] * 1000:.0f} ms period ({period_cycles:.0f} cycles at 16 MHz), "
        f"over {st['windows']} periods:"
    )
    print(
        f"  main-loop work (busy pin): mean {st['busy_cycles_mean']:.0f} cycles "
        f"({100 * st['busy_cycles_mean'] / period_cycles:.1f}%), "
        f"max {st['busy_cycles_max']:.0f} cycles ({100 * st['busy_cycles_max'] / period_cycles:.1f}%)"
    )
    print(
        f"  CPU awake (work + interrupts): mean {st['awake_cycles_mean']:.0f} cycles "
        f"({100 * st['awake_cycles_mean'] / period_cycles:.1f}%), "
        f"max {st['awake_cycles_max']:.0f} cycles"
    )
    print(f"  longest single loop pass: {st['busy_pulse_max']} cycles ({st['busy_pulse_max'] / 16:.0f} us)")
    print(
        f"emulator pace: {st['realtime_factor']:.3f}x real time; frames host->MCU "
        f"{st['host_frames'] - before['host_frames']} "
        f"in {args.seconds:.0f} s; link: {link['crc_errors']} CRC errors, {link['lost_frames']} lost frames"
    )


if __name__ == "__main__":
    main()
