"""Rig-seconds simulated per wall-second: a 100-cycle C2 trial at 140 degC on the simulated rig, with HDF5 logging.

Target: at least 5000 on a 2-core machine.   Run: python3 benchmarks/sim_speed.py [--cycles 100] [--repeat 3]
"""

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from smatui.core.clock import VirtualClock
from smatui.procedures.fatigue import TrialSpec, run_trial
from smatui.rig.sim import SimulatedRig


def one_run(cycles: int, folder: Path, k: int) -> tuple[float, float, int]:
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=k)
    t0 = time.perf_counter()
    res, path = run_trial(TrialSpec("C2", 140.0, cycles, "BENCH"), rig, clock, rig.nominal_model(), folder / f"b{k}.h5")
    wall = time.perf_counter() - t0
    return res.duration_s, wall, path.stat().st_size


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cycles", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        rates = []
        for k in range(args.repeat):
            rig_s, wall_s, size = one_run(args.cycles, Path(d), k)
            rates.append(rig_s / wall_s)
            print(
                f"run {k + 1}: {rig_s:.0f} rig-s in {wall_s:.2f} wall-s = {rig_s / wall_s:.0f} rig-s/s, file "
                f"{size / 1e6:.1f} MB"
            )
    print(
        f"rig-seconds per wall-second: median {statistics.median(rates):.0f} (min {min(rates):.0f}, max "
        f"{max(rates):.0f}); target >= 5000"
    )


if __name__ == "__main__":
    main()
