"""TUI timing figures: control-loop lateness with the TUI redrawing, start-up time, memory over a run.

Prints (does not assert):
1. lateness p50/p99/max of the control loop over 600 real-time periods at 5 Hz (120 s of wall time) while the
   TUI runs headless on the fatigue screen and redraws its live traces at the UI rate;
2. start-up time to the first screen (fresh interpreter: imports, rig, first render), median of 5;
3. RSS before and after a 100-cycle full-speed run in the TUI.

    python3 benchmarks/tui_lateness.py [--periods 600] [--skip-lateness]
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

STARTUP_SNIPPET = r"""
import time
t0 = time.perf_counter()
import asyncio, tempfile
from pathlib import Path
from smatui.tui.app import SmaApp
from smatui.tui.settings import TuiSettings
from smatui.tui.screens.home import HomeScreen

async def main():
    d = Path(tempfile.mkdtemp())
    app = SmaApp(TuiSettings(sessions_dir=d / "sessions", rig_poll_hz=0))
    async with app.run_test(size=(120, 40)) as pilot:
        while not isinstance(app.screen, HomeScreen) or not app.screen.is_mounted:
            await asyncio.sleep(0.001)
        await pilot.pause()
        print(time.perf_counter() - t0)

asyncio.run(main())
"""


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


async def wait_until(pilot, cond, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise TimeoutError("benchmark step took too long")
        await pilot.pause(0.05)


async def start_fatigue(app, pilot, controller: str, cycles: int, bundle: str = "BENCH"):
    from smatui.store.bundles import BundleRecord

    app.registry.register(BundleRecord(id=bundle, operator="bench"))
    app.open_step("fatigue", bundle)
    await pilot.pause()
    screen = app.screen
    screen.query_one("#controller").value = controller
    screen.query_one("#cycles").value = str(cycles)
    await pilot.pause()
    await pilot.press("ctrl+s")
    await wait_until(pilot, lambda: screen.phase != "setup", 10)
    return screen


async def lateness(periods: int) -> np.ndarray:
    from smatui.store.session import read_session
    from smatui.tui.app import SmaApp
    from smatui.tui.settings import TuiSettings

    d = Path(tempfile.mkdtemp())
    app = SmaApp(TuiSettings(sessions_dir=d / "sessions", speed=1.0, rig_poll_hz=2.0))
    async with app.run_test(size=(120, 50)) as pilot:
        screen = await start_fatigue(app, pilot, "C2", 100)
        redraws = 0
        while screen.runner.loop is None or screen.runner.loop.result.samples < periods:
            await pilot.pause(0.25)
            redraws += 1
        screen.runner.stop("benchmark done")
        await wait_until(pilot, lambda: screen.phase == "finished", 10)
        path = screen.session_path
    lat = read_session(path).samples["lateness_s"][:periods].astype(float)
    return lat


async def memory_run(cycles: int) -> tuple[float, float, float, float, float]:
    from smatui.tui.app import SmaApp
    from smatui.tui.settings import TuiSettings

    d = Path(tempfile.mkdtemp())
    app = SmaApp(TuiSettings(sessions_dir=d / "sessions", rig_poll_hz=0))
    async with app.run_test(size=(120, 50)) as pilot:
        await pilot.pause()
        before = rss_mb()
        t0 = time.perf_counter()
        screen = await start_fatigue(app, pilot, "C1", cycles)
        peak = before
        while screen.phase != "finished":
            await pilot.pause(0.1)
            peak = max(peak, rss_mb())
        wall = time.perf_counter() - t0
        after = rss_mb()
        assert len(screen.cycle_nums) == cycles, screen.fault_text
        # A second run on a fresh screen: growth here would be a leak, not one-off imports and caches.
        app.pop_screen()
        await pilot.pause()
        screen = await start_fatigue(app, pilot, "C1", cycles, bundle="BENCH2")
        await wait_until(pilot, lambda: screen.phase == "finished", 600)
        await pilot.pause(0.5)
        second = rss_mb()
    return before, peak, after, wall, second


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=600)
    ap.add_argument("--cycles", type=int, default=100)
    ap.add_argument("--skip-lateness", action="store_true")
    args = ap.parse_args()

    starts = []
    for _ in range(5):
        out = subprocess.run([sys.executable, "-c", STARTUP_SNIPPET], capture_output=True, text=True, check=True)
        starts.append(float(out.stdout.strip().splitlines()[-1]))
    print(
        "start-up to first screen (fresh interpreter, imports included): median "
        f"{statistics.median(starts) * 1000:.0f} ms, "
        f"min {min(starts) * 1000:.0f} ms, max {max(starts) * 1000:.0f} ms over 5"
    )

    before, peak, after, wall, second = asyncio.run(memory_run(args.cycles))
    print(
        f"RSS around a {args.cycles}-cycle C1 140 degC full-speed run in the TUI: before {before:.1f} MB, "
        f"peak {peak:.1f} MB, after {after:.1f} MB (run took {wall:.1f} s of wall time); "
        f"after a second {args.cycles}-cycle run {second:.1f} MB"
    )

    if not args.skip_lateness:
        lat = asyncio.run(lateness(args.periods)) * 1000.0
        print(
            f"control-loop lateness over {len(lat)} real-time periods at 5 Hz, TUI headless and redrawing: "
            f"p50 {np.percentile(lat, 50):.3f} ms, p99 {np.percentile(lat, 99):.3f} ms, max {lat.max():.3f} ms"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
