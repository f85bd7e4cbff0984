"""Rig-seconds simulated per wall-second and per CPU-second: a 100-cycle C2 trial at 140 degC on the simulated
rig, with HDF5 logging, in this process.

Target (issue 14, section 5): at least 20000 rig-s per CPU-second. The machine may be shared: the CPU figure
(time.process_time) is the one to compare; the wall figure also counts time other processes took from this one.
Run: python3 benchmarks/sim_speed.py [--cycles 100] [--repeat 3]
"""

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import smatui
from smatui.core.clock import VirtualClock
from smatui.procedures.fatigue import TrialSpec, run_trial
from smatui.rig.sim import SimulatedRig

TARGET = 20000


def one_run(cycles: int, folder: Path, k: int) -> tuple[float, float, float, int]:
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=k)
    w0, c0 = time.perf_counter(), time.process_time()
    res, path = run_trial(TrialSpec("C2", 140.0, cycles, "BENCH"), rig, clock, rig.nominal_model(), folder / f"b{k}.h5")
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    return res.duration_s, wall, cpu, path.stat().st_size


def _summary(rates: list[float]) -> str:
    return f"median {statistics.median(rates):.0f} (min {min(rates):.0f}, max {max(rates):.0f})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cycles", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    why = smatui.HOT_PATH_NOT_COMPILED
    print(
        "hot path (loop, supervisor, simulated rig and plant): "
        + ("compiled by mypyc" if why is None else f"Python ({why})")
    )
    with tempfile.TemporaryDirectory() as d:
        per_wall, per_cpu = [], []
        for k in range(args.repeat):
            rig_s, wall_s, cpu_s, size = one_run(args.cycles, Path(d), k)
            per_wall.append(rig_s / wall_s)
            per_cpu.append(rig_s / cpu_s)
            print(
                f"run {k + 1}: {rig_s:.0f} rig-s in {wall_s:.2f} wall-s ({rig_s / wall_s:.0f} rig-s/s), "
                f"{cpu_s:.2f} CPU-s ({rig_s / cpu_s:.0f} rig-s/CPU-s), file {size / 1e6:.1f} MB"
            )
    print(f"rig-seconds per wall-second: {_summary(per_wall)}")
    print(f"rig-seconds per CPU-second:  {_summary(per_cpu)}; target >= {TARGET}")


if __name__ == "__main__":
    main()
