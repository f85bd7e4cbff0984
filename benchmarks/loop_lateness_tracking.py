"""Control-loop lateness at 5 Hz while AprilTag tracking runs at camera rate in its own process.

A 200 ms loop sleeps to absolute deadlines with ``RealClock.sleep_until``; lateness = wake - deadline.
``TrackerRunner`` renders and tracks synthetic camera frames at 30 fps in a child process; each period
the loop sets the tip position (as the simulated plant would) and polls the results.
Target: p99 under 2 ms, max under 10 ms.

The machine is shared, so other load moves the figures. To separate that from tracking, the run
alternates blocks of 25 periods with tracking on and paused (same process, same minute of load);
``--no-baseline`` runs tracking only.

    python3 benchmarks/loop_lateness_tracking.py [--periods 300] [--size 640x480] [--fps 30] [--no-baseline]
                                                 [--normal-priority]

The loop is prepared as ControlLoop prepares a real-time run (smatui/control/realtime.py: GC frozen, 1 ms
GIL switch interval, SCHED_FIFO where the OS allows it); ``--normal-priority`` shows the loop without it.

Takes periods x 0.2 s (twice that with the interleaved baseline).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402

from smatui.core.clock import RealClock  # noqa: E402
from smatui.vision.cameras import SceneConfig  # noqa: E402
from smatui.vision.runner import SyntheticSpec, TrackerRunner  # noqa: E402

PERIOD_S = 0.2
BLOCK = 25


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _load() -> str:
    return "load average " + " ".join(f"{v:.2f}" for v in os.getloadavg())


def summary(lat_ms: np.ndarray) -> str:
    return (
        f"{len(lat_ms)} periods: lateness p50 {np.percentile(lat_ms, 50):.3f} ms, "
        f"p99 {np.percentile(lat_ms, 99):.3f} ms, max {lat_ms.max():.3f} ms"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=300, help="periods with tracking on (default 300)")
    ap.add_argument("--size", default="640x480", help="synthetic camera frame size WxH")
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--no-baseline", action="store_true", help="no interleaved blocks with tracking paused")
    ap.add_argument(
        "--normal-priority",
        action="store_true",
        help="skip what ControlLoop does on a real clock (GC freeze, SCHED_FIFO where allowed)",
    )
    args = ap.parse_args()
    policy = "normal priority (--normal-priority)"
    if not args.normal_priority:
        # Exactly what the product's ControlLoop does at the start of a real-time run.
        from smatui.control.realtime import prepare_process, raise_thread_priority

        prepare_process()
        policy = raise_thread_priority()
    w, h = (int(v) for v in args.size.lower().split("x"))
    cfg = SceneConfig(width=w, height=h, fps=args.fps)
    print(f"before: {_load()}; loop: {policy}")
    runner = TrackerRunner(SyntheticSpec(cfg, live=True), tag_size_mm=cfg.tag_size_mm).start()
    on, off, points = [], [], []
    cpu_on = wall_on = 0.0
    try:
        pid = runner.pid
        time.sleep(1.0)  # let the camera settle into its rate
        runner.poll()
        clock = RealClock()
        total = args.periods if args.no_baseline else 2 * args.periods
        t0 = clock.now() + PERIOD_S
        tracking = True
        cpu_mark, wall_mark = _cpu_s(pid), time.perf_counter()
        for k in range(total):
            if not args.no_baseline and k % BLOCK == 0 and k > 0:
                if tracking:
                    cpu_on += _cpu_s(pid) - cpu_mark
                    wall_on += time.perf_counter() - wall_mark
                    runner.pause()
                else:
                    runner.resume()
                    cpu_mark, wall_mark = _cpu_s(pid), time.perf_counter()
                tracking = not tracking
            deadline = t0 + k * PERIOD_S
            clock.sleep_until(deadline)
            (on if tracking else off).append((clock.now() - deadline) * 1e3)
            # The loop's own work with tracking: move the tip (a lift cycle every 10 s), take the results.
            dy = 12.5 * (1 - math.cos(2 * math.pi * (k * PERIOD_S) / 10.0))
            runner.set_tip(0.1 * dy, dy)
            if k % 50 == 0:
                runner.set_rest()
            points += runner.poll()
        if tracking:
            cpu_on += _cpu_s(pid) - cpu_mark
            wall_on += time.perf_counter() - wall_mark
        points += runner.poll(0.2)
    finally:
        runner.stop()
    det = sum(p.detected for p in points)
    rate = len(points) / wall_on if wall_on else float("nan")
    print(f"tracking {w}x{h} at {args.fps:g} fps in a child process: {summary(np.array(on))}")
    print(
        f"  tracked {len(points)} frames ({rate:.1f} fps while on, {det / max(len(points), 1):.0%} detected), "
        f"tracker CPU {100 * cpu_on / wall_on:.0f} % of one core while on"
    )
    if off:
        print(f"same run, tracking paused (baseline): {summary(np.array(off))}")
    print(f"after: {_load()}; target with tracking: p99 < 2 ms, max < 10 ms")
    if runner.error:
        print(f"tracker error: {runner.error}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
