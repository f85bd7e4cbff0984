"""Peak memory of reading a large calibration CSV (``t_s,temp_c,duty``), as ``smatui calibrate --from-csv`` does.

Writes a CSV of N rows (default 10 million, ~234 MB), then reads it with
``smatui.analysis.importers.read_calibration`` in a fresh child process and prints the child's peak RSS,
the RSS of a child that only imports smatui (the baseline), and the ratio of the difference to the file size.
Target: under 4x the file size.   Run: python3 benchmarks/csv_memory.py [--rows 10000000] [--fit]
(--fit also runs the model fit on the data, the rest of ``calibrate --from-csv``.)
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

CHILD = """
import resource, sys, time
from smatui.analysis.importers import read_calibration
from smatui.control.calibration import calibrate
t0 = time.perf_counter()
if sys.argv[1] != "-":
    data = read_calibration(sys.argv[1])
    n = len(data.t_s)
    if sys.argv[2] == "fit":
        calibrate(data.temp_c, data.duty, dt_s=0.2)
else:
    n = 0
print(n, time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
"""


def write_csv(path: str, rows: int, chunk: int = 500_000) -> None:
    """A random-PWM-like log at 0.2 s: first-order wire temperature driven by held random duties."""
    rng = np.random.default_rng(0)
    temp = 35.0
    with open(path, "w") as fh:
        fh.write("t_s,temp_c,duty\n")
        for start in range(0, rows, chunk):
            n = min(chunk, rows - start)
            duty = np.repeat(rng.uniform(0, 0.6, n // 20 + 1), 20)[:n]
            temps = np.empty(n)
            for k in range(n):  # a1*T + a2*u + a3 (the paper's model), with sensor noise below
                temp = 0.9842 * temp + 5.844 * duty[k] + 0.5555
                temps[k] = temp
            temps += rng.normal(0, 0.1, n)
            t = (np.arange(start, start + n) * 0.2).round(1)
            block = np.column_stack([t, temps, duty])
            np.savetxt(fh, block, fmt=("%.1f", "%.3f", "%.4f"), delimiter=",")


def child(path: str, fit: bool) -> tuple[int, float, int]:
    out = subprocess.run(
        [sys.executable, "-c", CHILD, path, "fit" if fit else "read"], capture_output=True, text=True, check=True
    ).stdout.split()
    return int(out[0]), float(out[1]), int(out[2])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=10_000_000)
    ap.add_argument("--fit", action="store_true", help="also fit the model (the whole calibrate --from-csv)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "cal.csv")
        t0 = time.perf_counter()
        write_csv(path, args.rows)
        size = os.path.getsize(path)
        print(f"wrote {args.rows:,} rows, {size / 1e6:.1f} MB in {time.perf_counter() - t0:.1f} s")
        _, _, base = child("-", False)
        n, secs, peak = child(path, args.fit)
        extra = peak - base
        print(f"read {n:,} rows in {secs:.1f} s{' (with the fit)' if args.fit else ''}")
        print(
            f"peak RSS {peak / 1e6:.0f} MB; imports alone {base / 1e6:.0f} MB; "
            f"for the data {extra / 1e6:.0f} MB = {extra / size:.2f}x the file size (target < 4x)"
        )


if __name__ == "__main__":
    main()
