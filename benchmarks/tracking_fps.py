"""Tracking speed: AprilTag frames per second at 640x480 and 1280x720 (one thread, this process).

Frames come from the synthetic camera (tag36h11, 25 mm tag at 400 mm, blur and noise); the figure
is detection + pose + displacement per frame (``Tracker.process``), rendering excluded.

    python3 benchmarks/tracking_fps.py [--seconds 2] [--decimate 2.0 1.0]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from smatui.vision.cameras import SceneConfig, SyntheticCamera  # noqa: E402
from smatui.vision.tracker import Tracker  # noqa: E402


def measure(width: int, height: int, decimate: float, seconds: float) -> tuple[float, float, float]:
    cam = SyntheticCamera(SceneConfig(width=width, height=height, seed=1))
    frames = [cam.render(0.2 * i, 1.0 * i, index=i, t_s=i / 30) for i in range(30)]
    t0 = time.perf_counter()
    for f in frames[:5]:
        cam.render(0, 0, index=f.index)
    render_ms = (time.perf_counter() - t0) / 5 * 1e3
    with Tracker(25.0, cam.intrinsics, quad_decimate=decimate) as tr:
        tr.process(frames[0])  # rest pose and warm-up
        n = detected = 0
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            p = tr.process(frames[n % len(frames)])
            detected += p.detected
            n += 1
        dt = time.perf_counter() - t0
    return n / dt, detected / n, render_ms


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--decimate", type=float, nargs="+", default=[2.0, 1.0])
    args = ap.parse_args()
    print(f"{'size':>10} {'decimate':>8} {'fps':>8} {'ms/frame':>9} {'detected':>9} {'render ms':>10}")
    for w, h in ((640, 480), (1280, 720)):
        for dec in args.decimate:
            fps, ratio, render_ms = measure(w, h, dec, args.seconds)
            print(f"{w:>5}x{h:<4} {dec:>8.1f} {fps:8.1f} {1e3 / fps:9.2f} {ratio:9.0%} {render_ms:10.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
