"""Checkpoints of the simulated rig's bundle state inside a fatigue session, one per completed cycle.

They let a killed trial resume with the plant as it was after its last completed cycle (``procedures.resume``).
Appended with the cycle row, so both reach the disk in the same flush; a reader still takes the last cycle
that has both (a kill can fall between the two dataset writes of one flush).
"""

from __future__ import annotations

import json

import numpy as np

from ..control.listener import ForwardingListener, RunListener
from ..rig.capabilities import SimulatedBundle

RIG_STATE_SERIES = "rig_state"
# 1 kB holds four wires' state (about 450 bytes of compact JSON); the series' 512-row chunks stay at 0.5 MB.
RIG_STATE_DTYPE = np.dtype([("cycle", "<i4"), ("state", "S1024")])


def rig_state_series(rig) -> dict:
    """The extra series a fatigue session declares for the checkpoints ({} on a real rig)."""
    return {RIG_STATE_SERIES: RIG_STATE_DTYPE} if isinstance(rig, SimulatedBundle) else {}


class CheckpointListener(ForwardingListener):
    """Stores the simulated bundle's state beside each cycle row, then passes the cycle on.

    No flush of its own: the writer's next flush (at most a second of wall time later) writes both.
    """

    def __init__(self, rig: SimulatedBundle, writer, inner: RunListener | None = None) -> None:
        super().__init__(inner)
        self.rig = rig
        self.writer = writer

    def on_cycle(self, summary) -> None:
        state = json.dumps(self.rig.export_bundle_state(), separators=(",", ":")).encode()
        if len(state) > RIG_STATE_DTYPE["state"].itemsize:
            raise ValueError(f"rig state of {len(state)} bytes does not fit the session's rig_state series")
        self.writer.append_series(RIG_STATE_SERIES, (summary.cycle, state))
        super().on_cycle(summary)
