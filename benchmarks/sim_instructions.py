"""CPU instructions per control period of a C2 trial with logging on the simulated rig, counted by valgrind's
callgrind: the same figure on a busy machine as on a quiet one, so a change to the hot path can be compared
where benchmarks/sim_speed.py's rates swing by a third with the host's load.

Two runs (5 and 45 cycles of 550 periods each) are counted and differenced, which takes the imports, the file's
creation and the end of the run out. Needs valgrind (apt-get install valgrind); under a minute.
Run: python3 benchmarks/sim_instructions.py [--cycles 45]
"""

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

SHORT_CYCLES = 5
PERIODS_PER_CYCLE = 550  # C2: 45 s heating + 65 s cooling at the 0.2 s period

TRIAL = """
import sys, tempfile
from pathlib import Path
from smatui.core.clock import VirtualClock
from smatui.procedures.fatigue import TrialSpec, run_trial
from smatui.rig.sim import SimulatedRig
with tempfile.TemporaryDirectory() as d:
    clock = VirtualClock()
    rig = SimulatedRig(clock, seed=0)
    spec = TrialSpec("C2", 140.0, int(sys.argv[1]), "BENCH")
    res, _ = run_trial(spec, rig, clock, rig.nominal_model(), Path(d) / "b.h5")
    assert res.cycles_completed == spec.cycles, res.reason
"""


def count_instructions(cycles: int, folder: Path) -> int:
    out = folder / f"callgrind.{cycles}"
    script = folder / "trial.py"
    script.write_text(TRIAL)
    subprocess.run(
        ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable, str(script), str(cycles)],
        check=True,
        capture_output=True,
        # One BLAS thread: numpy's idle OpenBLAS threads spin under valgrind's serialised scheduling for as long as
        # it happens to run them, which moved the figure by up to 1,500 instructions a period from run to run.
        env={**os.environ, "PYTHONHASHSEED": "0", "OPENBLAS_NUM_THREADS": "1"},
    )
    totals = re.search(r"^(?:summary|totals): (\d+)", out.read_text(errors="replace"), re.MULTILINE)
    if totals is None:
        raise SystemExit(f"no instruction total in {out}: is this valgrind's callgrind?")
    return int(totals.group(1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cycles", type=int, default=45, help="cycles of the long run (the short one has 5)")
    args = ap.parse_args()
    if args.cycles <= SHORT_CYCLES:
        raise SystemExit(f"--cycles must be more than {SHORT_CYCLES}")
    if shutil.which("valgrind") is None:
        raise SystemExit("valgrind not found: install it (apt-get install valgrind), then run this again")
    with tempfile.TemporaryDirectory() as d:
        short = count_instructions(SHORT_CYCLES, Path(d))
        long = count_instructions(args.cycles, Path(d))
    periods = (args.cycles - SHORT_CYCLES) * PERIODS_PER_CYCLE
    print(f"{(long - short) / periods:.0f} instructions per control period ({periods} periods differenced)")


if __name__ == "__main__":
    main()
