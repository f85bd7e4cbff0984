"""Make a real-time control loop keep its deadlines in a busy Python process (the TUI shares it).

Measured with the TUI redrawing (benchmarks/tui_lateness.py): the loop's late periods came from the
garbage collector's full collections (tens of ms with the GIL held, scanning every object the imports
created) and from the 5 ms GIL switch interval. So, at the start of a real-time run:

* collect once, then ``gc.freeze()``: everything alive now (imports, widgets) is left out of later
  collections, which then only scan what the run creates;
* a 1 ms switch interval: a waking loop thread gets the GIL back sooner;
* SCHED_FIFO for the loop thread where the OS allows it (root or CAP_SYS_NICE): the kernel wakes it
  on time even when both cores are busy. Refused elsewhere, which is fine: the run goes on as before.
"""

from __future__ import annotations

import gc
import os
import sys

SWITCH_INTERVAL_S = 0.001
FIFO_PRIORITY = 10


def prepare_process() -> None:
    gc.collect()
    gc.freeze()
    if sys.getswitchinterval() > SWITCH_INTERVAL_S:
        sys.setswitchinterval(SWITCH_INTERVAL_S)


def raise_thread_priority(priority: int = FIFO_PRIORITY) -> str:
    """Ask for SCHED_FIFO for the calling thread; returns what was granted, in words for the session's events."""
    if not hasattr(os, "sched_setscheduler"):
        return "normal priority (no real-time scheduling on this OS)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))  # 0: the calling thread on Linux
    except (PermissionError, OSError) as exc:
        return f"normal priority (real-time scheduling refused: {exc.strerror or exc})"
    return f"real-time priority SCHED_FIFO {priority}"


def restore_thread_priority() -> None:
    if hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass
