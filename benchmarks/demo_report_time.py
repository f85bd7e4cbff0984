"""Wall time of `smatui demo` (14 trials x 100 cycles, plus the validation lifts) and of `smatui report` over it.

Targets: report under 2 s.   Run: python3 benchmarks/demo_report_time.py [--lift-cycles 20] [--repeat 3]
"""

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def timed(args: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "smatui.cli", *args], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--lift-cycles", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        sessions = Path(d) / "demo"
        demo_s = timed(["demo", "--sessions", str(sessions), "--lift-cycles", str(args.lift_cycles)])
        print(f"smatui demo (14 fatigue trials of 100 cycles, 2 lifts of {args.lift_cycles} cycles): {demo_s:.1f} s")
        fatigue_only = timed(["demo", "--sessions", str(Path(d) / "demo2"), "--lift-cycles", "0"])
        print(f"smatui demo --lift-cycles 0 (the 14 fatigue trials only): {fatigue_only:.1f} s")
        for label, extra in (
            ("terminal", []),
            ("--json", ["--json"]),
            ("--out (Markdown + PNG)", ["--out", str(Path(d) / "r")]),
        ):
            times = [timed(["report", str(sessions), *extra]) for _ in range(args.repeat)]
            print(
                f"smatui report over 14 trials + 2 lifts, {label}: median {statistics.median(times):.2f} s "
                f"(min {min(times):.2f}); target < 2 s"
            )


if __name__ == "__main__":
    main()
