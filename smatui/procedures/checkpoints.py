"""Checkpoints of the simulated rig's bundle state inside a fatigue session, one per completed cycle.

They let a killed trial resume with the plant as it was after its last completed cycle (``procedures.resume``).
Appended with the cycle row, so both reach the disk in the same flush; a reader still takes the last cycle
that has both (a kill can fall between the two dataset writes of one flush).
"""

from __future__ import annotations

import json
from typing import Callable

import numpy as np

RIG_STATE_SERIES = "rig_state"
RIG_STATE_DTYPE = np.dtype([("cycle", "<i4"), ("state", "S4096")])


def rig_state_series(rig) -> dict:
    """The extra series a fatigue session declares for the checkpoints ({} on a real rig)."""
    return {RIG_STATE_SERIES: RIG_STATE_DTYPE} if hasattr(rig, "export_bundle_state") else {}


def state_checkpoint_hook(rig, writer) -> Callable | None:
    """An on_cycle hook that stores the simulated bundle's state beside each cycle row (None on a real rig).

    No flush of its own: the writer's next flush (at most a second of wall time later) writes both.
    """
    export = getattr(rig, "export_bundle_state", None)
    if export is None:
        return None

    def on_cycle(summary) -> None:
        state = json.dumps(export()).encode()
        if len(state) > RIG_STATE_DTYPE["state"].itemsize:
            raise ValueError(f"rig state of {len(state)} bytes does not fit the session's rig_state series")
        writer.append_series(RIG_STATE_SERIES, (summary.cycle, state))

    return on_cycle


def chain(*hooks: Callable | None) -> Callable | None:
    """One callback calling each of ``hooks`` that is not None, in order."""
    live = [h for h in hooks if h is not None]
    if not live:
        return None
    if len(live) == 1:
        return live[0]

    def both(*args) -> None:
        for h in live:
            h(*args)

    return both
