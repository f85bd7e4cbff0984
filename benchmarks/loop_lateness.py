"""Real-time control-loop lateness at 5 Hz on the simulated rig (RealClock, absolute deadlines), with HDF5 logging.

Target: p99 under 1 ms.   Run: python3 benchmarks/loop_lateness.py [--periods 600]   (takes periods/5 seconds)
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np

from smatui.control.generators import C2Generator, C2Params
from smatui.control.listener import RunListener
from smatui.control.loop import ControlLoop, LoopConfig
from smatui.control.supervisor import Supervisor
from smatui.core.clock import RealClock
from smatui.rig.sim import SimulatedRig
from smatui.store.session import SessionWriter


class _StopAfter(RunListener):
    def __init__(self, periods: int) -> None:
        self.periods = periods

    def on_loop(self, loop) -> None:
        self.loop = loop

    def on_step(self, rec) -> None:
        if rec.t_s >= self.periods * 0.2 - 1e-6:
            self.loop.request_stop("enough")


def measure(periods: int) -> np.ndarray:
    clock = RealClock()
    rig = SimulatedRig(clock)
    # Cycles of 20 s so heating, holding and cooling all occur within the measurement.
    cycles = max(1, int(np.ceil(periods * 0.2 / 20.0)))
    gen = C2Generator(140.0, cycles, C2Params(heat_s=10.0, cool_s=10.0))
    with tempfile.TemporaryDirectory() as d:
        writer = SessionWriter(Path(d) / "lat.h5", n_channels=4, metadata={"protocol": "benchmark"})
        loop = ControlLoop(
            rig,
            clock,
            gen,
            Supervisor(rig.nominal_model(), 140.0),
            LoopConfig(t_set_c=140.0, keep_lateness=True),
            writer=writer,
            listener=_StopAfter(periods),
        )
        res = loop.run()
    return np.array(res.lateness_s[:periods]) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--periods", type=int, default=600)
    args = ap.parse_args()
    lat = measure(args.periods)
    print(
        f"{len(lat)} periods at 5 Hz: lateness p50 {np.percentile(lat, 50):.3f} ms, p99 {np.percentile(lat, 99):.3f} "
        "ms, "
        f"max {lat.max():.3f} ms; target p99 < 1 ms"
    )


if __name__ == "__main__":
    main()
