"""Start-up of `smatui run`: seconds from the first smatui import to the control loop's start, and which of
scipy / matplotlib are loaded by then (issue 14: about 0.9 s of imports before; neither is needed to heat).

Run: python benchmarks/startup_imports.py [--repeat 5]
"""

import argparse
import json
import statistics
import subprocess
import sys
import tempfile

PROBE = r"""
import json, sys, time
t0 = time.perf_counter()
import smatui.control.loop as loop
original = loop.ControlLoop.run
seen = {}
def run(self):
    seen["to_loop_s"] = time.perf_counter() - t0
    seen["loaded"] = sorted(n for n in ("scipy", "matplotlib") if n in sys.modules)
    return original(self)
loop.ControlLoop.run = run
from smatui.cli import main
main(sys.argv[1:])
print(json.dumps(seen))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    for extra in ([], ["--stop-when-settled"]):
        times, loaded = [], None
        for _ in range(args.repeat):
            with tempfile.TemporaryDirectory() as d:
                argv = ["run", "--sessions", d, "--quiet", "--speed", "max", "--controller", "C2", "--t-set", "140"]
                argv += ["--cycles", "1", "--bundle", "B01", *extra]
                out = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True, check=True)
                doc = json.loads(out.stdout.strip().splitlines()[-1])
                times.append(doc["to_loop_s"])
                loaded = doc["loaded"]
        label = "smatui run " + (" ".join(extra) or "(plain)")
        print(
            f"{label}: imports and set-up before the loop {statistics.median(times):.2f} s median "
            f"(min {min(times):.2f}, max {max(times):.2f}); loaded by then: {', '.join(loaded) or 'neither'}"
        )


if __name__ == "__main__":
    main()
